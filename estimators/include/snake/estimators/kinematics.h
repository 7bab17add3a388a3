#pragma once

#include <cstdint>
#include <span>
#include <string_view>

#include <Eigen/Core>
#include <Eigen/Geometry>

// Forward kinematics of a chain of 1-DOF modules in one common frame (thesis Ch. 2.3, Fig. 2.7:
// every link pose is expressed in a single frame, not relative to the previous link).
//
// Geometry (../shared/notes/sea-snake-geometry.md, the SEA Snake URDF): each module has an
// input face (toward the head) and an output face. Its joint sits joint_from_input_m beyond the
// input face and turns the output half about the module's y axis; the output face sits
// output_from_joint_m beyond the joint. The backbone runs along each module's +z (away from the
// head). Consecutive modules are twisted by twist_rad (-90 deg) about the backbone, so in a
// common frame the joint axes alternate between two orthogonal directions: the thesis's
// lateral/dorsal alternation. A module's frame (its IMU) is at its joint, fixed to the input
// half, so joint i moves modules i+1 ... m-1 and not module i.
//
// These are the conventions of the emulator (vcan_sim), written again here on purpose: the
// emulator is the ground truth and must not share this code (thesis_estimation.md 7.6).
//
// Which joints are "lateral": with the default body frames' up (-x of the head module, see
// virtual_chassis.h), joint 0 turns about a horizontal axis of a level straight chain, so the
// even joints (0-based) are dorsal and the odd ones lateral. The thesis's Fig. 2.3 numbers its
// lateral joints 1, 3, ... (1-based, the same joints as 0, 2, ...); the difference is a labelling
// of the head's roll by 90 deg, not a different chain. Nothing here depends on the labels.
namespace snake::estimators {

/// Largest chain the fixed, allocation-free buffers of this library hold.
inline constexpr int kMaxModules = 64;

/// Result of a per-cycle computation (setup code throws std::invalid_argument instead).
enum class ChainStatus : uint8_t {
  kOk,
  kWrongSize,        // a span's size differs from the configured module count
  kNonFinite,        // NaN or infinite input
  kDegenerateShape,  // the shape determines no frame (all module positions coincide)
};
std::string_view ChainStatusName(ChainStatus status);

struct KinematicsOptions {
  int module_count = 16;                         // 1 ... kMaxModules
  double joint_from_input_m = 0.0366;            // notes: joint 36.6 mm beyond the input face
  double output_from_joint_m = 0.0273;           // notes: output face 27.3 mm beyond the joint
  double twist_rad = -1.5707963267948966;        // notes: consecutive modules twisted by -90 deg
  double link_length_m() const { return joint_from_input_m + output_from_joint_m; }
};

/// Geometric Jacobian of one module frame: column j is d(frame)/d(theta_j) with rows 0-2 the
/// angular part (dR = [J_w dtheta]x R, in the base frame) and rows 3-5 the linear part (the
/// derivative of the module position in the base frame). Fixed maximum size: no heap.
using ModuleJacobian = Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::ColMajor, 6, kMaxModules>;

class ChainKinematics {
 public:
  /// @throws std::invalid_argument naming the bad option (module_count outside 1 ... 64,
  /// negative or non-finite lengths, a zero link length, a non-finite twist).
  explicit ChainKinematics(const KinematicsOptions& options = {});

  const KinematicsOptions& options() const { return options_; }
  int module_count() const { return options_.module_count; }

  /// Module frames (at each joint, input half) in the base frame, the head module's input
  /// face. `joint_rad` and `module_in_base` must both have module_count() entries.
  /// Allocation-free; on an error `module_in_base` is left unchanged.
  ChainStatus ForwardKinematics(std::span<const double> joint_rad,
                                std::span<Eigen::Isometry3d> module_in_base) const;

  /// Jacobian of module `module` w.r.t. all joint angles, from the poses ForwardKinematics()
  /// returned: joint j < module contributes angular a_j and linear a_j x (p_module - p_j), with
  /// a_j = the y axis of module j (its joint axis through p_j); joints j >= module contribute 0.
  /// The spec's measurement model (4.5) differentiates numerically through the virtual chassis
  /// and does not need this; it is here because it is exact and cheap (O(m)), for velocity
  /// kinematics and for checking the finite differences. Allocation-free.
  ChainStatus Jacobian(std::span<const Eigen::Isometry3d> module_in_base, int module,
                       ModuleJacobian* out) const;

 private:
  KinematicsOptions options_;
  Eigen::Matrix3d twist_;  // Rz(twist_rad)
};

}  // namespace snake::estimators
