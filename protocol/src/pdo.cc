#include "snake/protocol/pdo.h"

#include "snake/common/bytes.h"
#include "snake/protocol/can_timing.h"
#include "snake/protocol/canopen.h"

namespace snake::protocol::pdo {
namespace {

using canopen::CobId;
using canopen::FunctionCode;

constexpr uint8_t kCommandLength = 7;

void StoreI16(uint8_t* p, int32_t v) { StoreLe16(p, static_cast<uint16_t>(static_cast<int16_t>(v))); }
int32_t LoadI16(const uint8_t* p) { return static_cast<int16_t>(LoadLe16(p)); }

// Encodes a 16-bit signed field and records a clamp in bit `field` of the report.
void PutI16(uint8_t* p, float value, double scale, int field, EncodeReport* report) {
  bool clamped = false;
  StoreI16(p, ToFixed(value, scale, 16, &clamped));
  if (clamped) report->clamped_fields = static_cast<uint8_t>(report->clamped_fields | (1u << field));
}

DecodeStatus CheckFrame(const CanFrame& frame, FunctionCode fc, uint8_t len, uint8_t* node_id) {
  if (frame.extended() || frame.remote()) return DecodeStatus::kWrongId;
  const uint32_t id = frame.id();
  const uint32_t base = static_cast<uint32_t>(fc);
  if (id <= base || id > base + canopen::kMaxNodeId) return DecodeStatus::kWrongId;
  if (frame.len != len) return DecodeStatus::kBadLength;
  *node_id = static_cast<uint8_t>(id - base);
  return DecodeStatus::kOk;
}

void Begin(CanFrame* out, FunctionCode fc, uint8_t node_id, uint8_t len) {
  *out = CanFrame{};
  out->can_id = CobId(fc, node_id);
  out->len = len;
}

// Sign-extends the low `bits` of `raw`.
int32_t SignExtend(uint64_t raw, int bits) {
  const uint64_t mask = (uint64_t{1} << bits) - 1;
  const uint64_t v = raw & mask;
  const uint64_t sign = uint64_t{1} << (bits - 1);
  return static_cast<int32_t>(static_cast<int64_t>(v ^ sign) - static_cast<int64_t>(sign));
}

}  // namespace

int32_t ToFixed(double value, double scale, int bits, bool* clamped) {
  const int32_t max_code = (int32_t{1} << (bits - 1)) - 1;
  const int32_t reserved = -max_code - 1;
  if (std::isnan(value)) return reserved;
  const double scaled = std::round(value / scale);
  if (scaled > max_code) {
    *clamped = true;
    return max_code;
  }
  if (scaled < -max_code) {
    *clamped = true;
    return -max_code;
  }
  return static_cast<int32_t>(scaled);
}

float FromFixed(int32_t code, double scale, int bits) {
  const int32_t reserved = -(int32_t{1} << (bits - 1));
  if (code == reserved) return kNaN;
  return static_cast<float>(code * scale);
}

EncodeReport EncodeCommand(uint8_t node_id, const CyclicCommand& in, CanFrame* out) {
  EncodeReport r;
  Begin(out, FunctionCode::kRpdo1, node_id, kCommandLength);
  PutI16(&out->data[0], in.position_rad, kPositionScale_rad, 0, &r);
  PutI16(&out->data[2], in.velocity_rad_s, kVelocityScale_rad_s, 1, &r);
  PutI16(&out->data[4], in.torque_Nm, kTorqueScale_Nm, 2, &r);
  out->data[6] = in.sequence;
  return r;
}

DecodeStatus DecodeCommand(const CanFrame& frame, uint8_t* node_id, CyclicCommand* out) {
  const DecodeStatus s = CheckFrame(frame, FunctionCode::kRpdo1, kCommandLength, node_id);
  if (s != DecodeStatus::kOk) return s;
  out->position_rad = FromFixed(LoadI16(&frame.data[0]), kPositionScale_rad, 16);
  out->velocity_rad_s = FromFixed(LoadI16(&frame.data[2]), kVelocityScale_rad_s, 16);
  out->torque_Nm = FromFixed(LoadI16(&frame.data[4]), kTorqueScale_Nm, 16);
  out->sequence = frame.data[6];
  return DecodeStatus::kOk;
}

EncodeReport EncodeMotion(uint8_t node_id, const MotionFeedback& in, CanFrame* out) {
  EncodeReport r;
  Begin(out, FunctionCode::kTpdo1, node_id, 8);
  PutI16(&out->data[0], in.position_rad, kPositionScale_rad, 0, &r);
  PutI16(&out->data[2], in.velocity_rad_s, kVelocityScale_rad_s, 1, &r);
  PutI16(&out->data[4], in.torque_Nm, kTorqueScale_Nm, 2, &r);
  out->data[6] = in.ack_sequence;
  out->data[7] = in.status;
  return r;
}

DecodeStatus DecodeMotion(const CanFrame& frame, uint8_t* node_id, MotionFeedback* out) {
  const DecodeStatus s = CheckFrame(frame, FunctionCode::kTpdo1, 8, node_id);
  if (s != DecodeStatus::kOk) return s;
  out->position_rad = FromFixed(LoadI16(&frame.data[0]), kPositionScale_rad, 16);
  out->velocity_rad_s = FromFixed(LoadI16(&frame.data[2]), kVelocityScale_rad_s, 16);
  out->torque_Nm = FromFixed(LoadI16(&frame.data[4]), kTorqueScale_Nm, 16);
  out->ack_sequence = frame.data[6];
  out->status = frame.data[7];
  return DecodeStatus::kOk;
}

EncodeReport EncodeImu(uint8_t node_id, const ImuFeedback& in, CanFrame* out) {
  EncodeReport r;
  Begin(out, FunctionCode::kTpdo2, node_id, 8);
  uint64_t word = 0;
  int shift = 0;
  bool any_clamped = false;
  for (size_t i = 0; i < 3; ++i) {
    bool clamped = false;
    const int32_t code = ToFixed(in.accel_m_s2[i], kAccelScale_m_s2, 11, &clamped);
    if (clamped) r.clamped_fields = static_cast<uint8_t>(r.clamped_fields | (1u << i));
    any_clamped = any_clamped || clamped;
    word |= (static_cast<uint64_t>(static_cast<uint32_t>(code)) & 0x7ffu) << shift;
    shift += 11;
  }
  for (size_t i = 0; i < 3; ++i) {
    bool clamped = false;
    const int32_t code = ToFixed(in.gyro_rad_s[i], kGyroScale_rad_s, 10, &clamped);
    if (clamped) r.clamped_fields = static_cast<uint8_t>(r.clamped_fields | (1u << (3 + i)));
    any_clamped = any_clamped || clamped;
    word |= (static_cast<uint64_t>(static_cast<uint32_t>(code)) & 0x3ffu) << shift;
    shift += 10;
  }
  if (in.saturated || any_clamped) word |= uint64_t{1} << 63;
  StoreLe64(out->data.data(), word);
  return r;
}

DecodeStatus DecodeImu(const CanFrame& frame, uint8_t* node_id, ImuFeedback* out) {
  const DecodeStatus s = CheckFrame(frame, FunctionCode::kTpdo2, 8, node_id);
  if (s != DecodeStatus::kOk) return s;
  const uint64_t word = LoadLe64(frame.data.data());
  int shift = 0;
  for (size_t i = 0; i < 3; ++i) {
    out->accel_m_s2[i] = FromFixed(SignExtend(word >> shift, 11), kAccelScale_m_s2, 11);
    shift += 11;
  }
  for (size_t i = 0; i < 3; ++i) {
    out->gyro_rad_s[i] = FromFixed(SignExtend(word >> shift, 10), kGyroScale_rad_s, 10);
    shift += 10;
  }
  out->saturated = (word >> 63) != 0;
  return DecodeStatus::kOk;
}

EncodeReport EncodePower(uint8_t node_id, const PowerFeedback& in, CanFrame* out) {
  EncodeReport r;
  Begin(out, FunctionCode::kTpdo3, node_id, 8);
  PutI16(&out->data[0], in.motor_current_A, kCurrentScale_A, 0, &r);
  // Bus voltage is unsigned: 0xffff = not available, negative values clamp to 0.
  uint16_t v = 0xffff;
  if (!std::isnan(in.bus_voltage_V)) {
    const double scaled = std::round(static_cast<double>(in.bus_voltage_V) / kVoltageScale_V);
    if (scaled < 0) {
      v = 0;
      r.clamped_fields = static_cast<uint8_t>(r.clamped_fields | 2u);
    } else if (scaled > 0xfffe) {
      v = 0xfffe;
      r.clamped_fields = static_cast<uint8_t>(r.clamped_fields | 2u);
    } else {
      v = static_cast<uint16_t>(scaled);
    }
  }
  StoreLe16(&out->data[2], v);
  PutI16(&out->data[4], in.winding_temperature_C, kTemperatureScale_C, 2, &r);
  PutI16(&out->data[6], in.board_temperature_C, kTemperatureScale_C, 3, &r);
  return r;
}

DecodeStatus DecodePower(const CanFrame& frame, uint8_t* node_id, PowerFeedback* out) {
  const DecodeStatus s = CheckFrame(frame, FunctionCode::kTpdo3, 8, node_id);
  if (s != DecodeStatus::kOk) return s;
  out->motor_current_A = FromFixed(LoadI16(&frame.data[0]), kCurrentScale_A, 16);
  const uint16_t v = LoadLe16(&frame.data[2]);
  out->bus_voltage_V = v == 0xffff ? kNaN : static_cast<float>(v * kVoltageScale_V);
  out->winding_temperature_C = FromFixed(LoadI16(&frame.data[4]), kTemperatureScale_C, 16);
  out->board_temperature_C = FromFixed(LoadI16(&frame.data[6]), kTemperatureScale_C, 16);
  return DecodeStatus::kOk;
}

EncodeReport EncodeSpring(uint8_t node_id, const SpringFeedback& in, CanFrame* out) {
  EncodeReport r;
  Begin(out, FunctionCode::kTpdo4, node_id, 8);
  PutI16(&out->data[0], in.deflection_rad, kDeflectionScale_rad, 0, &r);
  PutI16(&out->data[2], in.motor_position_rad, kPositionScale_rad, 1, &r);
  StoreLe16(&out->data[4], in.fault_mask);
  StoreLe16(&out->data[6], in.limit_mask);
  return r;
}

DecodeStatus DecodeSpring(const CanFrame& frame, uint8_t* node_id, SpringFeedback* out) {
  const DecodeStatus s = CheckFrame(frame, FunctionCode::kTpdo4, 8, node_id);
  if (s != DecodeStatus::kOk) return s;
  out->deflection_rad = FromFixed(LoadI16(&frame.data[0]), kDeflectionScale_rad, 16);
  out->motor_position_rad = FromFixed(LoadI16(&frame.data[2]), kPositionScale_rad, 16);
  out->fault_mask = LoadLe16(&frame.data[4]);
  out->limit_mask = LoadLe16(&frame.data[6]);
  return DecodeStatus::kOk;
}

CyclicBudget ComputeCyclicBudget(const BudgetOptions& o) {
  CyclicBudget b;
  const int n = o.num_modules;
  const int divider = o.slow_divider < 1 ? 1 : o.slow_divider;
  const int every_cycle = WorstCaseFrameBits(kCommandLength, false) +  // RPDO1
                          2 * WorstCaseFrameBits(8, false);            // TPDO1 + TPDO2
  const int slow = 2 * WorstCaseFrameBits(8, false);                   // TPDO3 + TPDO4
  const double bits = WorstCaseFrameBits(0, false) +                    // SYNC
                      n * (every_cycle + static_cast<double>(slow) / divider);
  b.bits_per_cycle = static_cast<int>(std::ceil(bits));
  b.frames_per_cycle = 1 + n * (3 + 2.0 / divider);
  b.utilisation = bits * o.rate_hz / o.bitrate_bps;
  b.bus_limited_rate_hz = o.bitrate_bps / bits;
  b.max_rate_hz = o.utilisation_limit * b.bus_limited_rate_hz;
  return b;
}

}  // namespace snake::protocol::pdo
