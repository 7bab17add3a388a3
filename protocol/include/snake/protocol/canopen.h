#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

#include "snake/protocol/can_frame.h"
#include "snake/protocol/fault_codes.h"
#include "snake/protocol/status.h"

// CiA 301 predefined connection set: COB-ID = function code + node-ID, and the small fixed-format
// services (NMT, SYNC, EMCY, heartbeat). SDO, PDO and LSS have headers of their own.
// All functions are pure: frames in, values out.
namespace snake::protocol::canopen {

inline constexpr uint8_t kMinNodeId = 1;
inline constexpr uint8_t kMaxNodeId = 127;
/// CiA 305: the node-ID of a device that has none yet ("unconfigured").
inline constexpr uint8_t kUnconfiguredNodeId = 0xff;

enum class FunctionCode : uint16_t {
  kNmt = 0x000,
  kSync = 0x080,  // node-ID 0
  kEmcy = 0x080,  // + node-ID 1..127
  kTime = 0x100,
  kTpdo1 = 0x180,
  kRpdo1 = 0x200,
  kTpdo2 = 0x280,
  kRpdo2 = 0x300,
  kTpdo3 = 0x380,
  kRpdo3 = 0x400,
  kTpdo4 = 0x480,
  kRpdo4 = 0x500,
  kSdoTx = 0x580,  // server -> client (module replies)
  kSdoRx = 0x600,  // client -> server (host requests)
  kHeartbeat = 0x700,
};

inline constexpr uint32_t kLssSlaveToMasterId = 0x7e4;
inline constexpr uint32_t kLssMasterToSlaveId = 0x7e5;

constexpr uint32_t CobId(FunctionCode fc, uint8_t node_id) {
  return static_cast<uint32_t>(fc) + node_id;
}

/// What a received 11-bit identifier is, in the predefined connection set.
enum class Service : uint8_t {
  kUnknown, kNmt, kSync, kEmcy, kTime, kTpdo, kRpdo, kSdoTx, kSdoRx, kHeartbeat, kLssMaster,
  kLssSlave,
};
struct CobIdInfo {
  Service service = Service::kUnknown;
  uint8_t node_id = 0;    // 1..127 for node-addressed services, 0 otherwise
  uint8_t pdo_number = 0; // 1..4 for TPDO/RPDO
};
CobIdInfo ClassifyCobId(uint32_t id11);
std::string_view ServiceName(Service s);

// ---- NMT (COB-ID 0x000, 2 bytes: command specifier, node-ID or 0 for all) ----
enum class NmtCommand : uint8_t {
  kStart = 0x01,
  kStop = 0x02,
  kEnterPreOperational = 0x80,
  kResetNode = 0x81,
  kResetCommunication = 0x82,
};
CanFrame EncodeNmt(NmtCommand command, uint8_t node_id /* 0 = all nodes */);
DecodeStatus DecodeNmt(const CanFrame& frame, NmtCommand* command, uint8_t* node_id);
std::string_view NmtCommandName(NmtCommand c);

// ---- Heartbeat (0x700 + node, 1 byte: NMT state) ----
enum class NmtState : uint8_t {
  kBootUp = 0x00,
  kStopped = 0x04,
  kOperational = 0x05,
  kPreOperational = 0x7f,
};
CanFrame EncodeHeartbeat(uint8_t node_id, NmtState state);
DecodeStatus DecodeHeartbeat(const CanFrame& frame, uint8_t* node_id, NmtState* state);
std::string_view NmtStateName(NmtState s);

// ---- SYNC (0x080, 0 bytes, or 1 byte counter 1..240 when 0x1019 is set) ----
CanFrame EncodeSync(std::optional<uint8_t> counter = std::nullopt);
DecodeStatus DecodeSync(const CanFrame& frame, std::optional<uint8_t>* counter);

// ---- EMCY (0x080 + node, 8 bytes) ----
// CiA 301 7.2.7: error code (u16), error register 0x1001 (u8), 5 manufacturer bytes.
// snaked's manufacturer bytes: [0] = snaked FaultCode, [1..4] = the module's whole fault mask
// (u32, little-endian) at the time of the event, so one EMCY tells the full state.
struct Emcy {
  uint16_t error_code = 0;
  uint8_t error_register = 0;
  std::array<uint8_t, 5> manufacturer{};
};

// Error register bits (object 0x1001).
inline constexpr uint8_t kErrRegGeneric = 0x01;
inline constexpr uint8_t kErrRegCurrent = 0x02;
inline constexpr uint8_t kErrRegVoltage = 0x04;
inline constexpr uint8_t kErrRegTemperature = 0x08;
inline constexpr uint8_t kErrRegCommunication = 0x10;
inline constexpr uint8_t kErrRegManufacturer = 0x80;

CanFrame EncodeEmcy(uint8_t node_id, const Emcy& emcy);
DecodeStatus DecodeEmcy(const CanFrame& frame, uint8_t* node_id, Emcy* emcy);

/// The EMCY a module sends when `code` becomes active (kNone: the "error reset" EMCY, code
/// 0x0000). `fault_mask` is the module's whole fault mask after the event.
Emcy EmcyForFault(FaultCode code, uint32_t fault_mask);
/// CiA 301 error code for one of our fault codes (e.g. over-temperature -> 0x4210).
uint16_t EmcyErrorCode(FaultCode code);
/// Maps a received EMCY to our fault code: manufacturer byte 0 when it holds a known code,
/// otherwise by the CiA 301 error-code class (0x42xx -> over-temperature, ...).
/// Error code 0x0000 gives kNone.
FaultCode FaultFromEmcy(const Emcy& emcy);

}  // namespace snake::protocol::canopen
