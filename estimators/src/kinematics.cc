#include "snake/estimators/kinematics.h"

#include <cmath>
#include <string>

#include "snake/common/assert.h"

namespace snake::estimators {

std::string_view ChainStatusName(ChainStatus status) {
  switch (status) {
    case ChainStatus::kOk: return "ok";
    case ChainStatus::kWrongSize: return "wrong size";
    case ChainStatus::kNonFinite: return "non-finite input";
    case ChainStatus::kDegenerateShape: return "degenerate shape";
  }
  return "?";
}

ChainKinematics::ChainKinematics(const KinematicsOptions& options) : options_(options) {
  ThrowUnless(options.module_count >= 1 && options.module_count <= kMaxModules,
              "KinematicsOptions::module_count must be in 1.." + std::to_string(kMaxModules) + ", got " +
                  std::to_string(options.module_count));
  ThrowUnless(std::isfinite(options.joint_from_input_m) && options.joint_from_input_m >= 0,
              "KinematicsOptions::joint_from_input_m must be finite and >= 0, got " +
                  std::to_string(options.joint_from_input_m));
  ThrowUnless(std::isfinite(options.output_from_joint_m) && options.output_from_joint_m >= 0,
              "KinematicsOptions::output_from_joint_m must be finite and >= 0, got " +
                  std::to_string(options.output_from_joint_m));
  ThrowUnless(options.link_length_m() > 0,
              "KinematicsOptions: joint_from_input_m + output_from_joint_m must be > 0");
  ThrowUnless(std::isfinite(options.twist_rad),
              "KinematicsOptions::twist_rad must be finite, got " + std::to_string(options.twist_rad));
  const double c = std::cos(options.twist_rad), s = std::sin(options.twist_rad);
  twist_ << c, -s, 0,  //
      s, c, 0,         //
      0, 0, 1;
}

ChainStatus ChainKinematics::ForwardKinematics(std::span<const double> joint_rad,
                                               std::span<Eigen::Isometry3d> module_in_base) const {
  const auto m = static_cast<size_t>(options_.module_count);
  if (joint_rad.size() != m || module_in_base.size() != m) return ChainStatus::kWrongSize;
  for (double q : joint_rad) {
    if (!std::isfinite(q)) return ChainStatus::kNonFinite;
  }
  // Input face of the current module, as a rotation and a position (no Isometry products: the
  // joint rotation about y only mixes two columns).
  Eigen::Matrix3d face_r = Eigen::Matrix3d::Identity();
  Eigen::Vector3d face_p = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < m; ++i) {
    if (i > 0) face_r = (face_r * twist_).eval();
    const Eigen::Vector3d joint_p = face_p + options_.joint_from_input_m * face_r.col(2);
    Eigen::Isometry3d& out = module_in_base[i];
    out.setIdentity();
    out.linear() = face_r;
    out.translation() = joint_p;
    // Output half: R Ry(q), i.e. x' = c x - s z, z' = s x + c z.
    const double c = std::cos(joint_rad[i]), s = std::sin(joint_rad[i]);
    const Eigen::Vector3d x = face_r.col(0), z = face_r.col(2);
    face_r.col(0) = c * x - s * z;
    face_r.col(2) = s * x + c * z;
    face_p = joint_p + options_.output_from_joint_m * face_r.col(2);
  }
  return ChainStatus::kOk;
}

ChainStatus ChainKinematics::Jacobian(std::span<const Eigen::Isometry3d> module_in_base, int module,
                                      ModuleJacobian* out) const {
  const auto m = static_cast<size_t>(options_.module_count);
  if (module_in_base.size() != m || module < 0 || module >= options_.module_count) return ChainStatus::kWrongSize;
  SNAKE_DEMAND(out != nullptr);
  for (const auto& pose : module_in_base) {
    if (!pose.matrix().allFinite()) return ChainStatus::kNonFinite;
  }
  out->setZero(6, options_.module_count);
  const Eigen::Vector3d p = module_in_base[static_cast<size_t>(module)].translation();
  for (int j = 0; j < module; ++j) {
    const Eigen::Isometry3d& joint = module_in_base[static_cast<size_t>(j)];
    const Eigen::Vector3d axis = joint.linear().col(1);
    out->col(j).head<3>() = axis;
    out->col(j).tail<3>() = axis.cross(p - joint.translation());
  }
  return ChainStatus::kOk;
}

}  // namespace snake::estimators
