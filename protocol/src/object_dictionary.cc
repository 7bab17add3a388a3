#include "snake/protocol/object_dictionary.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "snake/common/bytes.h"
#include "snake/protocol/limits.h"

namespace snake::protocol::od {
namespace {

using sdo::Abort;

bool KeyLess(const Entry& a, const Entry& b) {
  return a.index != b.index ? a.index < b.index : a.subindex < b.subindex;
}

bool IsString(Type t) { return t == Type::kVisibleString || t == Type::kOctetString; }

}  // namespace

size_t TypeSize(Type t) {
  switch (t) {
    case Type::kBoolean: case Type::kU8: case Type::kI8: return 1;
    case Type::kU16: case Type::kI16: return 2;
    case Type::kU32: case Type::kI32: case Type::kReal32: return 4;
    case Type::kVisibleString: case Type::kOctetString: return 0;
  }
  return 0;
}

std::string_view TypeName(Type t) {
  switch (t) {
    case Type::kBoolean: return "BOOLEAN";
    case Type::kU8: return "UNSIGNED8";
    case Type::kU16: return "UNSIGNED16";
    case Type::kU32: return "UNSIGNED32";
    case Type::kI8: return "INTEGER8";
    case Type::kI16: return "INTEGER16";
    case Type::kI32: return "INTEGER32";
    case Type::kReal32: return "REAL32";
    case Type::kVisibleString: return "VISIBLE_STRING";
    case Type::kOctetString: return "OCTET_STRING";
  }
  return "unknown";
}

void EncodeNumber(Type type, double value, uint8_t* out) {
  switch (type) {
    case Type::kBoolean: out[0] = value != 0 ? 1 : 0; break;
    case Type::kU8: out[0] = static_cast<uint8_t>(value); break;
    case Type::kI8: out[0] = static_cast<uint8_t>(static_cast<int8_t>(value)); break;
    case Type::kU16: StoreLe16(out, static_cast<uint16_t>(value)); break;
    case Type::kI16: StoreLe16(out, static_cast<uint16_t>(static_cast<int16_t>(value))); break;
    case Type::kU32: StoreLe32(out, static_cast<uint32_t>(value)); break;
    case Type::kI32: StoreLe32(out, static_cast<uint32_t>(static_cast<int32_t>(value))); break;
    case Type::kReal32: StoreLeFloat(out, static_cast<float>(value)); break;
    case Type::kVisibleString: case Type::kOctetString: break;
  }
}

double DecodeNumber(Type type, const uint8_t* in) {
  switch (type) {
    case Type::kBoolean: return in[0] != 0 ? 1 : 0;
    case Type::kU8: return in[0];
    case Type::kI8: return static_cast<int8_t>(in[0]);
    case Type::kU16: return LoadLe16(in);
    case Type::kI16: return static_cast<int16_t>(LoadLe16(in));
    case Type::kU32: return LoadLe32(in);
    case Type::kI32: return static_cast<int32_t>(LoadLe32(in));
    case Type::kReal32: return static_cast<double>(LoadLeFloat(in));
    case Type::kVisibleString: case Type::kOctetString: return 0;
  }
  return 0;
}

Store::Store(std::span<const Entry> entries) : entries_(entries.begin(), entries.end()) {
  std::sort(entries_.begin(), entries_.end(), KeyLess);
  size_t total = 0;
  slots_.resize(entries_.size());
  for (size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    if (i > 0 && !KeyLess(entries_[i - 1], e)) {
      throw std::invalid_argument("object dictionary: duplicate entry " +
                                  std::to_string(e.index) + ":" + std::to_string(e.subindex));
    }
    if (!IsString(e.type) && (e.default_value < e.min || e.default_value > e.max)) {
      throw std::invalid_argument(std::string("object dictionary: default of '") + e.name +
                                  "' lies outside its range");
    }
    slots_[i].offset = total;
    slots_[i].capacity = IsString(e.type) ? e.max_size : TypeSize(e.type);
    slots_[i].size = IsString(e.type) ? 0 : slots_[i].capacity;
    total += slots_[i].capacity;
  }
  storage_.assign(total, 0);
  for (size_t i = 0; i < entries_.size(); ++i) {
    if (!IsString(entries_[i].type)) {
      EncodeNumber(entries_[i].type, entries_[i].default_value, &storage_[slots_[i].offset]);
    }
  }
}

ptrdiff_t Store::Locate(uint16_t index, uint8_t subindex) const {
  Entry key;
  key.index = index;
  key.subindex = subindex;
  const auto it = std::lower_bound(entries_.begin(), entries_.end(), key, KeyLess);
  if (it == entries_.end() || it->index != index || it->subindex != subindex) return -1;
  return it - entries_.begin();
}

const Entry* Store::Find(uint16_t index, uint8_t subindex) const {
  const ptrdiff_t i = Locate(index, subindex);
  return i < 0 ? nullptr : &entries_[static_cast<size_t>(i)];
}

namespace {
Abort MissingEntryAbort(const std::vector<Entry>& entries, uint16_t index) {
  const bool index_exists = std::any_of(entries.begin(), entries.end(),
                                        [&](const Entry& e) { return e.index == index; });
  return index_exists ? Abort::kNoSubindex : Abort::kNoObject;
}
}  // namespace

Abort Store::Read(uint16_t index, uint8_t subindex, std::span<uint8_t> out, size_t* size) {
  const ptrdiff_t i = Locate(index, subindex);
  if (i < 0) return MissingEntryAbort(entries_, index);
  const Entry& e = entries_[static_cast<size_t>(i)];
  const Slot& slot = slots_[static_cast<size_t>(i)];
  if (e.access == Access::kWo) return Abort::kWriteOnly;
  if (slot.size > out.size()) return Abort::kOutOfMemory;
  if (slot.size > 0) std::memcpy(out.data(), &storage_[slot.offset], slot.size);
  *size = slot.size;
  return Abort::kNone;
}

Abort Store::Write(uint16_t index, uint8_t subindex, std::span<const uint8_t> data) {
  const ptrdiff_t i = Locate(index, subindex);
  if (i < 0) return MissingEntryAbort(entries_, index);
  const Entry& e = entries_[static_cast<size_t>(i)];
  Slot& slot = slots_[static_cast<size_t>(i)];
  if (e.access == Access::kRo || e.access == Access::kConst) return Abort::kReadOnly;
  if (IsString(e.type)) {
    if (data.size() > slot.capacity) return Abort::kLengthTooHigh;
  } else {
    if (data.size() > slot.capacity) return Abort::kLengthTooHigh;
    if (data.size() < slot.capacity) return Abort::kLengthTooLow;
    const double v = DecodeNumber(e.type, data.data());
    if (!std::isfinite(v)) return Abort::kInvalidValue;
    if (v < e.min) return Abort::kValueTooLow;
    if (v > e.max) return Abort::kValueTooHigh;
  }
  if (write_hook_) {
    const Abort a = write_hook_(e, data);
    if (a != Abort::kNone) return a;
  }
  if (!data.empty()) std::memcpy(&storage_[slot.offset], data.data(), data.size());
  slot.size = data.size();
  return Abort::kNone;
}

bool Store::SetNumber(uint16_t index, uint8_t subindex, double value) {
  const ptrdiff_t i = Locate(index, subindex);
  if (i < 0) return false;
  const Entry& e = entries_[static_cast<size_t>(i)];
  if (IsString(e.type)) return false;
  EncodeNumber(e.type, value, &storage_[slots_[static_cast<size_t>(i)].offset]);
  return true;
}

std::optional<double> Store::GetNumber(uint16_t index, uint8_t subindex) const {
  const ptrdiff_t i = Locate(index, subindex);
  if (i < 0) return std::nullopt;
  const Entry& e = entries_[static_cast<size_t>(i)];
  if (IsString(e.type)) return std::nullopt;
  return DecodeNumber(e.type, &storage_[slots_[static_cast<size_t>(i)].offset]);
}

bool Store::SetString(uint16_t index, uint8_t subindex, std::string_view value) {
  const ptrdiff_t i = Locate(index, subindex);
  if (i < 0) return false;
  const Entry& e = entries_[static_cast<size_t>(i)];
  if (!IsString(e.type)) return false;
  Slot& slot = slots_[static_cast<size_t>(i)];
  slot.size = std::min(value.size(), slot.capacity);
  if (slot.size > 0) std::memcpy(&storage_[slot.offset], value.data(), slot.size);
  return true;
}

std::optional<std::string> Store::GetString(uint16_t index, uint8_t subindex) const {
  const ptrdiff_t i = Locate(index, subindex);
  if (i < 0) return std::nullopt;
  const Entry& e = entries_[static_cast<size_t>(i)];
  if (!IsString(e.type)) return std::nullopt;
  const Slot& slot = slots_[static_cast<size_t>(i)];
  return std::string(reinterpret_cast<const char*>(&storage_[slot.offset]), slot.size);
}

// ---------------------------------------------------------------------------------------------
// The snake module's dictionary. protocol/CAN.md documents each entry; keep the two in step.

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

constexpr Entry Const8(uint16_t index, uint8_t sub, const char* name, double value) {
  return Entry{index, sub, Type::kU8, Access::kConst, name, "", value, value, value, 0};
}
constexpr Entry Ro(uint16_t index, uint8_t sub, Type type, const char* name, const char* unit) {
  return Entry{index, sub, type, Access::kRo, name, unit, -kInf, kInf, 0, 0};
}
constexpr Entry Rw(uint16_t index, uint8_t sub, Type type, const char* name, const char* unit,
                   double min, double max, double def) {
  return Entry{index, sub, type, Access::kRw, name, unit, min, max, def, 0};
}
constexpr Entry Wo(uint16_t index, uint8_t sub, Type type, const char* name, const char* unit,
                   double min, double max) {
  return Entry{index, sub, type, Access::kWo, name, unit, min, max, min, 0};
}
constexpr Entry RoString(uint16_t index, uint8_t sub, Type type, const char* name,
                         uint16_t max_size) {
  return Entry{index, sub, type, Access::kRo, name, "", -kInf, kInf, 0, max_size};
}

// Gains of one loop (defaults from thesis_sea_control.md sections 5-7 and the External file).
#define SNAKE_LOOP_GAINS(idx, kp, kd, out_max, d_on_meas, unit_p)                           \
  Const8(idx, 0, "highest sub-index", 8),                                                    \
  Rw(idx, 1, Type::kReal32, "kp", unit_p, limits::kGainKp.min, limits::kGainKp.max, kp),     \
  Rw(idx, 2, Type::kReal32, "ki", "1/s x kp units", limits::kGainKi.min,                     \
     limits::kGainKi.max, 0),                                                                \
  Rw(idx, 3, Type::kReal32, "kd", "s x kp units", limits::kGainKd.min, limits::kGainKd.max,  \
     kd),                                                                                    \
  Rw(idx, 4, Type::kReal32, "deadzone", "error units", limits::kGainDeadzone.min,            \
     limits::kGainDeadzone.max, 0),                                                          \
  Rw(idx, 5, Type::kReal32, "punch", "output units", limits::kGainPunch.min,                 \
     limits::kGainPunch.max, 0),                                                             \
  Rw(idx, 6, Type::kReal32, "output max", "output units", limits::kGainOutputMax.min,        \
     limits::kGainOutputMax.max, out_max),                                                   \
  Rw(idx, 7, Type::kReal32, "integral limit", "output units", limits::kGainIntegralLimit.min, \
     limits::kGainIntegralLimit.max, out_max),                                               \
  Rw(idx, 8, Type::kBoolean, "derivative on measurement", "", 0, 1, d_on_meas)

#define SNAKE_NEIGHBOR(idx)                                                                  \
  Const8(idx, 0, "highest sub-index", 8),                                                    \
  Ro(idx, 1, Type::kU8, "present", ""),                                                      \
  Ro(idx, 2, Type::kU32, "vendor-ID", ""),                                                   \
  Ro(idx, 3, Type::kU32, "product code", ""),                                                \
  Ro(idx, 4, Type::kU32, "revision number", ""),                                             \
  Ro(idx, 5, Type::kU32, "serial number", ""),                                               \
  Ro(idx, 6, Type::kU8, "remote port", "1 proximal, 2 distal"),                              \
  Ro(idx, 7, Type::kU16, "age", "ms"),                                                       \
  Ro(idx, 8, Type::kU8, "link invalid", "")

#define SNAKE_TPDO_COMM(idx, type_access, type_default)                                      \
  Const8(idx, 0, "highest sub-index", 2),                                                    \
  Ro(idx, 1, Type::kU32, "COB-ID", ""),                                                      \
  Entry{idx, 2, Type::kU8, type_access, "transmission type", "SYNCs", 1, 240, type_default, 0}

const Entry kSnakeEntries[] = {
    Entry{kDeviceType, 0, Type::kU32, Access::kConst, "device type", "", 0, 0, 0, 0},
    Ro(kErrorRegister, 0, Type::kU8, "error register", ""),
    Rw(kHeartbeatTime, 0, Type::kU16, "producer heartbeat time", "ms", 0, 60000, 100),
    Const8(kIdentity, 0, "highest sub-index", 4),
    Ro(kIdentity, 1, Type::kU32, "vendor-ID", ""),
    Ro(kIdentity, 2, Type::kU32, "product code", ""),
    Ro(kIdentity, 3, Type::kU32, "revision number", ""),
    Ro(kIdentity, 4, Type::kU32, "serial number", ""),
    Const8(kRpdo1Communication, 0, "highest sub-index", 2),
    Ro(kRpdo1Communication, 1, Type::kU32, "COB-ID", ""),
    Entry{kRpdo1Communication, 2, Type::kU8, Access::kConst, "transmission type", "", 1, 1, 1, 0},
    SNAKE_TPDO_COMM(0x1800, Access::kConst, 1),
    SNAKE_TPDO_COMM(0x1801, Access::kConst, 1),
    SNAKE_TPDO_COMM(0x1802, Access::kRw, 10),
    SNAKE_TPDO_COMM(0x1803, Access::kRw, 10),
    Const8(kModuleInfo, 0, "highest sub-index", 6),
    Ro(kModuleInfo, 1, Type::kU8, "module type", "1 head, 2 body, 3 tail, 4 bridged"),
    RoString(kModuleInfo, 2, Type::kVisibleString, "firmware version", 32),
    RoString(kModuleInfo, 3, Type::kVisibleString, "hardware version", 32),
    Ro(kModuleInfo, 4, Type::kU32, "boot count", ""),
    Ro(kModuleInfo, 5, Type::kU32, "uptime", "ms"),
    RoString(kModuleInfo, 6, Type::kOctetString, "MAC address", 6),
    SNAKE_NEIGHBOR(kNeighborProximal),
    SNAKE_NEIGHBOR(kNeighborDistal),
    SNAKE_LOOP_GAINS(kPositionGains, 5.0, 0.0, 12.0, 0, "N*m/rad"),
    SNAKE_LOOP_GAINS(kVelocityGains, 0.5, 0.0, 12.0, 0, "N*m/(rad/s)"),
    SNAKE_LOOP_GAINS(kTorqueGains, 0.75, 0.0524, 1.0, 1, "PWM/(N*m)"),
    Const8(kActuator, 0, "highest sub-index", 3),
    Rw(kActuator, 1, Type::kReal32, "spring constant", "N*m/rad",
       limits::kSpringConstant_Nm_rad.min, limits::kSpringConstant_Nm_rad.max, 8.0),
    Rw(kActuator, 2, Type::kReal32, "deflection offset", "rad", limits::kDeflectionOffset_rad.min,
       limits::kDeflectionOffset_rad.max, 0),
    Rw(kActuator, 3, Type::kReal32, "torque feed-forward", "PWM/(N*m)",
       limits::kTorqueFeedforward_pwm_Nm.min, limits::kTorqueFeedforward_pwm_Nm.max, 0.1488),
    Rw(kCommandLifetime, 0, Type::kU16, "command lifetime", "ms (0 = off)", 0,
       limits::kMaxCommandLifetime_ms, 250),
    Rw(kLifetimePolicy, 0, Type::kU8, "lifetime policy", "1 zero torque, 2 hold, 3 damp", 1, 3, 1),
    Const8(kActions, 0, "highest sub-index", 3),
    Wo(kActions, 1, Type::kU8, "clear fault", "write 1", 1, 1),
    Wo(kActions, 2, Type::kU16, "identify", "ms", 0, limits::kMaxIdentify_ms),
    Wo(kActions, 3, Type::kU32, "save settings", "write 0x65766173", kSaveSignature,
       kSaveSignature),
    Const8(kFaultStatus, 0, "highest sub-index", 2),
    Ro(kFaultStatus, 1, Type::kU32, "fault mask", "bit c-1 per fault code c"),
    Ro(kFaultStatus, 2, Type::kU32, "limit mask", "bit c-32 per limit code c"),
};

#undef SNAKE_LOOP_GAINS
#undef SNAKE_NEIGHBOR
#undef SNAKE_TPDO_COMM

}  // namespace

std::span<const Entry> SnakeModuleEntries() { return kSnakeEntries; }

}  // namespace snake::protocol::od
