#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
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

/// Mean of the module positions (equal weights: the thesis's geometric centre, A.2).
Eigen::Vector3d ModuleCentroid(std::span<const Eigen::Isometry3d> modules);

/// The chain's mean orientation, in the frame the module poses are given in: the chordal
/// (SVD-projected) mean of the module orientations with each module's built-in twist removed
/// (R_i Rz(-i twist), the identity for every module of a straight chain), so that only the
/// joints' bending counts. Modules within 60 deg of the middle module count fully; beyond
/// that their weight falls smoothly (C2) to 0 at 90 deg, which keeps the mean defined where a
/// plain mean cancels out (a coil of about one turn); see kinematics.cc for the bound.
/// Axes: x along the backbone toward the head, y = -y and z = -x of the (untwisted) module
/// frames, so a straight chain's mean frame has the thesis's VC convention (x toward the head).
/// A smooth function of the module poses for every shape; allocation-free.
Eigen::Matrix3d MeanModuleRotation(const ChainGeometry& g, std::span<const Eigen::Isometry3d> modules);

enum class BodyFrameKind : uint8_t {
  /// Centroid of the module positions with MeanModuleRotation(): a frame that moves smoothly
  /// and boundedly with the joint angles whatever the shape (straight, planar, coiled).
  kModuleMean,
  /// Centroid of the module positions with the principal axes of their scatter (x the longest,
  /// z = x cross y), signs kept continuous in time: the thesis's virtual chassis (A.2),
  /// computed here from the 3x3 scatter matrix's eigenvectors rather than an SVD of the
  /// positions. Axes the shape leaves undetermined (A.4: a straight chain, a ring) are taken
  /// from the mean rotation. Not smooth near such shapes: there a small bend can swing it by
  /// up to 90 deg (A.4 class 1 and 2).
  kVirtualChassis,
  /// The head module's frame.
  kHead,
};

/// Scenario names: "module_mean", "virtual_chassis", "head"; nullopt for anything else.
std::optional<BodyFrameKind> BodyFrameKindFromName(std::string_view name);
std::string_view BodyFrameKindName(BodyFrameKind kind);

/// Where a virtual chassis takes the axes its shape leaves undetermined from the mean frame,
/// by the gap between two eigenvalues of the position scatter (S^2) relative to the largest:
/// fully below `ambiguous_gap_ratio`, not at all above `determined_gap_ratio`, blended in
/// between (log scale). The defaults are wide, for an anchor (the blend spreads the A.4 turn
/// over as much bending as possible); the truth's are narrow (ChainConfig).
struct VirtualChassisBlend {
  double ambiguous_gap_ratio = 1e-4;
  double determined_gap_ratio = 1e-2;
};

/// Tracks a body frame of a chain over time (the virtual chassis's sign continuity needs the
/// previous frame; the other kinds are functions of the current poses alone).
class BodyFrameTracker {
 public:
  explicit BodyFrameTracker(BodyFrameKind kind, const ChainGeometry& geometry = {},
                            const VirtualChassisBlend& blend = {});

  /// Body frame in the frame the module poses are given in. With `commit` false the previous
  /// frame is used for continuity but not replaced (for nearby, projected shapes).
  /// `mean_rotation`: MeanModuleRotation() of these poses, if the caller has it (a virtual
  /// chassis then does not compute it again). Allocation-free.
  Eigen::Isometry3d Compute(std::span<const Eigen::Isometry3d> modules, bool commit,
                            const Eigen::Matrix3d* mean_rotation = nullptr);
  void Reset() { have_previous_ = false; }
  BodyFrameKind kind() const { return kind_; }
  /// The singular values S1 >= S2 >= S3 of the zero-mean position matrix (A.3) at the last
  /// Compute() of a virtual chassis (m); zero for the other kinds. Two nearly equal values
  /// flag the A.4 ambiguous shapes (S2 ~ S3 ~ 0: straight).
  const Eigen::Vector3d& singular_values_m() const { return singular_values_m_; }

 private:
  Eigen::Isometry3d VirtualChassis(std::span<const Eigen::Isometry3d> modules, bool commit,
                                   const Eigen::Matrix3d& mean);

  BodyFrameKind kind_;
  ChainGeometry geometry_;
  double ambiguous_log10_ = -4, determined_log10_ = -2;
  bool have_previous_ = false;
  Eigen::Matrix3d previous_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d singular_values_m_ = Eigen::Vector3d::Zero();
};

/// Rotation vector of R (log map), |result| <= pi.
Eigen::Vector3d LogSO3(const Eigen::Matrix3d& R);

}  // namespace snake::vcan_sim
