#pragma once

#include <cstdint>
#include <limits>

#include "snake/protocol/fault_codes.h"
#include "snake/vcan_sim/modified_pid.h"
#include "snake/vcan_sim/thermal.h"

// The module firmware's control path (thesis Fig. 8.6, App. B.3.3; spec thesis_sea_control.md
// section 5): position and velocity loops in parallel, plus the feed-forward torque, form the
// torque reference of the inner torque loop, which acts on the spring deflection and alone
// drives the motor ("final word"). It runs at 1 kHz and takes setpoints at any rate: the last
// applied setpoint is held (zero-order hold, reading A21).
//
// Not thread-safe: the owner (vcan_sim::Module) applies commands between ticks, which is what
// makes every message one transaction (spec 9.3).
namespace snake::vcan_sim {

/// What happens when no command arrives within the command lifetime (values as in meta.proto).
enum class LifetimePolicy : uint8_t {
  kZeroTorque = 1,    // drop all setpoints: PWM 0
  kHoldPosition = 2,  // hold the position measured at expiry with the position loop
  kDamp = 3,          // velocity setpoint 0 with the velocity loop only
};

struct FirmwareConfig {
  // Gains (defaults: spec sections 5-7 and the External gain file). Position and velocity loops
  // are P only and output N*m; the torque loop is PD on the measured torque and outputs PWM.
  PidGains position{5.0, 0, 0, 0, 0, 12.0, kNaN, false, false};
  PidGains velocity{0.5, 0, 0, 0, 0, 12.0, kNaN, false, false};
  PidGains torque{0.75, 0, 0.0524, 0, 0, 1.0, kNaN, true, false};
  double spring_constant_Nm_rad = 8.0;       // what the firmware believes k_s is
  double deflection_offset_rad = 0.0;        // delta_0
  /// Feed-forward of tau_ref into PWM (reading A5: on by default; 1/tau_stall = 0.1488).
  double torque_feedforward_pwm_per_Nm = 0.1488;
  double torque_reference_max_Nm = 12.0;     // clamp of tau_ref (spec 5.3)
  double position_limit_rad = 1.5707963267948966;  // targets are clamped to +-pi/2
  /// First-order low-pass on the backward-difference velocity; 0 = unfiltered (spec 5.3).
  double velocity_filter_hz = 80.0;
  /// First-order low-pass on the measured torque the torque loop acts on; 0 = unfiltered. The
  /// D term differentiates the deflection of two encoders: unfiltered, 0.5 mrad of encoder
  /// jitter becomes about 0.3 of PWM noise (and watts of winding heat at rest). Default 28 Hz:
  /// the External gain file's torque output low-pass of 0.15 per 1 ms sample (spec 5.3).
  double torque_filter_hz = 28.0;
  /// Command lifetime (0 = watchdog off) and what happens at expiry.
  uint32_t command_lifetime_ms = 250;
  LifetimePolicy lifetime_policy = LifetimePolicy::kZeroTorque;
  // Thermal protection (spec 8.4): derating from warn to max, over-temperature fault at max,
  // clearable again below clear.
  ThermalEstimatorParams thermal;
  double thermal_warn_C = 85.0;
  double thermal_max_C = 100.0;
  double thermal_clear_C = 80.0;
  // Spring (reading A2): beyond 0.6 rad the spring leaves its linear range (a limit flag);
  // beyond 1.05 rad (60 degrees, where the Ch. 7 springs fail) it is a latched fault.
  double deflection_warn_rad = 0.6;
  double deflection_fault_rad = 1.05;
  // Supply and current supervision.
  double under_voltage_V = 36.0;
  double over_voltage_V = 56.0;
  double over_current_A = 1.5;
  double speed_limit_rad_s = 3.2;  // limit flag near the no-load speed (33 rpm)
};

/// One control tick's sensor readings, as the firmware sees them (quantised and noisy).
struct SensorReadings {
  double output_rad = 0;     // output encoder
  double motor_rad = 0;      // spring-input encoder (output-referred)
  double current_A = 0;      // motor winding current
  double bus_voltage_V = 48;
  double board_C = 25;       // temperature sensor near the motor
};

/// A command update: present (non-NaN) setpoints replace the held ones. `has_*` marks fields that
/// were present in the message; a present NaN means "stop commanding this loop".
struct CommandUpdate {
  bool has_position = false, has_velocity = false, has_torque = false, has_pwm = false;
  double position_rad = kNaN;
  double velocity_rad_s = kNaN;
  double torque_Nm = kNaN;  // tau_d + feed-forward torque
  double pwm = kNaN;
  bool any() const { return has_position || has_velocity || has_torque || has_pwm; }
};

/// What the firmware is doing, published every tick.
struct FirmwareStatus {
  double position_rad = 0;      // theta_meas
  double velocity_rad_s = 0;    // filtered derivative
  double torque_Nm = 0;         // tau_meas
  double deflection_rad = 0;
  double motor_rad = 0;
  double winding_C = 25;        // estimate
  double housing_C = 25;        // estimate
  double pwm = 0;               // applied, after derating
  double pwm_limit = 1;         // derating limit
  double torque_reference_Nm = 0;
  double position_command_rad = kNaN;  // held setpoints (NaN = not commanded)
  double velocity_command_rad_s = kNaN;
  double torque_command_Nm = kNaN;
  double pwm_command = kNaN;
  uint32_t fault_mask = 0;      // bit c-1 per latched fault code c
  uint32_t limit_mask = 0;      // bit c-32 per active limit code c
  bool command_expired = false;
};

class Firmware {
 public:
  explicit Firmware(const FirmwareConfig& config);

  FirmwareConfig* mutable_config() { return &config_; }
  const FirmwareConfig& config() const { return config_; }

  /// Applies a command (between ticks). Returns false, applying nothing, while a fault other
  /// than an expired command is latched (motion needs an explicit clear first). Restarts the
  /// command-lifetime timer.
  bool ApplyCommand(const CommandUpdate& update, double now_s);
  /// Clears latched faults whose cause has gone; returns the faults still latched.
  uint32_t ClearFaults();
  /// Raises a fault from outside the control path (e.g. communication, IMU, configuration).
  void RaiseFault(protocol::FaultCode code);
  /// Forgets setpoints, integrators and filters; restarts the thermal estimate at `board_C`.
  void Reset(double board_C);

  /// One 1 kHz tick: returns the PWM duty to apply until the next tick. Real-time safe.
  double Tick(const SensorReadings& sensors, double now_s, double dt);

  const FirmwareStatus& status() const { return status_; }
  bool motion_allowed() const;

 private:
  void CheckSupervision(const SensorReadings& s, double deflection);
  void ExpireCommand();
  void SetLimit(protocol::FaultCode code, bool active);

  FirmwareConfig config_;
  FirmwareStatus status_;
  ThermalEstimator thermal_;
  PidState position_state_, velocity_state_, torque_state_;
  double last_command_s_ = 0;
  bool have_previous_position_ = false;
  double previous_position_ = 0;
  double filtered_velocity_ = 0;
  double filtered_torque_ = 0;
  bool have_torque_ = false;
};

}  // namespace snake::vcan_sim
