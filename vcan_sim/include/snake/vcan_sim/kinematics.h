#pragma once

#include <span>
#include <vector>

#include <Eigen/Geometry>

// Kinematics of an emulated chain, written independently of snake_estimators so that the
// ground truth does not share the estimator's conventions or bugs (thesis_estimation.md 7.6:
// "ground truth independent of the filter model").
//
// Geometry (../shared/notes/sea-snake-geometry.md, from the SEA Snake URDF): each module has an
// input face (toward the head) and an output face; its joint sits joint_from_input_m beyond the
// input face and rotates the output half about the module's y axis; the output face sits
// output_from_joint_m beyond the joint; consecutive modules are twisted by twist_rad (-90 deg)
// about the backbone (z), so the joint axes alternate between two orthogonal directions (the
// lateral/dorsal alternation of the thesis). A module's frame (its IMU) is at its joint, fixed
// to the input half.
namespace snake::vcan_sim {

struct ChainGeometry {
  double joint_from_input_m = 0.0366;
  double output_from_joint_m = 0.0273;
  double twist_rad = -1.5707963267948966;
  double module_radius_m = 0.0255;  // 5.1 cm diameter (Table B.1)
  double link_length_m() const { return joint_from_input_m + output_from_joint_m; }
};

/// Module frames (at each joint, input half) in the chain's base frame (the head module's
/// input face). `out` must hold one pose per joint angle.
void ForwardKinematics(const ChainGeometry& g, std::span<const double> joint_rad,
                       std::span<Eigen::Isometry3d> out);

enum class BodyFrameKind : uint8_t {
  /// Centroid of the module positions with the principal axes of their scatter (x the longest,
  /// z = x cross y), signs kept continuous in time: the thesis's virtual chassis, computed here
  /// from the 3x3 scatter matrix's eigenvectors rather than an SVD of the positions.
  kVirtualChassis,
  /// The head module's frame.
  kHead,
};

/// Tracks the body frame of a chain over time (sign continuity needs the previous frame).
class BodyFrameTracker {
 public:
  explicit BodyFrameTracker(BodyFrameKind kind) : kind_(kind) {}

  /// Body frame in the base frame for these module poses. With `commit` false the previous
  /// frame is used for continuity but not replaced (for nearby, projected shapes).
  Eigen::Isometry3d Compute(std::span<const Eigen::Isometry3d> modules, bool commit);
  void Reset() { have_previous_ = false; }

 private:
  BodyFrameKind kind_;
  bool have_previous_ = false;
  Eigen::Matrix3d previous_ = Eigen::Matrix3d::Identity();
};

/// Rotation vector of R (log map), |result| <= pi.
Eigen::Vector3d LogSO3(const Eigen::Matrix3d& R);

}  // namespace snake::vcan_sim
