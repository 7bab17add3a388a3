#include "snake/estimators/hierarchical_attitude.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/SVD>

namespace snake::estimators {

namespace {

// R Exp(w dt) with w dt the rotation vector, renormalised (through the quaternion) so that many
// small steps cannot drift off SO(3).
Eigen::Matrix3d Rotate(const Eigen::Matrix3d& r, const Eigen::Vector3d& rotation_vector) {
  const double angle = rotation_vector.norm();
  if (angle < 1e-15) return r;
  const Eigen::Quaterniond q = Eigen::Quaterniond(r) * Eigen::Quaterniond(Eigen::AngleAxisd(angle, rotation_vector / angle));
  return q.normalized().toRotationMatrix();
}

// Rotation vector of R (log map), from the quaternion (stable near 0 and pi).
Eigen::Vector3d Log(const Eigen::Matrix3d& r) {
  Eigen::Quaterniond q(r);
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  const double s = q.vec().norm();
  if (s < 1e-15) return 2 * q.vec();
  return 2 * std::atan2(s, q.w()) * q.vec() / s;
}

double Angle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return Log(a.transpose() * b).norm(); }

bool Finite(const Eigen::Vector3d& v) { return v.allFinite(); }

void CheckGain(const char* name, double v) {
  if (!std::isfinite(v) || v < 0) {
    throw std::invalid_argument(std::string("HierarchicalAttitude: ") + name + " = " + std::to_string(v) +
                                " (must be finite and >= 0)");
  }
}

}  // namespace

std::string_view AttitudeStatusName(AttitudeStatus status) {
  switch (status) {
    case AttitudeStatus::kOk: return "ok";
    case AttitudeStatus::kNoImu: return "no_imu";
    case AttitudeStatus::kNotInitialized: return "not_initialized";
    case AttitudeStatus::kRejectedNonFinite: return "rejected_non_finite";
    case AttitudeStatus::kRejectedDt: return "rejected_dt";
    case AttitudeStatus::kRejectedDuplicateTimestamp: return "rejected_duplicate_timestamp";
    case AttitudeStatus::kRejectedSize: return "rejected_size";
    case AttitudeStatus::kRejectedNoGravity: return "rejected_no_gravity";
  }
  return "?";
}

HierarchicalAttitude::HierarchicalAttitude(const HierarchicalAttitudeOptions& options)
    : options_(options), kinematics_(options.kinematics), m_(options.kinematics.module_count) {
  if (m_ < 3) {
    throw std::invalid_argument("HierarchicalAttitude: kinematics.module_count = " + std::to_string(m_) +
                                " (must be 3 ... " + std::to_string(kMaxModules) + ")");
  }
  const ModuleAttitudeOptions& mo = options_.module;
  CheckGain("module.accel_gain_per_s", mo.accel_gain_per_s);
  CheckGain("module.bias_gain_per_s2", mo.bias_gain_per_s2);
  CheckGain("module.max_bias_rad_s", mo.max_bias_rad_s);
  CheckGain("consensus_gain_per_s", options_.consensus_gain_per_s);
  if (!std::isfinite(mo.accel_gate_m_s2) || mo.accel_gate_m_s2 <= 0) {
    throw std::invalid_argument("HierarchicalAttitude: module.accel_gate_m_s2 = " + std::to_string(mo.accel_gate_m_s2) +
                                " (must be > 0)");
  }
  if (!std::isfinite(mo.gravity_m_s2) || mo.gravity_m_s2 <= 0) {
    throw std::invalid_argument("HierarchicalAttitude: module.gravity_m_s2 = " + std::to_string(mo.gravity_m_s2) +
                                " (must be > 0)");
  }
  if (!std::isfinite(options_.max_dt_s) || options_.max_dt_s <= 0) {
    throw std::invalid_argument("HierarchicalAttitude: max_dt_s = " + std::to_string(options_.max_dt_s) + " (must be > 0)");
  }
  r_.fill(Eigen::Matrix3d::Identity());
  w_.fill(Eigen::Matrix3d::Identity());
  bias_.fill(Eigen::Vector3d::Zero());
  joint_rad_.fill(0);
}

AttitudeStatus HierarchicalAttitude::Check(std::span<const ModuleReading> readings) const {
  if (readings.size() != static_cast<size_t>(m_)) return AttitudeStatus::kRejectedSize;
  for (const ModuleReading& r : readings) {
    if (!(r.missing & kMissingEncoder) && !std::isfinite(r.joint_rad)) return AttitudeStatus::kRejectedNonFinite;
    if (!(r.missing & kMissingAccel) && !Finite(r.accel_m_s2)) return AttitudeStatus::kRejectedNonFinite;
    if (!(r.missing & kMissingGyro) && !Finite(r.gyro_rad_s)) return AttitudeStatus::kRejectedNonFinite;
  }
  return AttitudeStatus::kOk;
}

bool HierarchicalAttitude::Shape(std::span<const ModuleReading> readings) {
  for (int i = 0; i < m_; ++i) {
    const ModuleReading& r = readings[static_cast<size_t>(i)];
    if (!(r.missing & kMissingEncoder)) joint_rad_[static_cast<size_t>(i)] = r.joint_rad;
  }
  const auto n = static_cast<size_t>(m_);
  if (kinematics_.ForwardKinematics(std::span<const double>(joint_rad_.data(), n),
                                    std::span<Eigen::Isometry3d>(poses_.data(), n)) != ChainStatus::kOk) {
    return false;
  }
  for (size_t i = 0; i < n; ++i) w_[i] = poses_[i].linear();
  return true;
}

AttitudeStatus HierarchicalAttitude::Initialize(double time_s, std::span<const ModuleReading> readings) {
  if (!std::isfinite(time_s)) return Count(AttitudeStatus::kRejectedNonFinite);
  if (const AttitudeStatus s = Check(readings); s != AttitudeStatus::kOk) return Count(s);
  joint_rad_.fill(0);
  if (!Shape(readings)) return Count(AttitudeStatus::kRejectedNonFinite);
  // At rest every accelerometer reads R_i^T g z = W_i^T B^T g z, so W_i a_i / |a_i| averages to
  // B^T z; B = Ry(pitch) Rx(roll) (yaw 0: unobservable) has B^T z = (-sin p, cos p sin r, cos p cos r).
  Eigen::Vector3d up = Eigen::Vector3d::Zero();
  for (int i = 0; i < m_; ++i) {
    const ModuleReading& r = readings[static_cast<size_t>(i)];
    const double n = r.accel_m_s2.norm();
    if (!(r.missing & kMissingAccel) && n > 1e-6) up += w_[static_cast<size_t>(i)] * r.accel_m_s2 / n;
  }
  if (up.norm() < 1e-6) return Count(AttitudeStatus::kRejectedNoGravity);
  up.normalize();
  const double roll = std::atan2(up.y(), up.z());
  const double pitch = std::atan2(-up.x(), std::hypot(up.y(), up.z()));
  body_ = (Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX())).toRotationMatrix();
  for (int i = 0; i < m_; ++i) {
    r_[static_cast<size_t>(i)] = body_ * w_[static_cast<size_t>(i)];
    bias_[static_cast<size_t>(i)].setZero();
  }
  spread_rad_ = 0;
  time_s_ = time_s;
  initialized_ = true;
  return Count(AttitudeStatus::kOk);
}

void HierarchicalAttitude::Fuse() {
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (int i = 0; i < m_; ++i) {
    const auto u = static_cast<size_t>(i);
    if (has_imu_[u]) sum.noalias() += r_[u] * w_[u].transpose();
  }
  // The chordal mean: the rotation nearest to the sum (SVD projection, det +1).
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  body_ = svd.matrixU() * d * svd.matrixV().transpose();
  spread_rad_ = 0;
  for (int i = 0; i < m_; ++i) {
    const auto u = static_cast<size_t>(i);
    if (has_imu_[u]) spread_rad_ = std::max(spread_rad_, Angle(r_[u] * w_[u].transpose(), body_));
  }
}

AttitudeStatus HierarchicalAttitude::Update(double time_s, std::span<const ModuleReading> readings) {
  if (!initialized_) return Count(AttitudeStatus::kNotInitialized);
  if (!std::isfinite(time_s)) return Count(AttitudeStatus::kRejectedNonFinite);
  if (const AttitudeStatus s = Check(readings); s != AttitudeStatus::kOk) return Count(s);
  const double dt = time_s - time_s_;
  if (dt == 0) return Count(AttitudeStatus::kRejectedDuplicateTimestamp);
  if (dt < 0 || dt > options_.max_dt_s) return Count(AttitudeStatus::kRejectedDt);
  const std::array<double, kMaxModules> joints_before = joint_rad_;
  if (!Shape(readings)) {
    joint_rad_ = joints_before;
    return Count(AttitudeStatus::kRejectedNonFinite);
  }
  const ModuleAttitudeOptions& mo = options_.module;
  bool any = false;
  for (int i = 0; i < m_; ++i) {
    const auto u = static_cast<size_t>(i);
    const ModuleReading& r = readings[u];
    const bool gyro = !(r.missing & kMissingGyro);
    const bool accel = !(r.missing & kMissingAccel);
    has_imu_[u] = gyro;  // a module without a gyro cannot follow rotations: it follows the chain
    if (!gyro) continue;
    any = true;
    Eigen::Vector3d w = r.gyro_rad_s - bias_[u];
    const double n = r.accel_m_s2.norm();
    if (accel && std::abs(n - mo.gravity_m_s2) <= mo.accel_gate_m_s2) {
      // Mahony: e = a_hat x v_hat, v_hat = R^T z the predicted "up" in the module; R Exp(k e dt)
      // turns v_hat toward a_hat.
      const Eigen::Vector3d e = (r.accel_m_s2 / n).cross(r_[u].transpose() * Eigen::Vector3d::UnitZ());
      w += mo.accel_gain_per_s * e;
      if (mo.bias_gain_per_s2 > 0) {
        bias_[u] = (bias_[u] - mo.bias_gain_per_s2 * dt * e).cwiseMax(-mo.max_bias_rad_s).cwiseMin(mo.max_bias_rad_s);
      }
    }
    r_[u] = Rotate(r_[u], w * dt);
  }
  time_s_ = time_s;
  if (!any) {
    // Nothing to propagate with: hold the chain frame and carry the modules with the shape.
    for (int i = 0; i < m_; ++i) r_[static_cast<size_t>(i)] = body_ * w_[static_cast<size_t>(i)];
    return Count(AttitudeStatus::kNoImu);
  }
  Fuse();
  // Consensus: each module toward the chain's view of it, B W_i (fully for modules without IMU).
  const double k = std::min(1.0, options_.consensus_gain_per_s * dt);
  for (int i = 0; i < m_; ++i) {
    const auto u = static_cast<size_t>(i);
    const Eigen::Matrix3d target = body_ * w_[u];
    r_[u] = has_imu_[u] ? Rotate(r_[u], k * Log(r_[u].transpose() * target)) : target;
  }
  return Count(AttitudeStatus::kOk);
}

}  // namespace snake::estimators
