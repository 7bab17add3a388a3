#pragma once

#include <array>
#include <cstdint>
#include <span>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "snake/estimators/kinematics.h"

// The virtual chassis (thesis Appendix A; thesis_estimation.md section 3): a body frame at the
// geometric centre of the modules with axes along the principal axes of their positions, and the
// alternative shape-matching (Wahba) virtual chassis.
//
// All poses are in one fixed "base" frame (the frame forward kinematics returns, e.g. the head
// module's input face); the result T_VC = [R p_bar; 0 1] is in that frame too, and the module
// poses in the virtual chassis are T_VC^-1 T_i (ExpressInBody()).
namespace snake::estimators {

/// Flags of a body-frame estimate (bit mask).
enum BodyFrameFlag : uint8_t {
  /// A.4 class 2: S2 small (S2/S1 <= straight_ratio or S2 < straight_s2_m): the chain is nearly
  /// straight and the principal y and z are undetermined; y and z come from the fallback frame.
  kStraight = 1u << 0,
  /// A.4 class 1: S2/S1 > ambiguous_ratio: x and y can swap between steps.
  kAmbiguousXY = 1u << 1,
  /// A.4 class 1: S3/S2 > ambiguous_ratio with S3 >= straight_s2_m (a helix, pipe crawling):
  /// y and z can swap between steps.
  kAmbiguousYZ = 1u << 2,
  /// No previous or reference frame: the initial sign rules chose the axes' signs.
  kInitialSigns = 1u << 3,
};

struct BodyFrameEstimate {
  Eigen::Isometry3d body_in_base = Eigen::Isometry3d::Identity();  // T_VC in the base frame
  /// S1 >= S2 >= S3 of the zero-mean n x 3 position matrix (A.3), in metres (zero for the
  /// head-based frames of body_frames.h).
  Eigen::Vector3d singular_values_m = Eigen::Vector3d::Zero();
  uint8_t flags = 0;  // BodyFrameFlag bits
  /// Share of the fallback (module-fixed) frame in y and z: 0 = the principal axes, 1 = fully
  /// the fallback (A.6.2's "gradual shift between frames").
  double fallback_weight = 0;
};

struct VirtualChassisOptions {
  int module_count = 16;  // 3 ... kMaxModules (the SVD needs >= 3 points, section 3.1)
  /// Index of the head module: the initial sign rule points x toward it (VC-8: an explicit
  /// index, not "row 0").
  int head_index = 0;
  /// "Up" in the head module's frame, for the initial sign of y (z . up >= 0, reading A11:
  /// "use the head z-axis when there are no inertial data") and for the straight-chain
  /// fallback frame. The default is the emulator's: -x of the SEA Snake head module is up for a
  /// level straight chain (its backbone is the module's z, so the head's z cannot be up). The
  /// spec's reference chain of section 7 (backbone along x) uses (0, 0, 1).
  Eigen::Vector3d up_in_head = Eigen::Vector3d(-1, 0, 0);
  /// Class 2 (straight) at or below this S2/S1: y and z are the fallback frame's (spec 3.5:
  /// "r21 < ~0.02"). Between it and determined_ratio the frame turns smoothly from the fallback
  /// to the principal axes (the thesis suggests a gradual shift but gives no values).
  double straight_ratio = 0.02;
  /// At or above this S2/S1 the principal axes are used alone. Must be >= straight_ratio.
  double determined_ratio = 0.05;
  /// Class 2 also when S2 is below this, in metres (spec 3.5: 1e-3 L sqrt(n) = 2.6e-4 m for 16
  /// SEA Snake modules); binding only for short chains, the ratio decides otherwise.
  double straight_s2_m = 2.6e-4;
  /// Class 1 when S2/S1 or S3/S2 exceeds this ratio (spec 3.5: "~0.9"). Only flagged: the fix
  /// for class 1 is the shape-matching chassis (A.6.2).
  double ambiguous_ratio = 0.9;
};

/// The SVD virtual chassis (A.2, eq. A.1-A.4) with the sign-continuity rule (A.2.1).
///
/// Real time (A.3.5, spec 3.1: "a 3x3 eigen-decomposition of P^T P is equivalent and
/// cheaper"): the principal axes are the eigenvectors of the 3x3 scatter P^T P, O(n), and each
/// singular value is recomputed as |P v_k| (not sqrt(lambda_k), which would lose half the digits
/// of a small S3: a planar shape gives S3 ~ 1e-14 rather than ~1e-7).
///
/// Signs: with a previous (reference) frame, x and y are flipped where their dot product with
/// the reference's is negative, then z = x cross y. Without one (reading A11): x toward the
/// head (x . (p_head - p_bar) >= 0), then y such that z . up >= 0, up = up_in_head in the
/// head's frame.
///
/// Straight and nearly straight chains (A.4 class 2; A.6.2's fix, spec 3.5's reading): x stays
/// the principal axis (S1 is always well defined), and the roll about it comes from a frame
/// fixed to the head module: z_f = up projected perpendicular to x, y_f = z_f cross x. Between
/// straight_ratio and determined_ratio of S2/S1, y turns about x from y_f toward the principal
/// y by a smoothstep weight of S2/S1. Class 1 is flagged only. The helix centreline refinement
/// (A.3.3) is not implemented (the spec marks it optional and slow; A.3.5).
class VirtualChassis {
 public:
  /// @throws std::invalid_argument naming the bad option.
  explicit VirtualChassis(const VirtualChassisOptions& options = {});

  const VirtualChassisOptions& options() const { return options_; }

  /// The virtual chassis of `modules` (module_count() poses in the base frame), with signs
  /// continuous with the previous successful Compute() (or the initial rules for the first);
  /// on success the result becomes the previous frame. Allocation-free. On an error `out` and
  /// the previous frame are left unchanged.
  ChainStatus Compute(std::span<const Eigen::Isometry3d> modules, BodyFrameEstimate* out);

  /// The same as a pure function: signs continuous with `reference` (a rotation in the base
  /// frame), or the initial rules when it is null. For the measurement model (spec 4.5), which
  /// evaluates nearby shapes against one fixed reference. Allocation-free, thread-safe.
  ChainStatus ComputeRelativeTo(std::span<const Eigen::Isometry3d> modules, const Eigen::Matrix3d* reference,
                                BodyFrameEstimate* out) const;

  /// Forgets the previous frame (the next Compute() uses the initial sign rules).
  void Reset() { has_previous_ = false; }
  bool has_previous() const { return has_previous_; }
  const Eigen::Matrix3d& previous_rotation() const { return previous_; }
  /// Sets the previous frame (e.g. the frame of a filter's posterior mean).
  void SetPrevious(const Eigen::Matrix3d& rotation) {
    previous_ = rotation;
    has_previous_ = true;
  }

 private:
  VirtualChassisOptions options_;  // configuration
  Eigen::Vector3d up_unit_;        // up_in_head, normalised
  bool has_previous_ = false;      // state: the previous frame, for sign continuity
  Eigen::Matrix3d previous_ = Eigen::Matrix3d::Identity();
};

/// The rotation R that best maps the centred point set `a` onto the centred point set `b`
/// (R a_i ~ b_i; Wahba's problem by Kabsch, eq. A.7-A.10: C = A B^T = U S V^T, R = V M U^T,
/// M = diag(1, 1, det U det V), so det R = +1 even for a mirrored set). Both sets are centred on
/// their own centroids here. kWrongSize unless both have the same size, 3 ... kMaxModules;
/// kDegenerateShape (with a rotation still written) when C has rank < 2 (a collinear set: the
/// rotation about the line is unobservable). Allocation-free.
ChainStatus WahbaRotation(std::span<const Eigen::Vector3d> a, std::span<const Eigen::Vector3d> b,
                          Eigen::Matrix3d* rotation);

/// The alternative ("shape matching") virtual chassis (A.5): origin at the centroid, and the
/// orientation that best aligns the current shape with the previous shape in the previous
/// frame, so internal shape changes disturb the frame as little as possible. It drifts relative
/// to the principal axes (spec 7.2 WA-5) and is stable for every shape but a straight one.
///
/// Readings: A = the previous shape in the previous frame, B = the current shape in the base
/// frame, both centred (A13); the first frame is the SVD virtual chassis (spec 3.6). Straight
/// chains (class 2, as VirtualChassis decides it; also the step after one) have no rotation
/// about the line: the frame then turns by the smallest rotation that carries the previous
/// principal axis onto the current one - fixed in the base (head) frame while the line does not
/// move, which is A.6.2's "body frame fixed to some module" - and the step is flagged kStraight.
class ShapeMatchingChassis {
 public:
  /// `options` as for VirtualChassis (the initial frame and the straight-chain test).
  /// @throws std::invalid_argument naming the bad option.
  explicit ShapeMatchingChassis(const VirtualChassisOptions& options = {});

  /// Allocation-free; on an error `out` and the state are left unchanged.
  ChainStatus Compute(std::span<const Eigen::Isometry3d> modules, BodyFrameEstimate* out);

  void Reset() { has_previous_ = false; }
  bool has_previous() const { return has_previous_; }

 private:
  VirtualChassis initial_;  // configuration (and the initial frame)
  int module_count_;
  // State: the previous shape in the previous frame (centred), its frame and principal axis.
  bool has_previous_ = false;
  bool previous_straight_ = false;
  Eigen::Matrix3d previous_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d previous_axis_ = Eigen::Vector3d::UnitX();
  std::array<Eigen::Vector3d, kMaxModules> previous_shape_{};
};

/// T_VC^-1 T_i for every pose: the module poses in the body frame. Sizes must match.
ChainStatus ExpressInBody(const Eigen::Isometry3d& body_in_base, std::span<const Eigen::Isometry3d> in_base,
                          std::span<Eigen::Isometry3d> in_body);

}  // namespace snake::estimators
