#pragma once

#include <cstdint>
#include <string_view>

namespace snake::protocol {

/// Fault and limit codes, mirrored 1:1 from protocol/proto/snake/v1/faults.proto (a test checks
/// every value). 1..31 are latched faults (cleared only by an explicit clear-fault request);
/// 32..63 are self-clearing "limiting" reasons.
enum class FaultCode : uint8_t {
  kNone = 0,
  kOverTemperature = 1,
  kOutputEncoder = 2,
  kMotorEncoder = 3,
  kOverVoltage = 4,
  kUnderVoltage = 5,
  kOverCurrent = 6,
  kCommandExpired = 7,
  kSpringOverDeflection = 8,
  kImu = 9,
  kCommunication = 10,
  kNeighborLink = 11,
  kConfiguration = 12,
  kInternal = 13,

  kLimitThermalDerate = 32,
  kLimitPwmSaturated = 33,
  kLimitTorqueClamped = 34,
  kLimitPositionTarget = 35,
  kLimitJointStop = 36,
  kLimitVelocity = 37,
  kLimitBusVoltage = 38,
  kLimitSpringDeflection = 39,
};

inline constexpr uint8_t kFirstLimitCode = 32;
inline constexpr uint8_t kLastFaultCode = 13;
inline constexpr uint8_t kLastLimitCode = 39;

/// True for the latched fault codes 1..31.
constexpr bool IsFault(FaultCode c) {
  const auto v = static_cast<uint8_t>(c);
  return v >= 1 && v < kFirstLimitCode;
}
/// True for the self-clearing limit codes 32..63.
constexpr bool IsLimit(FaultCode c) {
  const auto v = static_cast<uint8_t>(c);
  return v >= kFirstLimitCode && v < 64;
}
/// True when `value` names one of the codes above.
bool IsKnownFaultCode(uint32_t value);

/// Bit of `c` in the fault mask (faults) or the limit mask (limits); 0 for kNone.
constexpr uint32_t FaultMaskBit(FaultCode c) {
  const auto v = static_cast<uint8_t>(c);
  if (IsFault(c)) return 1u << (v - 1);
  if (IsLimit(c)) return 1u << (v - kFirstLimitCode);
  return 0;
}

/// Stable lower-case name, e.g. "over_temperature", "limit_thermal_derate"; "unknown" otherwise.
std::string_view FaultName(FaultCode c);

}  // namespace snake::protocol
