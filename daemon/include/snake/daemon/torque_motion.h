#pragma once

#include <string_view>

#include "snake/daemon/mission_host.h"
#include "snake/gaits/low_impedance.h"

// A mission's Ch. 9 torque motion (ControlCommand::Kind::kMotion) as the gaits library's
// options, shared by the mission host, which validates it off the control thread (the library
// names a bad option by throwing), and the control cycle, which then builds it without a throw.
// The arguments are in the language's base units (daemon::MissionSchema): roll_in_shape nu
// (N*m/rad), max_torque (N*m); sliding lambda (N*m, the square-root law), head_amplitude (N*m),
// head_frequency (rad/s), max_torque. Arguments left out keep the library's defaults.
namespace snake::daemon {

struct TorqueMotionOptions {
  bool roll_in_shape = false;  // else sliding
  gaits::RollInShapeOptions roll;
  gaits::SlidingOptions sliding;
};

/// What BuildTorqueMotion found wrong: `what` (a static string, "" when nothing) about `name`
/// (the unknown motion or argument, a view into the command).
struct TorqueMotionError {
  const char* what = "";
  std::string_view name;
  bool ok() const { return what[0] == '\0'; }
};

/// Fills `out` from `command` for a chain of `joint_count` joints: an unknown motion or
/// argument is an error; the library's range checks are not made here. Real-time safe.
TorqueMotionError BuildTorqueMotion(const ControlCommand& command, int joint_count, bool head_joint_lateral,
                                    TorqueMotionOptions* out) noexcept;

/// Setup and mission threads: "" when the motion can run, else why not (BuildTorqueMotion's
/// reason, or the library's message for a bad option, e.g. nu = 0).
std::string TorqueMotionProblem(const ControlCommand& command, int joint_count, bool head_joint_lateral);

}  // namespace snake::daemon
