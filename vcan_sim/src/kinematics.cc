#include "snake/vcan_sim/kinematics.h"

#include <cmath>

#include <Eigen/Eigenvalues>

namespace snake::vcan_sim {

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
  // ring): there the previous axes are kept, projected (the emulator's stand-in for the
  // thesis's A.4 fallback, so the prescribed world motion never jumps with a shape change).
  const double eps = 1e-3 * std::max(lambda(2), 1e-12);
  if (lambda(2) - lambda(1) < eps) {
    // x and y are not determined (e.g. a ring): keep the previous x projected on the plane.
    const Eigen::Vector3d z = eig.eigenvectors().col(0);
    x = (prev.col(0) - prev.col(0).dot(z) * z);
    if (x.norm() < 1e-9) x = eig.eigenvectors().col(2);
    x.normalize();
    y = z.cross(x);
  } else if (lambda(1) - lambda(0) < eps) {
    // A straight (or nearly straight) chain: y is any direction normal to x; keep the previous.
    y = prev.col(1) - prev.col(1).dot(x) * x;
    if (y.norm() < 1e-9) y = prev.col(2) - prev.col(2).dot(x) * x;
    y.normalize();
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
