#pragma once

// Closed loop of one module's firmware and plant with noise-free sensors, for the spec's
// numbered test cases (thesis_sea_control.md section 12: control dt 1 ms, plant semi-implicit
// Euler at 20 kHz, D on the measured torque as a backward difference, noise-free sensors).
#include <cmath>
#include <vector>

#include "snake/vcan_sim/firmware.h"
#include "snake/vcan_sim/sea_plant.h"

namespace snake::vcan_sim::testing {

inline constexpr double kTauStall = 7.0;  // Model A: torque at |PWM| = 1
/// For the spec's linear ("no saturation") cases: the PWM clamp at +-1 must not bind, so the
/// test maps a duty of 1 to 1e7 N*m (plant and firmware alike; the loop is unchanged).
inline constexpr double kTauStallLinear = 1e7;

/// Firmware gains in the spec's dimensionless form (output-referred motor torque per N*m of
/// torque error): the firmware stores PWM per N*m, so divide by tau_stall (spec 5.2).
inline FirmwareConfig DimensionlessTorqueLoop(double kp, double kd_s, double ff,
                                              double tau_stall = kTauStall) {
  FirmwareConfig c;
  c.torque = PidGains{kp / tau_stall, 0, kd_s / tau_stall, 0, 0, 100.0, kNaN, true, false};
  c.torque_feedforward_pwm_per_Nm = ff / tau_stall;
  c.velocity_filter_hz = 0;  // unfiltered backward difference (T13)
  c.torque_filter_hz = 0;    // the spec's runs act on the raw deflection torque
  c.command_lifetime_ms = 0; // no watchdog in the spec's runs
  c.deflection_fault_rad = 1e9;
  c.deflection_warn_rad = 1e9;
  c.speed_limit_rad_s = 1e9;
  c.torque_reference_max_Nm = 1e9;
  return c;
}

/// K_d at critical damping of the fixed-output motor mode (spec section 7, step 3).
inline double KdCritical(double kp, const SeaPlantParams& p) {
  const double J = p.gear_ratio * p.gear_ratio * p.rotor_inertia_kgm2;
  return (2 * std::sqrt(p.spring_constant_Nm_rad * (1 + kp) * J) - p.motor_damping_Nms_rad -
          p.spring_damping_Nms_rad) /
         p.spring_constant_Nm_rad;
}

struct SeaLoop {
  SeaLoop(const FirmwareConfig& fc, const SeaPlantParams& pp) : firmware(fc), plant(pp) {}

  /// Runs `seconds` of 1 kHz ticks; `external_Nm` acts on the output. Records tau_meas,
  /// theta_out and the PWM of every tick.
  void Run(double seconds, double external_Nm = 0) {
    const int ticks = static_cast<int>(std::lround(seconds / dt));
    for (int i = 0; i < ticks; ++i) {
      SensorReadings r;
      r.output_rad = plant.state().output_rad;
      r.motor_rad = plant.state().motor_rad;
      r.current_A = 0;
      r.bus_voltage_V = 48;
      r.board_C = 25;
      const double pwm = firmware.Tick(r, t, dt);
      torque.push_back(firmware.status().torque_Nm);
      position.push_back(firmware.status().position_rad);
      pwm_log.push_back(pwm);
      plant.Step(pwm, external_Nm, dt);
      t += dt;
    }
  }
  void Command(const CommandUpdate& u) { firmware.ApplyCommand(u, t); }

  Firmware firmware;
  SeaPlant plant;
  double t = 0;
  double dt = 1e-3;
  std::vector<double> torque, position, pwm_log;
};

/// Step-response figures of a recorded signal that starts at 0 and settles at `final`.
struct StepFigures {
  double final = 0;
  double overshoot = 0;    // fraction of final
  double rise_10_90_s = 0;
  double settling_2pct_s = 0;
};

inline StepFigures Figures(const std::vector<double>& y, double dt, double final) {
  StepFigures f;
  f.final = final;
  double peak = y[0];
  int t10 = -1, t90 = -1, last_out = 0;
  for (size_t i = 0; i < y.size(); ++i) {
    peak = std::max(peak, y[i]);
    if (t10 < 0 && y[i] >= 0.1 * final) t10 = static_cast<int>(i);
    if (t90 < 0 && y[i] >= 0.9 * final) t90 = static_cast<int>(i);
    if (std::abs(y[i] - final) > 0.02 * std::abs(final)) last_out = static_cast<int>(i);
  }
  f.overshoot = (peak - final) / final;
  f.rise_10_90_s = (t90 - t10) * dt;
  f.settling_2pct_s = (last_out + 1) * dt;
  return f;
}

}  // namespace snake::vcan_sim::testing
