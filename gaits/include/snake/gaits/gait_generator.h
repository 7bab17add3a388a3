#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>
#include <string_view>

#include "snake/common/gait_function.h"
#include "snake/gaits/gait_parameters.h"
#include "snake/gaits/joint_limits.h"

// The gait generator: joint-angle commands of one gait at a time, with smooth transitions and
// the joint limits applied last.
//
//   GaitGenerator gen(options);          // allocates nothing after construction
//   gen.SetGait(SidewindingParameters{});  // validates (throws); allocation-free when valid
//   auto r = gen.Evaluate(0.01, angles);   // each control tick: real-time safe, never throws
//
// Angles come from the shared gait function (snake/common/gait_function.h), the same function
// the gait-parameter EKF uses as its measurement model. The temporal part is integrated, not
// multiplied: phase += frequency dt each tick (gamma = omega t of eq. 5.3 for a constant
// frequency), so a frequency change never jumps the phase, and gamma stays unwrapped (3.1.1).
//
// Transitions (thesis 2.1: "low-pass the controller parameters to maintain smooth motion"):
//   - A parameter change within a gait reaches the gait through a first-order low-pass of every
//     numeric parameter (parameter_time_constant_s).
//   - A change of gait, switching the bending mode on or off, and Reset() blend instead: the
//     tick after the change, the offset from the last command to the new gait's angles is
//     captured and decays to 0 along a smoothstep over blend_time_s. The command is continuous
//     whatever the old gait was (also when a switch comes in the middle of a blend), and only
//     the new gait is evaluated. The new gait's phase starts at 0.
//   - Limits, applied last, in this order: joint angle (clamp to [min, max]), then joint
//     velocity (the step from the last command is at most max_joint_velocity_rad_s dt). Every
//     clamp is reported per joint in the result. These are position commands: a torque limit
//     belongs to the torque motions (low_impedance.h), not here.
namespace snake::gaits {

struct GaitGeneratorOptions {
  int joint_count = 16;            // 2 ... kMaxJoints
  bool head_joint_lateral = true;  // joint n = 1 lateral (Fig. 2.3)
  /// Pipe gaits: l_n and d_l (spec ambiguity 11), and the bend's Gaussian (ambiguity 10).
  common::PipeDiscretization discretization = common::PipeDiscretization::kEndpoints;
  double joint_length_SL = 0.0;  // <= 0: d_l = 1 / N
  common::BendGaussian gaussian = common::BendGaussian::kTwoSigmaSquared;

  /// Gait switch blend, [0, 60] s; 0 switches at once (then only the velocity limit smooths).
  double blend_time_s = 1.0;
  /// Low-pass time constant of parameter changes within a gait, [0, 60] s; 0: immediate.
  double parameter_time_constant_s = 0.5;

  /// Joint range and speed (JointLimits' defaults and meaning: +-90 deg, 3.456 rad/s).
  double min_joint_angle_rad = JointLimits{}.min_joint_angle_rad;
  double max_joint_angle_rad = JointLimits{}.max_joint_angle_rad;
  double max_joint_velocity_rad_s = JointLimits{}.max_joint_velocity_rad_s;
  /// Longest accepted tick, (0, 10] s: a stalled loop must not move the chain in one step.
  double max_time_step_s = 0.5;
};

enum class GaitStatus : uint8_t {
  kOk = 0,          // commands written, no limit acted
  kLimited = 1,     // commands written, some joint clamped (see joint_flags)
  kBadTimeStep = 2, // dt not finite, < 0 or > max_time_step_s: the last command is repeated
  kWrongSize = 3,   // output span size != joint_count: nothing written
  kNonFinite = 4,   // the gait gave a non-finite angle: the last command is repeated
};
std::string_view ToString(GaitStatus status);

/// The tick's status and gait, and what the joint limits did (JointLimitReport).
struct GaitResult : JointLimitReport {
  GaitStatus status = GaitStatus::kOk;
  GaitKind kind = GaitKind::kSerpenoid;
  bool blending = false;        // a gait-switch blend is in progress (or starts next tick)
  double blend_fraction = 1.0;  // weight of the new gait, 0 ... 1
};

/// @throws std::invalid_argument naming the first bad option, its value and its valid range.
void Validate(const GaitGeneratorOptions& options);

/// The shared gait function's options for `model` with these options' chain (joint count, head
/// joint, discretization, Gaussian; the helix phase in cycles, reading 2).
common::GaitFunctionOptions GaitFunctionOptionsFor(const GaitGeneratorOptions& options, common::GaitModel model);

/// The joint limits of these options (the generator's, and those of the controllers that form
/// joint commands themselves, such as pipe navigation).
inline JointLimits LimitsOf(const GaitGeneratorOptions& o) {
  return {o.min_joint_angle_rad, o.max_joint_angle_rad, o.max_joint_velocity_rad_s};
}

/// The generator's state, apart from its configuration (inspectable, e.g. for telemetry).
struct GaitGeneratorState {
  GaitParameters target{};   // as last commanded
  GaitParameters current{};  // low-passed toward target: what is evaluated
  /// Unwrapped phase: rad for the serpenoid family (its lateral wave), cycles for the helix and
  /// pipe gaits (gamma). kSerpenoid also integrates its dorsal wave's phase.
  double phase = 0.0;
  double dorsal_phase_rad = 0.0;
  double time_s = 0.0;  // since construction
  bool blend_pending = false;
  double blend_elapsed_s = 0.0;
  double blend_fraction = 1.0;
  std::array<double, kMaxJoints> blend_offset_rad{};
  std::array<double, kMaxJoints> last_command_rad{};
};

class GaitGenerator {
 public:
  /// Starts with `initial` (validated), blending from the straight chain (all joints 0; Reset()
  /// gives the robot's actual pose). @throws std::invalid_argument naming a bad option or
  /// parameter, its value and its valid range.
  explicit GaitGenerator(const GaitGeneratorOptions& options = {}, const GaitParameters& initial = {});

  const GaitGeneratorOptions& options() const { return options_; }
  JointLimits limits() const { return LimitsOf(options_); }
  /// New joint limits (a daemon's reload: a tightened range or speed), from the next
  /// Evaluate(). False, and nothing changes, unless min < max and the speed is positive.
  /// No allocation.
  bool SetJointLimits(const JointLimits& limits) noexcept;
  const GaitGeneratorState& state() const { return state_; }
  int joint_count() const { return options_.joint_count; }
  GaitKind kind() const { return KindOf(state_.target); }
  std::span<const double> last_command_rad() const {
    return std::span<const double>(state_.last_command_rad).first(static_cast<std::size_t>(options_.joint_count));
  }

  /// Commands a gait. The same gait with new parameters low-passes to them; another gait, or
  /// the bending mode switched on or off, blends. Allocation-free unless it throws.
  /// @throws std::invalid_argument (Validate()) for a bad parameter; the state is unchanged.
  void SetGait(const GaitParameters& parameters);

  /// The chain's actual pose (e.g. at start-up): the next ticks blend from it. Values are clamped
  /// into the joint range. @throws std::invalid_argument for a wrong size or a non-finite angle.
  void Reset(std::span<const double> joint_angles_rad);

  /// Advances by dt_s and writes the joint_count commands. Real-time safe: no allocation, no
  /// exception. Evaluate(0, ...) re-evaluates the current time (and the velocity limit then
  /// holds the last command).
  GaitResult Evaluate(double dt_s, std::span<double> joint_angles_rad) noexcept;

 private:
  void EvaluateGait(std::span<double> angles) const noexcept;

  GaitGeneratorOptions options_;
  GaitGeneratorState state_;
  common::GaitFunction serpenoid_;
  common::GaitFunction helix_;
  common::GaitFunction pipe_;
  common::GaitFunction pipe_bend_;
};

}  // namespace snake::gaits
