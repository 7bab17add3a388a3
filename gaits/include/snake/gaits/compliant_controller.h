#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

#include "snake/common/gait_function.h"
#include "snake/gaits/gait_generator.h"
#include "snake/gaits/joint_limits.h"
#include "snake/gaits/parameter_control.h"

// Gait-based compliant control (thesis 3.1.3-3.1.5, 5.1; gait spec 4): every tick each gait
// parameter is commanded by its ParameterControl (manual, compliant = estimate + rho, automatic),
// and the joints are commanded theta = g(alpha_cmd) with the shared gait function, the joint
// limits applied last.
//
//   CompliantController ctl(PositionComplianceProfile());        // allocates here only
//   GaitParameterEkf ekf(...);                                   // the caller runs the EKF
//   each 20 Hz tick:                                             // (gait spec 4.2's order)
//     ekf.Update(feedback, {.rates_per_s = ctl.commanded_rates_per_s()});
//     ctl.Update({ekf.params(), external, dt}, joint_commands);  // noexcept, allocation-free
//
// Generic over the parameter vector of a common::GaitModel (helix / pole climbing [gamma, A, nu],
// serpenoid, pipe gaits), in the gait function's order and units, the EKF's.
//
// The compliant law is exact (C1): alpha_cmd = alpha_hat + rho with no filter between them.
// Only what the operator sets is smoothed, by a rate limit (operator_slew_per_s), so that no
// operator action steps a joint:
//   - a new rho: the effective rho moves to it at the slew rate (then the law is exact again);
//   - a manual value: the command moves to it at the slew rate, on top of the manual rate;
//   - a mode switch: the new mode starts from the last command (switching to compliant, the
//     effective rho starts at alpha_cmd - alpha_hat; to automatic, an offset alpha_cmd - external
//     decays to 0; to manual, the command carries on from where it is) and slews to its law;
//   - a manual rate (gamma' = omega) takes effect at once: it changes a velocity, not a position.
// A rate limit, unlike a low-pass, reaches the operator's value in finite time, after which
// the law holds exactly.
namespace snake::gaits {

inline constexpr int kMaxGaitParameters = common::kMaxGaitParameters;

/// The Ch. 3 helix [gamma, A, nu] in the library's conventions (reading 2: gamma in cycles).
common::GaitFunctionOptions HelixGaitOptions(int joint_count);
/// Slew rates of operator-set values per parameter of a model, chosen so that one parameter
/// slewing moves no joint faster than about 1 rad/s (a third of the 3.456 rad/s limit) for up to
/// 16 joints and A <= pi/2: helix gamma 0.1 cycles/s (|d theta / d gamma| <= 2 pi A <= 9.9 rad
/// per cycle), A 0.5 rad/s (|d theta / d A| <= 1), nu 0.002 cycles/module/s (<= 2 pi A n). Not
/// thesis values. Unused entries are +inf.
std::array<double, kMaxGaitParameters> DefaultOperatorSlew(common::GaitModel model);

struct CompliantControllerOptions {
  /// The gait function (model, joints, conventions): must equal the EKF's measurement model.
  common::GaitFunctionOptions gait = HelixGaitOptions(16);
  /// Per parameter, in the model's order (common::ParameterCount(model) entries used).
  std::array<ParameterControl, kMaxGaitParameters> controls{};
  /// The first command (the EKF starts from it: gait spec 3.7). Finite.
  std::array<double, kMaxGaitParameters> initial_command{};
  /// Slew rate of operator-set values, in the parameter's unit per second: > 0, +inf = none.
  std::array<double, kMaxGaitParameters> operator_slew_per_s = DefaultOperatorSlew(common::GaitModel::kHelix);
  /// true: compliant parameters start with an effective rho of 0 (the command equal to the
  /// estimate) and slew to rho, like switching compliance on; false: exact from the first tick.
  bool slew_rho_at_start = true;
  JointLimits limits;
  /// Longest accepted tick, (0, 10] s.
  double max_time_step_s = 0.5;
};

/// Thesis 3.2.1, curvature compliance on a pole (gait spec 4.3): the helix with gamma manual at
/// omega (0.2 cycles/s: the spec's closed-loop cases, not a thesis value), A compliant with
/// rho = 0.1 rad, nu manual and fixed at 0.015 cycles/module. Starts at A = initial_amplitude_rad.
CompliantControllerOptions CurvatureComplianceProfile(int joint_count = 16, double omega_cycles_s = 0.2,
                                                      double initial_amplitude_rad = 1.2);
/// Thesis 3.2.2, position compliance: A compliant (rho 0.1 rad) and gamma compliant (rho 0.05
/// cycles), nu manual 0.015.
CompliantControllerOptions PositionComplianceProfile(int joint_count = 16, double initial_amplitude_rad = 1.2);

/// One tick's inputs.
struct CompliantInput {
  /// alpha_hat, parameter_count() entries (the EKF's params()).
  std::span<const double> estimate;
  /// Automatic parameters' values (parameter_count() entries; the others are ignored). May be
  /// empty when no parameter is automatic.
  std::span<const double> external;
  double dt_s = 0.05;
};

struct CompliantResult : JointLimitReport {
  /// kOk / kLimited: commands written. kBadTimeStep (dt not in (0, max_time_step_s]),
  /// kNonFinite (a used estimate or external value, or the gait, not finite): the last joint
  /// command is repeated and the state is unchanged. kWrongSize: output of the wrong size
  /// (nothing written), or an input span of the wrong size (last command repeated).
  GaitStatus status = GaitStatus::kOk;
  /// Some operator-set value (rho, manual value, a mode switch's offset) is still slewing.
  bool slewing = false;
};

/// Per-parameter state, apart from the configuration (inspectable for telemetry and tests).
struct CompliantControllerState {
  std::array<ParameterControl, kMaxGaitParameters> controls{};  // as last set by the operator
  std::array<double, kMaxGaitParameters> command{};             // alpha_cmd
  std::array<double, kMaxGaitParameters> rate_per_s{};          // alpha'_cmd (angles unwrapped)
  std::array<double, kMaxGaitParameters> effective_rho{};       // compliant: slews to controls' rho
  std::array<double, kMaxGaitParameters> automatic_offset{};    // automatic: slews to 0
  std::array<double, kMaxGaitParameters> manual_pending{};      // manual: what is left to add
  std::array<bool, kMaxGaitParameters> capture{};               // mode switched: capture next tick
  std::array<double, kMaxJoints> last_joint_command_rad{};
  uint64_t ticks = 0;
};

class CompliantController {
 public:
  /// @throws std::invalid_argument naming a bad option (controls[i].rho, operator_slew_per_s[i],
  /// initial_command[i], limits.*, max_time_step_s, gait.*), its value and the valid range.
  explicit CompliantController(const CompliantControllerOptions& options);

  const CompliantControllerOptions& options() const { return options_; }
  /// New joint limits (a daemon's reload), from the next step. False, and nothing changes,
  /// unless min < max and the speed is positive. No allocation.
  bool SetJointLimits(const JointLimits& l) noexcept {
    if (!(l.min_joint_angle_rad < l.max_joint_angle_rad) || !(l.max_joint_velocity_rad_s > 0)) return false;
    options_.limits = l;
    return true;
  }
  const CompliantControllerState& state() const { return state_; }
  const common::GaitFunction& gait() const { return gait_; }
  int joint_count() const { return gait_.joint_count(); }
  int parameter_count() const { return p_; }
  std::span<const double> command() const { return std::span<const double>(state_.command).first(P()); }
  /// alpha'_cmd from the last two commands, for the EKF's mixing (3.7): pass it to the next
  /// GaitParameterEkf::Update as GaitCommand::rates_per_s. Angle parameters (a pipe bend's phi,
  /// the serpenoid's delta) are differentiated unwrapped. Before the first tick: the manual
  /// rates, 0 for the other modes.
  std::span<const double> commanded_rates_per_s() const {
    return std::span<const double>(state_.rate_per_s).first(P());
  }
  std::span<const double> last_joint_command_rad() const {
    return std::span<const double>(state_.last_joint_command_rad).first(static_cast<std::size_t>(joint_count()));
  }

  /// Operator: a parameter's mode, rho or manual rate (transitions per the header comment).
  /// Allocation-free. @throws std::invalid_argument for a bad index or control; state unchanged.
  void SetControl(int parameter, const ParameterControl& control);
  /// Operator: moves a manual parameter's command to `value` at its slew rate.
  /// @throws std::invalid_argument for a bad index, a parameter not in manual mode, or a
  /// non-finite value.
  void SetManualValue(int parameter, double value);
  /// Restarts from a command and the chain's actual pose (the next ticks move from it within
  /// the velocity limit). Pending slews are dropped; compliant parameters' effective rho
  /// restarts per slew_rho_at_start. @throws std::invalid_argument on wrong sizes or non-finite
  /// values.
  void Reset(std::span<const double> command, std::span<const double> joint_angles_rad);

  /// One control tick: real-time safe (no allocation, no exception).
  CompliantResult Update(const CompliantInput& input, std::span<double> joint_angles_rad) noexcept;

 private:
  std::size_t P() const { return static_cast<std::size_t>(p_); }
  bool IsAngle(int i) const { return is_angle_[static_cast<std::size_t>(i)]; }
  void CheckIndex(int parameter, const char* who) const;
  void StartControls();

  CompliantControllerOptions options_;
  common::GaitFunction gait_;
  int p_ = 0;
  std::array<bool, kMaxGaitParameters> is_angle_{};
  CompliantControllerState state_;
};

}  // namespace snake::gaits
