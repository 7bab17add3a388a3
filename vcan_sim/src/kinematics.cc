#include "snake/vcan_sim/kinematics.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Eigenvalues>

namespace snake::vcan_sim {
namespace {
// MeanModuleRotation: full weight within 60 deg of the middle module (cos >= 0.5), none
// beyond 90 deg (cos <= 0).
constexpr double kFullWeightCos = 0.5;
constexpr double kPi = 3.14159265358979323846;
constexpr double kHalfPi = 0.5 * kPi;

// The mean frame's axes in the untwisted module frame: x = -z (toward the head), y = -y,
// z = -x (a proper rotation). z = -x of the head is the "up" the previous emulator's virtual
// chassis gave a straight chain, so a level straight chain reads gravity as it did before.
Eigen::Matrix3d MeanAxes() {
  Eigen::Matrix3d d;
  d << 0, 0, -1,  //
      0, -1, 0,   //
      -1, 0, 0;
  return d;
}

// R Rz(-angle) for the angle whose cosine and sine are (c, s): removes a module's built-in
// twist about its backbone (z).
Eigen::Matrix3d Untwist(const Eigen::Matrix3d& R, double c, double s) {
  Eigen::Matrix3d a;
  a.col(0) = c * R.col(0) - s * R.col(1);
  a.col(1) = s * R.col(0) + c * R.col(1);
  a.col(2) = R.col(2);
  return a;
}

// The rotation of the polar decomposition M = R P, for det M > 0: R = U V^T of M's SVD, the
// nearest rotation. Newton's iteration X <- (z X + X^-T / z) / 2 with determinant scaling
// z = |det X|^(-1/3) (Higham 1986) converges quadratically for every nonsingular M; for the
// condition numbers MeanModuleRotation produces (<= 64) it takes about 6 steps, a few times
// cheaper than a 3x3 Jacobi SVD (this runs three times per tick).
Eigen::Matrix3d PolarRotation(const Eigen::Matrix3d& m) {
  Eigen::Matrix3d x = m;
  bool scale = true;
  for (int k = 0; k < 30; ++k) {
    // X^-T = cofactor(X) / det(X); the cofactors of a 3x3 are cross products of its columns.
    Eigen::Matrix3d cof;
    cof.col(0) = x.col(1).cross(x.col(2));
    cof.col(1) = x.col(2).cross(x.col(0));
    cof.col(2) = x.col(0).cross(x.col(1));
    const double det = x.col(0).dot(cof.col(0));
    if (!(std::abs(det) > 1e-300)) break;  // singular: cannot happen for the mean's sums
    const double z = scale ? 1.0 / std::cbrt(std::abs(det)) : 1.0;
    const Eigen::Matrix3d next = 0.5 * (z * x + cof / (z * det));
    const double change = (next - x).cwiseAbs().maxCoeff();
    x = next;
    if (change < 1e-3) scale = false;  // near convergence scaling only costs the cube root
    if (change < 1e-13) break;
  }
  return x;
}

// 6x^5 - 15x^4 + 10x^3: 0 and 1 with vanishing first and second derivatives at both ends.
double Smootherstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * x * (x * (6.0 * x - 15.0) + 10.0);
}
}  // namespace

void ForwardKinematics(const ChainGeometry& g, std::span<const double> joint_rad,
                       std::span<Eigen::Isometry3d> out) {
  Eigen::Isometry3d face = Eigen::Isometry3d::Identity();  // input face of module 0
  const Eigen::Isometry3d twist(Eigen::AngleAxisd(g.twist_rad, Eigen::Vector3d::UnitZ()));
  for (size_t i = 0; i < joint_rad.size(); ++i) {
    if (i > 0) face = face * twist;
    Eigen::Isometry3d joint = face;
    joint.translate(Eigen::Vector3d(0, 0, g.joint_from_input_m));
    out[i] = joint;
    face = joint * Eigen::AngleAxisd(joint_rad[i], Eigen::Vector3d::UnitY());
    face.translate(Eigen::Vector3d(0, 0, g.output_from_joint_m));
  }
}

Eigen::Vector3d LogSO3(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Eigen::Vector3d ModuleCentroid(std::span<const Eigen::Isometry3d> modules) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& m : modules) c += m.translation();
  return modules.empty() ? c : Eigen::Vector3d(c / static_cast<double>(modules.size()));
}

// Why a weighted chordal mean: the plain one, proj(sum A_i), is undefined where the untwisted
// orientations A_i cancel out (a coil of one turn about an axis sums to a rank-1 matrix) and
// swings fast near there. With E_i = A_ref^T A_i a rotation by phi_i about n_i, its symmetric
// part cos(phi_i) I + (1 - cos(phi_i)) n_i n_i^T is >= cos(phi_i) I. Only modules with
// cos(phi_i) > 0 get weight, and the reference itself has weight 1 and cos 1, so
// sym(sum w_i E_i) >= I: every singular value of M = sum w_i A_i is >= 1 and det M > 0. The
// projection (the polar factor) is then unique and its derivative is bounded by
// 2 / (s2 + s3) <= 1 per unit change of M: no jumps, whatever the shape. The weights are C2 in
// the poses, so the IMU truth's second differences stay finite. For every shape within 60 deg
// of the middle module (straight, gentle waves, a single bent joint) it is the plain mean.
Eigen::Matrix3d MeanModuleRotation(const ChainGeometry& g, std::span<const Eigen::Isometry3d> modules) {
  if (modules.empty()) return MeanAxes();
  const size_t n = modules.size();
  const size_t ref = (n - 1) / 2;
  const double c1 = std::cos(g.twist_rad), s1 = std::sin(g.twist_rad);
  const double ref_angle = g.twist_rad * static_cast<double>(ref);
  const Eigen::Matrix3d a_ref = Untwist(modules[ref].linear(), std::cos(ref_angle), std::sin(ref_angle));
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  double c = 1.0, s = 0.0;  // cos and sin of i * twist, advanced by the angle-sum formulas
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Matrix3d a = Untwist(modules[i].linear(), c, s);
    const double cos_phi = 0.5 * (a_ref.cwiseProduct(a).sum() - 1.0);  // (tr(A_ref^T A) - 1) / 2
    const double w = Smootherstep(cos_phi / kFullWeightCos);
    if (w > 0) sum.noalias() += w * a;
    const double next_c = c * c1 - s * s1;
    s = s * c1 + c * s1;
    c = next_c;
  }
  return PolarRotation(sum) * MeanAxes();
}

std::optional<BodyFrameKind> BodyFrameKindFromName(std::string_view name) {
  if (name == "module_mean") return BodyFrameKind::kModuleMean;
  if (name == "virtual_chassis") return BodyFrameKind::kVirtualChassis;
  if (name == "head") return BodyFrameKind::kHead;
  return std::nullopt;
}

std::string_view BodyFrameKindName(BodyFrameKind kind) {
  switch (kind) {
    case BodyFrameKind::kModuleMean: return "module_mean";
    case BodyFrameKind::kVirtualChassis: return "virtual_chassis";
    case BodyFrameKind::kHead: return "head";
  }
  return "?";
}

BodyFrameTracker::BodyFrameTracker(BodyFrameKind kind, const ChainGeometry& geometry,
                                   const VirtualChassisBlend& blend)
    : kind_(kind),
      geometry_(geometry),
      ambiguous_log10_(std::log10(std::max(blend.ambiguous_gap_ratio, 1e-300))),
      determined_log10_(std::max(std::log10(std::max(blend.determined_gap_ratio, 1e-300)), ambiguous_log10_ + 1e-9)) {}

Eigen::Isometry3d BodyFrameTracker::Compute(std::span<const Eigen::Isometry3d> modules, bool commit,
                                            const Eigen::Matrix3d* mean_rotation) {
  Eigen::Isometry3d body = Eigen::Isometry3d::Identity();
  if (modules.empty()) return body;
  switch (kind_) {
    case BodyFrameKind::kHead:
      return modules[0];
    case BodyFrameKind::kModuleMean:
      body.linear() = mean_rotation != nullptr ? *mean_rotation : MeanModuleRotation(geometry_, modules);
      body.translation() = ModuleCentroid(modules);
      return body;
    case BodyFrameKind::kVirtualChassis:
      break;
  }
  return VirtualChassis(modules, commit,
                        mean_rotation != nullptr ? *mean_rotation : MeanModuleRotation(geometry_, modules));
}

Eigen::Isometry3d BodyFrameTracker::VirtualChassis(std::span<const Eigen::Isometry3d> modules, bool commit,
                                                   const Eigen::Matrix3d& mean) {
  const Eigen::Vector3d centroid = ModuleCentroid(modules);
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& m : modules) {
    const Eigen::Vector3d d = m.translation() - centroid;
    scatter.noalias() += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  // Eigen sorts ascending; the body axes are the principal axes in descending order.
  const Eigen::Vector3d lambda = eig.eigenvalues();
  singular_values_m_ = Eigen::Vector3d(std::sqrt(std::max(lambda(2), 0.0)), std::sqrt(std::max(lambda(1), 0.0)),
                                       std::sqrt(std::max(lambda(0), 0.0)));
  // The axes the shape does not determine come from the mean rotation, a smooth function of
  // the current shape, rather than from the previous frame: with a history, a chain that bent
  // and straightened again could come back with its frame turned about the backbone.
  Eigen::Vector3d x = eig.eigenvectors().col(2);
  Eigen::Vector3d y = eig.eigenvectors().col(1);
  // Axes whose eigenvalues nearly coincide are not determined by the shape (a straight chain, a
  // ring). There the mean's axes are used and, between "undetermined" and "well determined",
  // the axis turns from the mean's toward the shape's by the fraction w of the angle between
  // them. The shape's axis is a line: of the turns toward its two directions, the one that
  // keeps the result nearest the previous frame is taken (the shorter without one), because
  // where the two are orthogonal (a straight chain starting to bend about the mean's y)
  // aligning by sign alone would jump by 90 deg on any noise. The frame has no jumps, but
  // still turns by up to 90 deg over some 0.1 rad of bending: the principal axes of two
  // slightly bent shapes can be orthogonal (A.4).
  const auto weight = [&](double gap) {
    const double ratio = gap / std::max(lambda(2), 1e-300);
    return std::clamp((std::log10(std::max(ratio, 1e-300)) - ambiguous_log10_) /
                          (determined_log10_ - ambiguous_log10_),
                      0.0, 1.0);
  };
  const auto blend = [&](const Eigen::Vector3d& determined, Eigen::Vector3d kept, double w,
                         const Eigen::Vector3d& normal, const Eigen::Vector3d& previous) {
    // `kept` is never (nearly) along `normal` (the callers fall back to another axis of the
    // mean); the shape's axis can be, when x was itself taken from the mean.
    kept -= kept.dot(normal) * normal;
    kept.normalize();
    Eigen::Vector3d d = determined - determined.dot(normal) * normal;
    if (w <= 0 || d.norm() < 1e-9) return kept;
    d.normalize();
    const Eigen::Vector3d side = normal.cross(kept);  // kept turned by +90 deg about normal
    const double angle = std::atan2(d.dot(side), d.dot(kept));  // kept -> d, in (-pi, pi]
    // The other direction of the line is pi away: of the two, the turn within +-pi/2.
    const double near = angle > kHalfPi ? angle - kPi : (angle < -kHalfPi ? angle + kPi : angle);
    const double far = near > 0 ? near - kPi : near + kPi;
    const auto turned = [&](double a) {
      return Eigen::Vector3d(std::cos(w * a) * kept + std::sin(w * a) * side);
    };
    // Both turns start from +kept, so a shape that straightens again ends at the mean's axis
    // with its sign, whichever way the determined axis pointed meanwhile.
    const Eigen::Vector3d a = turned(near);
    if (!have_previous_) return a;
    const Eigen::Vector3d b = turned(far);
    return b.dot(previous) > a.dot(previous) ? b : a;
  };
  const double w_xy = weight(lambda(2) - lambda(1));
  if (w_xy < 1.0) {
    const Eigen::Vector3d z = eig.eigenvectors().col(0);
    Eigen::Vector3d kept = mean.col(0);
    if ((kept - kept.dot(z) * z).norm() < 0.1) kept = mean.col(1);
    x = blend(x, kept, w_xy, z, previous_.col(0));
    y = z.cross(x);
  }
  const double w_yz = weight(lambda(1) - lambda(0));
  if (w_yz < 1.0) {
    Eigen::Vector3d kept = mean.col(1);
    if ((kept - kept.dot(x) * x).norm() < 0.1) kept = mean.col(2);
    y = blend(y, kept, w_yz, x, previous_.col(1));
  }
  if (have_previous_) {
    // A.2.1: signs continuous with the previous frame.
    if (x.dot(previous_.col(0)) < 0) x = -x;
    if (y.dot(previous_.col(1)) < 0) y = -y;
  } else {
    // No previous frame: x toward the head (A11), then y and z as close to the mean's as
    // the shape allows (for a level chain, z up).
    const double toward_head = x.dot(modules[0].translation() - centroid);
    if (toward_head < 0 || (toward_head == 0 && x.dot(mean.col(0)) < 0)) x = -x;
    if (y.dot(mean.col(1)) + x.cross(y).dot(mean.col(2)) < 0) y = -y;
  }
  Eigen::Isometry3d body = Eigen::Isometry3d::Identity();
  body.linear().col(0) = x;
  body.linear().col(1) = y;
  body.linear().col(2) = x.cross(y);
  body.translation() = centroid;
  if (commit) {
    previous_ = body.linear();
    have_previous_ = true;
  }
  return body;
}

}  // namespace snake::vcan_sim
