#pragma once

#include <array>
#include <cstdint>
#include <numbers>
#include <span>
#include <string_view>

#include "snake/common/gait_function.h"

// The joint limits every joint command of this library goes through last (the gait generator's
// and the compliant controller's): first the joint angle is clamped to [min, max], then the step
// from the last command to at most max_velocity x dt. Every clamp is reported per joint. One
// copy of the code, so both command paths clamp identically.
namespace snake::gaits {

inline constexpr int kMaxJoints = common::kMaxGaitJoints;

struct JointLimits {
  /// Joint range: +-90 deg (thesis 2.3.2, App. B; gait spec 1.1). min < max, within [-pi, pi].
  double min_joint_angle_rad = -std::numbers::pi / 2;
  double max_joint_angle_rad = std::numbers::pi / 2;
  /// Joint speed: the SEA Snake's 33 RPM = 3.456 rad/s (App. B). > 0; +inf disables the limit.
  double max_joint_velocity_rad_s = 33.0 * 2.0 * std::numbers::pi / 60.0;
};

/// @throws std::invalid_argument "<owner>min_joint_angle_rad = <value> is outside the valid
/// range ..." for the first bad field (owner is a prefix such as "GaitGeneratorOptions::").
void Validate(const JointLimits& limits, std::string_view owner);

/// Per-joint limit flags (bits).
enum JointLimitFlag : uint8_t {
  kJointNotLimited = 0,
  kJointAngleLimited = 1,     // the desired angle was outside [min, max]
  kJointVelocityLimited = 2,  // the step to it was larger than max velocity x dt
};

/// What the limits did on one tick.
struct JointLimitReport {
  int angle_limited_joints = 0;
  int velocity_limited_joints = 0;
  std::array<uint8_t, kMaxJoints> joint_flags{};  // JointLimitFlag bits, joint_count entries used
  bool limited() const { return angle_limited_joints + velocity_limited_joints > 0; }
};

/// Clamps `desired` (m entries) into the range, then each step from `last_command` (m entries,
/// in range) to max velocity x dt_s (dt_s > 0), and writes the result to `out` and to
/// `last_command`. Real-time safe. The report's joint_flags are rewritten for the m joints.
void ApplyJointLimits(const JointLimits& limits, double dt_s, std::span<const double> desired,
                      std::span<double> last_command, std::span<double> out, JointLimitReport* report) noexcept;

}  // namespace snake::gaits
