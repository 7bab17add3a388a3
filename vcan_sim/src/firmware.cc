#include "snake/vcan_sim/firmware.h"

#include <algorithm>
#include <cmath>

namespace snake::vcan_sim {
namespace {

using protocol::FaultCode;
using protocol::FaultMaskBit;

constexpr double kTwoPi = 6.283185307179586;

bool Present(double v) { return !std::isnan(v); }

}  // namespace

Firmware::Firmware(const FirmwareConfig& config) : config_(config), thermal_(config.thermal) {
  Reset(25.0);
}

void Firmware::Reset(double board_C) {
  status_ = FirmwareStatus{};  // a reboot clears setpoints and latched faults
  thermal_ = ThermalEstimator(config_.thermal);
  thermal_.Reset(board_C);
  status_.winding_C = board_C;
  status_.housing_C = board_C;
  PidReset(&position_state_);
  PidReset(&velocity_state_);
  PidReset(&torque_state_);
  have_previous_position_ = false;
  filtered_velocity_ = 0;
  filtered_torque_ = 0;
  have_torque_ = false;
  last_command_s_ = 0;
}

bool Firmware::motion_allowed() const { return status_.fault_mask == 0; }

bool Firmware::ApplyCommand(const CommandUpdate& u, double now_s) {
  if (!motion_allowed()) return false;
  if (u.has_position) status_.position_command_rad = u.position_rad;
  if (u.has_velocity) status_.velocity_command_rad_s = u.velocity_rad_s;
  if (u.has_torque) status_.torque_command_Nm = u.torque_Nm;
  if (u.has_pwm) status_.pwm_command = u.pwm;
  last_command_s_ = now_s;
  status_.command_expired = false;
  return true;
}

void Firmware::RaiseFault(FaultCode code) { status_.fault_mask |= FaultMaskBit(code); }

uint32_t Firmware::ClearFaults() {
  uint32_t keep = 0;
  const uint32_t m = status_.fault_mask;
  const auto still = [&](FaultCode c, bool cause_present) {
    if ((m & FaultMaskBit(c)) && cause_present) keep |= FaultMaskBit(c);
  };
  still(FaultCode::kOverTemperature, status_.winding_C >= config_.thermal_clear_C);
  still(FaultCode::kSpringOverDeflection,
        std::abs(status_.deflection_rad) >= config_.deflection_warn_rad);
  status_.fault_mask = keep;
  if (!(keep & FaultMaskBit(FaultCode::kCommandExpired))) status_.command_expired = false;
  return keep;
}

void Firmware::SetLimit(FaultCode code, bool active) {
  if (active) status_.limit_mask |= FaultMaskBit(code);
}

void Firmware::ExpireCommand() {
  const double position = status_.position_rad;
  status_.position_command_rad = kNaN;
  status_.velocity_command_rad_s = kNaN;
  status_.torque_command_Nm = kNaN;
  status_.pwm_command = kNaN;
  switch (config_.lifetime_policy) {
    case LifetimePolicy::kZeroTorque:
      break;
    case LifetimePolicy::kHoldPosition:
      status_.position_command_rad = position;
      break;
    case LifetimePolicy::kDamp:
      status_.velocity_command_rad_s = 0.0;
      break;
  }
  status_.command_expired = true;
  RaiseFault(FaultCode::kCommandExpired);
}

void Firmware::CheckSupervision(const SensorReadings& s, double deflection) {
  const double d = std::abs(deflection);
  if (d > config_.deflection_fault_rad) RaiseFault(FaultCode::kSpringOverDeflection);
  SetLimit(FaultCode::kLimitSpringDeflection, d > config_.deflection_warn_rad);
  if (status_.winding_C >= config_.thermal_max_C) RaiseFault(FaultCode::kOverTemperature);
  if (s.bus_voltage_V < config_.under_voltage_V) RaiseFault(FaultCode::kUnderVoltage);
  if (s.bus_voltage_V > config_.over_voltage_V) RaiseFault(FaultCode::kOverVoltage);
  if (std::abs(s.current_A) > config_.over_current_A) RaiseFault(FaultCode::kOverCurrent);
  SetLimit(FaultCode::kLimitVelocity, std::abs(status_.velocity_rad_s) > config_.speed_limit_rad_s);
}

double Firmware::Tick(const SensorReadings& s, double now_s, double dt) {
  FirmwareStatus& st = status_;
  st.limit_mask = 0;

  // Measurements (spec 5.3).
  st.position_rad = s.output_rad;
  if (have_previous_position_) {
    const double raw = (s.output_rad - previous_position_) / dt;
    if (config_.velocity_filter_hz > 0) {
      const double a = dt / (dt + 1.0 / (kTwoPi * config_.velocity_filter_hz));
      filtered_velocity_ += a * (raw - filtered_velocity_);
    } else {
      filtered_velocity_ = raw;
    }
  }
  previous_position_ = s.output_rad;
  have_previous_position_ = true;
  st.velocity_rad_s = filtered_velocity_;
  st.motor_rad = s.motor_rad;
  st.deflection_rad = s.motor_rad - s.output_rad;
  st.torque_Nm = config_.spring_constant_Nm_rad * (st.deflection_rad - config_.deflection_offset_rad);
  if (config_.torque_filter_hz > 0 && have_torque_) {
    const double a = dt / (dt + 1.0 / (kTwoPi * config_.torque_filter_hz));
    filtered_torque_ += a * (st.torque_Nm - filtered_torque_);
  } else {
    filtered_torque_ = st.torque_Nm;
  }
  have_torque_ = true;

  thermal_.Step(s.current_A, s.board_C, dt);
  st.winding_C = thermal_.winding_C();
  st.housing_C = thermal_.housing_C();

  CheckSupervision(s, st.deflection_rad);

  // Command-lifetime watchdog: only a held setpoint can expire.
  const bool commanding = Present(st.position_command_rad) || Present(st.velocity_command_rad_s) ||
                          Present(st.torque_command_Nm) || Present(st.pwm_command);
  if (commanding && !st.command_expired && config_.command_lifetime_ms > 0 &&
      now_s - last_command_s_ > config_.command_lifetime_ms * 1e-3) {
    ExpireCommand();
  }

  // Any latched fault other than an expired command stops the motor and drops the setpoints,
  // so nothing moves again until the host clears the fault and commands anew.
  const uint32_t hard_faults = st.fault_mask & ~FaultMaskBit(FaultCode::kCommandExpired);
  if (hard_faults != 0) {
    st.position_command_rad = kNaN;
    st.velocity_command_rad_s = kNaN;
    st.torque_command_Nm = kNaN;
    st.pwm_command = kNaN;
  }

  double u = 0;
  st.torque_reference_Nm = 0;
  if (Present(st.pwm_command)) {
    u = st.pwm_command;  // test-only direct duty: bypasses the loops, not the derating
    PidReset(&position_state_);
    PidReset(&velocity_state_);
    PidReset(&torque_state_);
  } else if (Present(st.position_command_rad) || Present(st.velocity_command_rad_s) ||
             Present(st.torque_command_Nm)) {
    double tau_ref = Present(st.torque_command_Nm) ? st.torque_command_Nm : 0.0;
    if (Present(st.position_command_rad)) {
      const double target =
          std::clamp(st.position_command_rad, -config_.position_limit_rad, config_.position_limit_rad);
      SetLimit(FaultCode::kLimitPositionTarget, target != st.position_command_rad);
      tau_ref += PidStep(config_.position, &position_state_, target, st.position_rad, dt);
    } else {
      PidReset(&position_state_);  // loop enable by presence (spec 5.3)
    }
    if (Present(st.velocity_command_rad_s)) {
      tau_ref += PidStep(config_.velocity, &velocity_state_, st.velocity_command_rad_s,
                         st.velocity_rad_s, dt);
    } else {
      PidReset(&velocity_state_);
    }
    const double clamped = std::clamp(tau_ref, -config_.torque_reference_max_Nm,
                                      config_.torque_reference_max_Nm);
    SetLimit(FaultCode::kLimitTorqueClamped, clamped != tau_ref);
    st.torque_reference_Nm = clamped;
    u = PidStep(config_.torque, &torque_state_, clamped, filtered_torque_, dt) +
        config_.torque_feedforward_pwm_per_Nm * clamped;
  } else {
    // Nothing commanded: the motor is released (PWM 0), not held at zero torque.
    PidReset(&position_state_);
    PidReset(&velocity_state_);
    PidReset(&torque_state_);
  }
  const double saturated = std::clamp(u, -1.0, 1.0);
  SetLimit(FaultCode::kLimitPwmSaturated, saturated != u);
  st.pwm_limit = ThermalDerating(st.winding_C, config_.thermal_warn_C, config_.thermal_max_C);
  SetLimit(FaultCode::kLimitThermalDerate, st.pwm_limit < 1.0);
  st.pwm = std::clamp(saturated, -st.pwm_limit, st.pwm_limit);
  if (hard_faults != 0) st.pwm = 0;
  return st.pwm;
}

}  // namespace snake::vcan_sim
