#include "snake/protocol/canopen.h"

#include "snake/common/bytes.h"

namespace snake::protocol::canopen {
namespace {

bool IsNodeId(uint32_t n) { return n >= kMinNodeId && n <= kMaxNodeId; }

}  // namespace

CobIdInfo ClassifyCobId(uint32_t id) {
  CobIdInfo info;
  if (id > kCanSffMask) return info;
  if (id == kLssMasterToSlaveId) return {Service::kLssMaster, 0, 0};
  if (id == kLssSlaveToMasterId) return {Service::kLssSlave, 0, 0};
  if (id == 0x000) return {Service::kNmt, 0, 0};
  if (id == 0x080) return {Service::kSync, 0, 0};
  if (id == 0x100) return {Service::kTime, 0, 0};
  const uint32_t base = id & 0x780;
  const uint32_t node = id & 0x07f;
  if (!IsNodeId(node)) return info;
  const auto n = static_cast<uint8_t>(node);
  switch (base) {
    case 0x080: return {Service::kEmcy, n, 0};
    case 0x180: return {Service::kTpdo, n, 1};
    case 0x200: return {Service::kRpdo, n, 1};
    case 0x280: return {Service::kTpdo, n, 2};
    case 0x300: return {Service::kRpdo, n, 2};
    case 0x380: return {Service::kTpdo, n, 3};
    case 0x400: return {Service::kRpdo, n, 3};
    case 0x480: return {Service::kTpdo, n, 4};
    case 0x500: return {Service::kRpdo, n, 4};
    case 0x580: return {Service::kSdoTx, n, 0};
    case 0x600: return {Service::kSdoRx, n, 0};
    case 0x700: return {Service::kHeartbeat, n, 0};
    default: return info;
  }
}

std::string_view ServiceName(Service s) {
  switch (s) {
    case Service::kUnknown: return "unknown";
    case Service::kNmt: return "NMT";
    case Service::kSync: return "SYNC";
    case Service::kEmcy: return "EMCY";
    case Service::kTime: return "TIME";
    case Service::kTpdo: return "TPDO";
    case Service::kRpdo: return "RPDO";
    case Service::kSdoTx: return "SDO-tx";
    case Service::kSdoRx: return "SDO-rx";
    case Service::kHeartbeat: return "HEARTBEAT";
    case Service::kLssMaster: return "LSS-master";
    case Service::kLssSlave: return "LSS-slave";
  }
  return "unknown";
}

CanFrame EncodeNmt(NmtCommand command, uint8_t node_id) {
  return MakeCanFrame(0x000, {static_cast<uint8_t>(command), node_id});
}

DecodeStatus DecodeNmt(const CanFrame& frame, NmtCommand* command, uint8_t* node_id) {
  if (frame.extended() || frame.remote() || frame.id() != 0x000) return DecodeStatus::kWrongId;
  if (frame.len != 2) return DecodeStatus::kBadLength;
  const uint8_t cs = frame.data[0];
  switch (cs) {
    case 0x01: case 0x02: case 0x80: case 0x81: case 0x82: break;
    default: return DecodeStatus::kOutOfRange;
  }
  if (frame.data[1] > kMaxNodeId) return DecodeStatus::kOutOfRange;
  *command = static_cast<NmtCommand>(cs);
  *node_id = frame.data[1];
  return DecodeStatus::kOk;
}

std::string_view NmtCommandName(NmtCommand c) {
  switch (c) {
    case NmtCommand::kStart: return "start";
    case NmtCommand::kStop: return "stop";
    case NmtCommand::kEnterPreOperational: return "enter-pre-operational";
    case NmtCommand::kResetNode: return "reset-node";
    case NmtCommand::kResetCommunication: return "reset-communication";
  }
  return "unknown";
}

CanFrame EncodeHeartbeat(uint8_t node_id, NmtState state) {
  return MakeCanFrame(CobId(FunctionCode::kHeartbeat, node_id), {static_cast<uint8_t>(state)});
}

DecodeStatus DecodeHeartbeat(const CanFrame& frame, uint8_t* node_id, NmtState* state) {
  const CobIdInfo info = ClassifyCobId(frame.id());
  if (frame.extended() || frame.remote() || info.service != Service::kHeartbeat) {
    return DecodeStatus::kWrongId;
  }
  if (frame.len != 1) return DecodeStatus::kBadLength;
  const uint8_t s = frame.data[0] & 0x7f;  // bit 7 is the node-guarding toggle; not used here
  switch (s) {
    case 0x00: case 0x04: case 0x05: case 0x7f: break;
    default: return DecodeStatus::kOutOfRange;
  }
  *node_id = info.node_id;
  *state = static_cast<NmtState>(s);
  return DecodeStatus::kOk;
}

std::string_view NmtStateName(NmtState s) {
  switch (s) {
    case NmtState::kBootUp: return "boot-up";
    case NmtState::kStopped: return "stopped";
    case NmtState::kOperational: return "operational";
    case NmtState::kPreOperational: return "pre-operational";
  }
  return "unknown";
}

CanFrame EncodeSync(std::optional<uint8_t> counter) {
  if (counter) return MakeCanFrame(0x080, {*counter});
  return MakeCanFrame(0x080, {});
}

DecodeStatus DecodeSync(const CanFrame& frame, std::optional<uint8_t>* counter) {
  if (frame.extended() || frame.remote() || frame.id() != 0x080) return DecodeStatus::kWrongId;
  if (frame.len == 0) {
    counter->reset();
    return DecodeStatus::kOk;
  }
  if (frame.len != 1) return DecodeStatus::kBadLength;
  if (frame.data[0] < 1 || frame.data[0] > 240) return DecodeStatus::kOutOfRange;
  *counter = frame.data[0];
  return DecodeStatus::kOk;
}

CanFrame EncodeEmcy(uint8_t node_id, const Emcy& emcy) {
  CanFrame f;
  f.can_id = CobId(FunctionCode::kEmcy, node_id);
  f.len = 8;
  StoreLe16(&f.data[0], emcy.error_code);
  f.data[2] = emcy.error_register;
  for (size_t i = 0; i < 5; ++i) f.data[3 + i] = emcy.manufacturer[i];
  return f;
}

DecodeStatus DecodeEmcy(const CanFrame& frame, uint8_t* node_id, Emcy* emcy) {
  const CobIdInfo info = ClassifyCobId(frame.id());
  if (frame.extended() || frame.remote() || info.service != Service::kEmcy) {
    return DecodeStatus::kWrongId;
  }
  if (frame.len != 8) return DecodeStatus::kBadLength;
  *node_id = info.node_id;
  emcy->error_code = LoadLe16(&frame.data[0]);
  emcy->error_register = frame.data[2];
  for (size_t i = 0; i < 5; ++i) emcy->manufacturer[i] = frame.data[3 + i];
  return DecodeStatus::kOk;
}

uint16_t EmcyErrorCode(FaultCode code) {
  switch (code) {
    case FaultCode::kNone: return 0x0000;                    // error reset / no error
    case FaultCode::kOverTemperature: return 0x4210;         // excess temperature, device
    case FaultCode::kOutputEncoder: return 0x7310;           // sensor: speed/position
    case FaultCode::kMotorEncoder: return 0x7310;
    case FaultCode::kOverVoltage: return 0x3210;             // DC link over-voltage
    case FaultCode::kUnderVoltage: return 0x3220;            // DC link under-voltage
    case FaultCode::kOverCurrent: return 0x2310;             // continuous over-current
    case FaultCode::kCommandExpired: return 0x8130;          // life guard / heartbeat error
    case FaultCode::kSpringOverDeflection: return 0xff01;    // device specific
    case FaultCode::kImu: return 0x7300;                     // sensor
    case FaultCode::kCommunication: return 0x8100;           // communication, generic
    case FaultCode::kNeighborLink: return 0x8200;            // protocol error
    case FaultCode::kConfiguration: return 0x6300;           // data set (software)
    case FaultCode::kInternal: return 0x6000;                // software, generic
    case FaultCode::kLimitThermalDerate: return 0x4200;      // temperature, device (warning)
    case FaultCode::kLimitPwmSaturated: return 0xff10;
    case FaultCode::kLimitTorqueClamped: return 0xff11;
    case FaultCode::kLimitPositionTarget: return 0xff12;
    case FaultCode::kLimitJointStop: return 0xff13;
    case FaultCode::kLimitVelocity: return 0xff14;
    case FaultCode::kLimitBusVoltage: return 0x3200;         // voltage inside the device
    case FaultCode::kLimitSpringDeflection: return 0xff15;
  }
  return 0x1000;  // generic error
}

Emcy EmcyForFault(FaultCode code, uint32_t fault_mask) {
  Emcy e;
  e.error_code = EmcyErrorCode(code);
  if (code != FaultCode::kNone || fault_mask != 0) {
    uint8_t reg = 0;
    switch (e.error_code & 0xf000) {
      case 0x2000: reg |= kErrRegCurrent; break;
      case 0x3000: reg |= kErrRegVoltage; break;
      case 0x4000: reg |= kErrRegTemperature; break;
      case 0x8000: reg |= kErrRegCommunication; break;
      case 0xf000: reg |= kErrRegManufacturer; break;
      default: break;
    }
    if (fault_mask != 0 || IsFault(code)) reg |= kErrRegGeneric;
    e.error_register = reg;
  }
  e.manufacturer[0] = static_cast<uint8_t>(code);
  StoreLe32(&e.manufacturer[1], fault_mask);
  return e;
}

FaultCode FaultFromEmcy(const Emcy& emcy) {
  if (emcy.error_code == 0x0000) return FaultCode::kNone;
  const uint8_t m = emcy.manufacturer[0];
  if (m != 0 && IsKnownFaultCode(m) && EmcyErrorCode(static_cast<FaultCode>(m)) == emcy.error_code) {
    return static_cast<FaultCode>(m);
  }
  // A device that is not a snaked module (or an unknown code): map by the CiA 301 class.
  switch (emcy.error_code & 0xff00) {
    case 0x2300: case 0x2200: case 0x2100: case 0x2000: return FaultCode::kOverCurrent;
    case 0x3100: case 0x3200:
      return (emcy.error_code == 0x3220 || emcy.error_code == 0x3120) ? FaultCode::kUnderVoltage
                                                                      : FaultCode::kOverVoltage;
    case 0x4000: case 0x4100: case 0x4200: case 0x4300: return FaultCode::kOverTemperature;
    case 0x7300:
      return (emcy.error_code & 0xfff0) == 0x7310 ? FaultCode::kOutputEncoder : FaultCode::kImu;
    case 0x8100:
      return emcy.error_code == 0x8130 ? FaultCode::kCommandExpired : FaultCode::kCommunication;
    case 0x8200: return FaultCode::kCommunication;
    case 0x6000: case 0x6100: case 0x6200: case 0x6300: return FaultCode::kInternal;
    default: return FaultCode::kInternal;
  }
}

}  // namespace snake::protocol::canopen
