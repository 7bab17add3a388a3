#pragma once

#include <cstdint>

// The physics of one series-elastic actuator module (thesis Ch. 8, Fig. 8.3; spec
// thesis_sea_control.md section 3). All quantities are referred to the module output (after
// the gearbox): J = eta^2 * I_m is the reflected motor inertia, b_m the output-referred motor
// damping (reading A20).
//
//   J   * th_g''   = tau_mot - b_m th_g' - k_s (th_g - th_out) - b_s (th_g' - th_out')
//   I_l * th_out'' = k_s (th_g - th_out) + b_s (th_g' - th_out') - b_l th_out' - tau_friction
//                    - tau_stop + tau_ext
//
// tau_ext is the torque the environment applies to the output (positive accelerates it).
// Integration: semi-implicit (symplectic) Euler, sub-stepped (default 20 kHz inside a 1 ms
// control tick), because the 1 kHz zero-order-hold controller already adds negative damping
// (spec 3.3, A10b) and explicit Euler would add more.
namespace snake::vcan_sim {

enum class MotorModel : uint8_t {
  /// "Model B": PWM duty d sets the winding voltage d * V; current (d V - K_e eta th_g') / R_w,
  /// limited by the driver's current limit; torque eta * K_t * efficiency * current. Back-EMF
  /// gives the no-load speed (3.24 rad/s at 48 V) and about 2.07 N*m*s/rad of damping.
  kVoltageDrive,
  /// "Model A" of the spec (the thesis's Ch. 8 model): torque source tau = clamp(d * tau_stall,
  /// +-torque_limit), no back-EMF; the only velocity loss is b_m. Used to reproduce Ch. 8.
  kTorqueSource,
};

struct SeaPlantParams {
  // Spring (Table 8.1). App. B says 12 N*m/rad where Ch. 8 says 8: reading A1 takes 8.
  double spring_constant_Nm_rad = 8.0;
  double spring_damping_Nms_rad = 0.02;
  // Gear and motor (Table 8.1, and the External constants of spec 1.4).
  double gear_ratio = 349.0;
  double rotor_inertia_kgm2 = 5.1e-7;
  // Output-referred motor/gear damping. Table 8.1's 0.5 was identified with Model A, where it
  // stands in for back-EMF too; with the voltage drive back-EMF is modelled, so the default
  // keeps only a small mechanical loss (spec 3.3: "set b_m to about 0" for Model B).
  double motor_damping_Nms_rad = 0.05;
  MotorModel motor_model = MotorModel::kVoltageDrive;
  double supply_voltage_V = 48.0;
  double winding_resistance_ohm = 69.9;
  double torque_constant_Nm_A = 0.0374;
  double back_emf_V_s_rad = 0.04244;  // motor-side K_e = 1 / (225 rpm/V in rad/s/V)
  double gear_efficiency = 0.75;
  double current_limit_A = 1.0;       // driver limit (the stall current at 48 V is 0.687 A)
  double torque_limit_Nm = 7.0;       // Model A clamp (Table B.1)
  double stall_torque_Nm = 7.0;       // Model A: torque at |PWM| = 1
  double resting_current_A = 0.040;   // module electronics (Table B.1), for the bus current
  // Output load (the rest of the robot as seen by this joint, lumped).
  double load_inertia_kgm2 = 0.01;
  double load_damping_Nms_rad = 0.0;
  double output_friction_Nm = 0.0;    // Coulomb friction of the output (shaft seals: 0.1-0.2)
  double friction_velocity_rad_s = 0.005;  // tanh regularisation of the Coulomb friction
  // Mechanical joint stop (+-90 degrees, App. B.1) as a stiff one-sided spring-damper.
  double joint_limit_rad = 1.5707963267948966;
  double stop_stiffness_Nm_rad = 300.0;
  double stop_damping_Nms_rad = 3.0;
  /// Output clamped rigidly (the torque-bandwidth test of spec 3.5): th_out stays 0.
  bool clamped_output = false;
  int substeps = 20;  // per control tick

  /// The thesis model of Ch. 8 used by the spec's test cases: Model A, b_m = 0.5, 7 N*m.
  static SeaPlantParams ThesisModelA();
};

struct SeaState {
  double motor_rad = 0;       // th_g: spring-input angle, output-referred
  double motor_rate_rad_s = 0;
  double output_rad = 0;      // th_out
  double output_rate_rad_s = 0;
  double output_accel_rad_s2 = 0;
  // Results of the last step (averaged over its sub-steps where that is what a sensor sees).
  double motor_torque_Nm = 0;    // tau_mot, output-referred
  double winding_current_A = 0;  // signed
  double supply_current_A = 0;   // drawn from the bus, resting current included
  double spring_torque_Nm = 0;   // true k_s delta + b_s delta'
  double reaction_torque_Nm = 0; // clamped output: what a load cell would read
  bool at_joint_stop = false;
};

class SeaPlant {
 public:
  explicit SeaPlant(const SeaPlantParams& params) : params_(params) {}

  /// Advances by dt with the PWM duty held (zero-order hold) and a constant external torque.
  /// Real-time safe.
  void Step(double pwm, double external_torque_Nm, double dt);

  const SeaState& state() const { return state_; }
  SeaState* mutable_state() { return &state_; }
  const SeaPlantParams& params() const { return params_; }
  /// For the spring-softening fault: the true stiffness may drift from the firmware's.
  void set_spring_constant(double k_Nm_rad) { params_.spring_constant_Nm_rad = k_Nm_rad; }
  double reflected_inertia_kgm2() const {
    return params_.gear_ratio * params_.gear_ratio * params_.rotor_inertia_kgm2;
  }

 private:
  SeaPlantParams params_;
  SeaState state_;
};

}  // namespace snake::vcan_sim
