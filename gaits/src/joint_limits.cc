#include "snake/gaits/joint_limits.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace snake::gaits {
namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void Bad(std::string_view owner, const char* name, double value, const char* valid) {
  char buf[240];
  std::snprintf(buf, sizeof buf, "%.*s%s = %.9g is outside the valid range %s", static_cast<int>(owner.size()),
                owner.data(), name, value, valid);
  throw std::invalid_argument(buf);
}

}  // namespace

void Validate(const JointLimits& o, std::string_view owner) {
  if (!std::isfinite(o.min_joint_angle_rad) || o.min_joint_angle_rad < -kPi) {
    Bad(owner, "min_joint_angle_rad", o.min_joint_angle_rad, "[-pi, max_joint_angle_rad) rad");
  }
  if (!std::isfinite(o.max_joint_angle_rad) || o.max_joint_angle_rad > kPi ||
      o.max_joint_angle_rad <= o.min_joint_angle_rad) {
    Bad(owner, "max_joint_angle_rad", o.max_joint_angle_rad, "(min_joint_angle_rad, pi] rad");
  }
  if (std::isnan(o.max_joint_velocity_rad_s) || o.max_joint_velocity_rad_s <= 0) {
    Bad(owner, "max_joint_velocity_rad_s", o.max_joint_velocity_rad_s, "(0, inf] rad/s");
  }
}

void ApplyJointLimits(const JointLimits& limits, double dt_s, std::span<const double> desired,
                      std::span<double> last_command, std::span<double> out, JointLimitReport* r) noexcept {
  const double max_step = limits.max_joint_velocity_rad_s * dt_s;  // +inf stays +inf (dt > 0)
  const bool velocity_limit = std::isfinite(limits.max_joint_velocity_rad_s);
  r->angle_limited_joints = 0;
  r->velocity_limited_joints = 0;
  for (std::size_t i = 0; i < desired.size(); ++i) {
    uint8_t flags = kJointNotLimited;
    double q = desired[i];
    if (q < limits.min_joint_angle_rad || q > limits.max_joint_angle_rad) {
      q = std::clamp(q, limits.min_joint_angle_rad, limits.max_joint_angle_rad);
      flags |= kJointAngleLimited;
      ++r->angle_limited_joints;
    }
    // The last command is in range, so a step toward q stays in range.
    const double last = last_command[i];
    if (velocity_limit && std::abs(q - last) > max_step) {
      q = last + std::copysign(max_step, q - last);
      flags |= kJointVelocityLimited;
      ++r->velocity_limited_joints;
    }
    r->joint_flags[i] = flags;
    out[i] = q;
    last_command[i] = q;
  }
}

}  // namespace snake::gaits
