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

double SeaPlant::MotorTorque(double pwm, double motor_rate, double* current_A) const {
  const SeaPlantParams& p = params_;
  const double d = std::clamp(pwm, -1.0, 1.0);
  const double torque_per_amp = p.gear_ratio * p.torque_constant_Nm_A * p.gear_efficiency;
  if (p.motor_model == MotorModel::kTorqueSource) {
    const double tau = std::clamp(d * p.stall_torque_Nm, -p.torque_limit_Nm, p.torque_limit_Nm);
    *current_A = tau / torque_per_amp;  // spec 8.3, Model A
    return tau;
  }
  const double back_emf_V = p.back_emf_V_s_rad * p.gear_ratio * motor_rate;
  const double current = std::clamp((d * p.supply_voltage_V - back_emf_V) / p.winding_resistance_ohm,
                                    -p.current_limit_A, p.current_limit_A);
  *current_A = current;
  return torque_per_amp * current;
}

void SeaPlant::Step(double pwm, double external_torque_Nm, double dt) {
  const SeaPlantParams& p = params_;
  const int n = std::max(1, p.substeps);
  const double h = dt / n;
  const double J = reflected_inertia_kgm2();
  SeaState& s = state_;
  double sum_tau = 0, sum_current = 0, sum_supply = 0, sum_spring = 0, sum_accel = 0;
  bool stop = false;
  for (int i = 0; i < n; ++i) {
    double current = 0;
    const double tau_mot = MotorTorque(pwm, s.motor_rate_rad_s, &current);
    const double delta = s.motor_rad - s.output_rad;
    const double delta_rate = s.motor_rate_rad_s - s.output_rate_rad_s;
    const double tau_spring = p.spring_constant_Nm_rad * delta + p.spring_damping_Nms_rad * delta_rate;
    const double motor_accel =
        (tau_mot - p.motor_damping_Nms_rad * s.motor_rate_rad_s - tau_spring) / J;
    double output_accel = 0;
    if (!p.clamped_output) {
      const double friction =
          p.output_friction_Nm * std::tanh(s.output_rate_rad_s / p.friction_velocity_rad_s);
      double tau_stop = 0;
      const double over = std::abs(s.output_rad) - p.joint_limit_rad;
      if (over > 0) {
        const double sign = s.output_rad > 0 ? 1.0 : -1.0;
        tau_stop = sign * p.stop_stiffness_Nm_rad * over;
        // Damp only motion into the stop, so the stop does not stick.
        if (s.output_rate_rad_s * sign > 0) tau_stop += p.stop_damping_Nms_rad * s.output_rate_rad_s;
        stop = true;
      }
      output_accel = (tau_spring - p.load_damping_Nms_rad * s.output_rate_rad_s - friction -
                      tau_stop + external_torque_Nm) /
                     p.load_inertia_kgm2;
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
    sum_supply += std::abs(std::clamp(pwm, -1.0, 1.0) * current);
    sum_spring += tau_spring;
    sum_accel += output_accel;
  }
  s.motor_torque_Nm = sum_tau / n;
  s.winding_current_A = sum_current / n;
  s.supply_current_A = sum_supply / n + p.resting_current_A;
  s.spring_torque_Nm = sum_spring / n;
  s.output_accel_rad_s2 = sum_accel / n;
  s.reaction_torque_Nm = p.clamped_output ? s.spring_torque_Nm : 0;
  s.at_joint_stop = stop;
}

}  // namespace snake::vcan_sim
