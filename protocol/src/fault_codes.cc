#include "snake/protocol/fault_codes.h"

namespace snake::protocol {

bool IsKnownFaultCode(uint32_t value) {
  return (value <= kLastFaultCode) || (value >= kFirstLimitCode && value <= kLastLimitCode);
}

std::string_view FaultName(FaultCode c) {
  switch (c) {
    case FaultCode::kNone: return "none";
    case FaultCode::kOverTemperature: return "over_temperature";
    case FaultCode::kOutputEncoder: return "output_encoder";
    case FaultCode::kMotorEncoder: return "motor_encoder";
    case FaultCode::kOverVoltage: return "over_voltage";
    case FaultCode::kUnderVoltage: return "under_voltage";
    case FaultCode::kOverCurrent: return "over_current";
    case FaultCode::kCommandExpired: return "command_expired";
    case FaultCode::kSpringOverDeflection: return "spring_over_deflection";
    case FaultCode::kImu: return "imu";
    case FaultCode::kCommunication: return "communication";
    case FaultCode::kNeighborLink: return "neighbor_link";
    case FaultCode::kConfiguration: return "configuration";
    case FaultCode::kInternal: return "internal";
    case FaultCode::kLimitThermalDerate: return "limit_thermal_derate";
    case FaultCode::kLimitPwmSaturated: return "limit_pwm_saturated";
    case FaultCode::kLimitTorqueClamped: return "limit_torque_clamped";
    case FaultCode::kLimitPositionTarget: return "limit_position_target";
    case FaultCode::kLimitJointStop: return "limit_joint_stop";
    case FaultCode::kLimitVelocity: return "limit_velocity";
    case FaultCode::kLimitBusVoltage: return "limit_bus_voltage";
    case FaultCode::kLimitSpringDeflection: return "limit_spring_deflection";
  }
  return "unknown";
}

}  // namespace snake::protocol
