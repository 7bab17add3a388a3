#include "snake/vcan_sim/kinematics.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Eigenvalues>

namespace snake::vcan_sim {
namespace {
// An eigenvalue gap below 1e-4 of the largest eigenvalue leaves the axes undetermined; above
// 1e-2 the shape determines them; in between they are blended (log scale).
constexpr double kAmbiguousLog10 = -4.0;
constexpr double kDeterminedLog10 = -2.0;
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

Eigen::Isometry3d BodyFrameTracker::Compute(std::span<const Eigen::Isometry3d> modules,
                                            bool commit) {
  Eigen::Isometry3d body = Eigen::Isometry3d::Identity();
  if (modules.empty()) return body;
  if (kind_ == BodyFrameKind::kHead || modules.size() == 1) {
    body = modules[0];
    if (commit) {
      previous_ = body.linear();
      have_previous_ = true;
    }
    return body;
  }
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& m : modules) centroid += m.translation();
  centroid /= static_cast<double>(modules.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& m : modules) {
    const Eigen::Vector3d d = m.translation() - centroid;
    scatter.noalias() += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  // Eigen sorts ascending; the body axes are the principal axes in descending order.
  const Eigen::Vector3d lambda = eig.eigenvalues();
  Eigen::Vector3d x = eig.eigenvectors().col(2);
  Eigen::Vector3d y = eig.eigenvectors().col(1);
  const Eigen::Matrix3d prev = have_previous_ ? previous_ : modules[0].linear();
  // Axes whose eigenvalues nearly coincide are not determined by the shape (a straight chain, a
  // ring). There the previous axes are kept, projected, and between "undetermined" and "well
  // determined" the two are blended, so the body frame turns smoothly as a shape passes
  // through an ambiguous one. (The emulator's stand-in for the thesis's A.4 fallback: the
  // prescribed world motion of the body frame must never jump with a shape change.)
  const auto weight = [&](double gap) {
    const double ratio = gap / std::max(lambda(2), 1e-300);
    return std::clamp((std::log10(std::max(ratio, 1e-300)) - kAmbiguousLog10) /
                          (kDeterminedLog10 - kAmbiguousLog10),
                      0.0, 1.0);
  };
  const auto blend = [](Eigen::Vector3d determined, Eigen::Vector3d kept, double w,
                        const Eigen::Vector3d& normal_to) {
    kept -= kept.dot(normal_to) * normal_to;
    if (kept.norm() < 1e-9) return determined;
    kept.normalize();
    if (determined.dot(kept) < 0) determined = -determined;
    Eigen::Vector3d v = w * determined + (1.0 - w) * kept;
    v -= v.dot(normal_to) * normal_to;
    return Eigen::Vector3d(v.normalized());
  };
  const double w_xy = weight(lambda(2) - lambda(1));
  if (w_xy < 1.0) {
    const Eigen::Vector3d z = eig.eigenvectors().col(0);
    x = blend(x, prev.col(0), w_xy, z);
    y = z.cross(x);
  }
  const double w_yz = weight(lambda(1) - lambda(0));
  if (w_yz < 1.0) {
    Eigen::Vector3d kept = prev.col(1);
    if ((kept - kept.dot(x) * x).norm() < 1e-9) kept = prev.col(2);
    y = blend(y, kept, w_yz, x);
  }
  if (x.dot(prev.col(0)) < 0) x = -x;
  if (y.dot(prev.col(1)) < 0) y = -y;
  Eigen::Matrix3d R;
  R.col(0) = x;
  R.col(1) = y;
  R.col(2) = x.cross(y);
  body.linear() = R;
  body.translation() = centroid;
  if (commit) {
    previous_ = R;
    have_previous_ = true;
  }
  return body;
}

}  // namespace snake::vcan_sim
