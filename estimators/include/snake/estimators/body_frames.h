#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

#include "snake/estimators/virtual_chassis.h"

// The four body frames of Table 4.6 (thesis Ch. 4.1, 4.5.3; thesis_estimation.md 3.8) behind
// one strategy, so the estimator and the accuracy benchmark can switch between them.
namespace snake::estimators {

enum class BodyFrameKind : uint8_t {
  kHeadFixed,           // origin and orientation of the head module
  kHeadOrientationCom,  // origin at the geometric centre p_bar, orientation of the head module
  kVirtualChassis,      // p_bar and the SVD principal axes (VirtualChassis)
  kShapeMatching,       // p_bar and the Wahba shape-matching orientation (ShapeMatchingChassis)
};

/// "head_fixed", "head_orientation_com", "virtual_chassis", "shape_matching".
std::string_view BodyFrameKindName(BodyFrameKind kind);
std::optional<BodyFrameKind> BodyFrameKindFromName(std::string_view name);

struct BodyFrameOptions {
  BodyFrameKind kind = BodyFrameKind::kVirtualChassis;
  /// Module count, head index and (for the two chassis) the thresholds; head_index also picks
  /// the module of the head-based frames.
  VirtualChassisOptions chassis;
};

class BodyFrame {
 public:
  /// @throws std::invalid_argument naming the bad option.
  explicit BodyFrame(const BodyFrameOptions& options = {});

  BodyFrameKind kind() const { return options_.kind; }

  /// The body frame of `modules` (poses in the base frame). The two chassis keep the state
  /// they need (previous frame or shape); the head-based frames are functions of the current
  /// poses and report zero singular values and no flags. Allocation-free.
  ChainStatus Compute(std::span<const Eigen::Isometry3d> modules, BodyFrameEstimate* out);

  /// Forgets the previous frame or shape.
  void Reset();

 private:
  BodyFrameOptions options_;
  VirtualChassis chassis_;
  ShapeMatchingChassis shape_matching_;
};

}  // namespace snake::estimators
