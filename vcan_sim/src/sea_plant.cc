#include "snake/vcan_sim/sea_plant.h"

#include <algorithm>
#include <cmath>

namespace snake::vcan_sim {

SeaPlantParams SeaPlantParams::ThesisModelA() {
  SeaPlantParams p;
  p.motor_model = MotorModel::kTorqueSource;
  p.motor_damping_Nms_rad = 0.5;
  p.torque_limit_Nm = 7.0;
  p.stall_torque_Nm = 7.0;
  return p;
}

void SeaPlant::Step(double pwm, double external_torque_Nm, double dt) {
  const SeaPlantParams& p = params_;
  const int n = std::max(1, p.substeps);
  const double h = dt / n;
  const double inv_J = 1.0 / reflected_inertia_kgm2();
  const double inv_load = 1.0 / p.load_inertia_kgm2;
  const double d = std::clamp(pwm, -1.0, 1.0);
  // Loop invariants of the motor model (the sub-steps are the emulator's hot path).
  const double torque_per_amp = p.gear_ratio * p.torque_constant_Nm_A * p.gear_efficiency;
  const double drive_V = d * p.supply_voltage_V;
  const double emf_per_rate = p.back_emf_V_s_rad * p.gear_ratio;
  const double inv_R = 1.0 / p.winding_resistance_ohm;
  const bool torque_source = p.motor_model == MotorModel::kTorqueSource;
  const double source_tau = std::clamp(d * p.stall_torque_Nm, -p.torque_limit_Nm, p.torque_limit_Nm);
  const double inv_friction_v = 1.0 / p.friction_velocity_rad_s;
  SeaState& s = state_;
  double sum_tau = 0, sum_current = 0, sum_spring = 0, sum_accel = 0;
  bool stop = false;
  for (int i = 0; i < n; ++i) {
    double current = 0;
    double tau_mot = 0;
    if (torque_source) {
      tau_mot = source_tau;
      current = source_tau / torque_per_amp;  // spec 8.3, Model A
    } else {
      current = std::clamp((drive_V - emf_per_rate * s.motor_rate_rad_s) * inv_R, -p.current_limit_A,
                           p.current_limit_A);
      tau_mot = torque_per_amp * current;
    }
    const double delta = s.motor_rad - s.output_rad;
    const double delta_rate = s.motor_rate_rad_s - s.output_rate_rad_s;
    const double tau_spring = p.spring_constant_Nm_rad * delta + p.spring_damping_Nms_rad * delta_rate;
    const double motor_accel = (tau_mot - p.motor_damping_Nms_rad * s.motor_rate_rad_s - tau_spring) * inv_J;
    double output_accel = 0;
    if (!p.clamped_output) {
      double tau = tau_spring - p.load_damping_Nms_rad * s.output_rate_rad_s + external_torque_Nm;
      if (p.output_friction_Nm > 0) tau -= p.output_friction_Nm * std::tanh(s.output_rate_rad_s * inv_friction_v);
      const double over = std::abs(s.output_rad) - p.joint_limit_rad;
      if (over > 0) {
        const double sign = s.output_rad > 0 ? 1.0 : -1.0;
        double tau_stop = sign * p.stop_stiffness_Nm_rad * over;
        // Damp only motion into the stop, so the stop does not stick.
        if (s.output_rate_rad_s * sign > 0) tau_stop += p.stop_damping_Nms_rad * s.output_rate_rad_s;
        tau -= tau_stop;
        stop = true;
      }
      output_accel = tau * inv_load;
    }
    // Semi-implicit Euler: velocities first, then positions with the new velocities.
    s.motor_rate_rad_s += motor_accel * h;
    s.motor_rad += s.motor_rate_rad_s * h;
    if (!p.clamped_output) {
      s.output_rate_rad_s += output_accel * h;
      s.output_rad += s.output_rate_rad_s * h;
    }
    sum_tau += tau_mot;
    sum_current += current;
    sum_spring += tau_spring;
    sum_accel += output_accel;
  }
  const double inv_n = 1.0 / n;
  s.motor_torque_Nm = sum_tau * inv_n;
  s.winding_current_A = sum_current * inv_n;
  s.supply_current_A = std::abs(d * s.winding_current_A) + p.resting_current_A;
  s.spring_torque_Nm = sum_spring * inv_n;
  s.output_accel_rad_s2 = sum_accel * inv_n;
  s.reaction_torque_Nm = p.clamped_output ? s.spring_torque_Nm : 0;
  s.at_joint_stop = stop;
}

}  // namespace snake::vcan_sim
