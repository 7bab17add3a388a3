#pragma once

#include <cstdint>
#include <span>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "snake/estimators/kinematics.h"
#include "snake/estimators/virtual_chassis.h"

// The helix centreline refinement of the virtual chassis (thesis A.3.3, eq. A.5-A.6;
// thesis_estimation.md 3.3). For pipe crawling and pole climbing the shape is a helix, S2 ~ S3,
// and for a wide helix the first principal axis is not the helix axis. The refinement fits the
// line l(s) = a + v s that leaves every link at the same distance (a cylinder):
//   d_i = |a + ((p_i - a) . v) v - p_i|              (A.5)
//   error(a, v) = sum_i (d_i - mean(d))^2             (A.6)
// started from the SVD solution (a = p_bar, v = v1) with random restarts near it.
//
// Readings (spec 3.3): |v| = 1, parametrised by two angles, and a by an offset perpendicular to
// the start axis (4 degrees of freedom, no gauge freedom); z along v, its sign continuous with
// a previous axis or else toward the head; y the unit perpendicular from the centreline to the
// reference link; x = y cross z (right-handed; the text's z cross y would be left-handed);
// origin the foot of the perpendicular from p_bar onto the centreline.
//
// The thesis minimised A.6 with Nelder-Mead. A.6 is a sum of squares, so this uses
// Levenberg-Marquardt (Eigen's unsupported NonLinearOptimization module, a port of MINPACK's
// lmdif) on the residuals d_i - mean(d): the same objective, from a maintained library, with far
// fewer evaluations. It allocates, and it is not for the control cycle: the thesis itself
// replaces it with lookup tables or the chassis of the commanded gait in real time (A.3.5).
namespace snake::estimators {

struct HelixCentrelineOptions {
  int module_count = 16;  // 5 ... kMaxModules (4 parameters need at least 5 residuals)
  int head_index = 0;     // the sign of z without a previous axis: toward the head
  int reference_index = -1;  // the link that fixes y; -1: the middle link, module_count / 2
  /// Restarts near the SVD start, besides the start itself (spec 3.3's reading: 5-10 restarts,
  /// perturbations of 10-20 deg and 0.1-0.3 of the radius).
  int restarts = 8;
  /// Start axes: 1 = the first principal axis only (the thesis's SVD start); 3 (default) = each
  /// principal axis, each with its restarts. A wide helix (pole climbing) can have its axis
  /// along the third principal axis, 90 deg from the first, where restarts "in the vicinity"
  /// of the first do not reach.
  int principal_axis_starts = 3;
  double restart_angle_rad = 0.26;       // sigma of each axis angle of a restart (15 deg)
  double restart_offset_fraction = 0.2;  // sigma of the axis offset, times the start's mean distance
  uint64_t seed = 1;                     // restarts are reproducible
  int max_evaluations = 2000;            // per start (Levenberg-Marquardt's maxfev)
};

struct HelixCentrelineEstimate {
  /// The refined body frame: z along the centreline, y toward the reference link, x = y x z,
  /// origin the foot of p_bar, in the base frame of the module poses.
  Eigen::Isometry3d body_in_base = Eigen::Isometry3d::Identity();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // v, unit
  double radius_m = 0;             // mean(d_i): the helix radius
  double residual_m2 = 0;          // A.6 at the result
  double start_residual_m2 = 0;    // A.6 at the SVD start (a = p_bar, v = v1)
  int start_axis = 0;              // the principal axis (0, 1, 2) whose start gave the result
  double start_angle_rad = 0;      // angle between v and the first principal axis
  int starts = 0;                  // starts run: principal_axis_starts x (1 + restarts)
  long evaluations = 0;            // A.6 evaluations over all starts
};

class HelixCentreline {
 public:
  /// @throws std::invalid_argument naming the bad option.
  explicit HelixCentreline(const HelixCentrelineOptions& options = {});

  const HelixCentrelineOptions& options() const { return options_; }

  /// The refined frame of `modules` (poses in the base frame). `previous_axis`: the last axis,
  /// for the sign of z (null: toward the head). kWrongSize, kNonFinite, or kDegenerateShape when
  /// the reference link lies on the fitted centreline (no y).
  ChainStatus Compute(std::span<const Eigen::Isometry3d> modules, const Eigen::Vector3d* previous_axis,
                      HelixCentrelineEstimate* out) const;

  /// A.6 for the line through `point` along unit `axis`.
  static double Residual(std::span<const Eigen::Vector3d> positions_m, const Eigen::Vector3d& point,
                         const Eigen::Vector3d& axis);

 private:
  HelixCentrelineOptions options_;
  VirtualChassis chassis_;
};

}  // namespace snake::estimators
