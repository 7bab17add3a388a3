#include "snake/daemon/torque_motion.h"

#include <stdexcept>
#include <string>

namespace snake::daemon {

TorqueMotionError BuildTorqueMotion(const ControlCommand& c, int joint_count, bool head_joint_lateral,
                                    TorqueMotionOptions* out) noexcept {
  const std::string_view name = c.motion;
  const auto arg = [&](int k) { return std::string_view(c.names[static_cast<std::size_t>(k)].text); };
  const auto value = [&](int k) { return c.values[static_cast<std::size_t>(k)]; };
  *out = TorqueMotionOptions{};
  if (name == "roll_in_shape") {
    out->roll_in_shape = true;
    gaits::RollInShapeOptions& o = out->roll;
    o.joint_count = joint_count;
    o.head_joint_lateral = head_joint_lateral;
    for (int k = 0; k < c.value_count; ++k) {
      if (arg(k) == "nu") {
        o.nu_Nm_rad = value(k);
      } else if (arg(k) == "max_torque") {
        o.max_torque_Nm = value(k);
      } else {
        return {"roll_in_shape has no argument ", arg(k)};
      }
    }
    return {};
  }
  if (name == "sliding") {
    gaits::SlidingOptions& o = out->sliding;
    o.joint_count = joint_count;
    o.head_joint_lateral = head_joint_lateral;
    for (int k = 0; k < c.value_count; ++k) {
      if (arg(k) == "lambda") {
        o.lambda = value(k);
      } else if (arg(k) == "head_amplitude") {
        o.head_amplitude_Nm = value(k);
      } else if (arg(k) == "head_frequency") {
        o.head_frequency_rad_s = value(k);
      } else if (arg(k) == "max_torque") {
        o.max_torque_Nm = value(k);
      } else {
        return {"sliding has no argument ", arg(k)};
      }
    }
    return {};
  }
  return {"no torque motion is called ", name};
}

std::string TorqueMotionProblem(const ControlCommand& c, int joint_count, bool head_joint_lateral) {
  TorqueMotionOptions o;
  const TorqueMotionError e = BuildTorqueMotion(c, joint_count, head_joint_lateral, &o);
  if (!e.ok()) return std::string(e.what) + std::string(e.name);
  try {
    if (o.roll_in_shape) {
      const gaits::RollInShape check(o.roll);
    } else {
      const gaits::Sliding check(o.sliding);
    }
  } catch (const std::invalid_argument& ex) {
    return ex.what();
  }
  return "";
}

}  // namespace snake::daemon
