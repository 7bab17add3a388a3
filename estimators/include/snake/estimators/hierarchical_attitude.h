#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "snake/estimators/kinematics.h"
#include "snake/estimators/pose_filter.h"

// The hierarchical mode of the thesis's future work (Ch. 11.2, "Hierarchical Filtering"; spec
// 3.7's virtual IMU): a cheap attitude filter per module, fused at the chain level, for rates
// (200 Hz and more) where the full pose filter is not worth its cost.
//
// Level 1, per module: a complementary (Mahony-type) attitude filter. The gyro propagates the
// module's orientation R_i (module -> world); the accelerometer pulls its tilt toward gravity
// (its yaw is unobservable from gravity), only while the reading is within accel_gate_m_s2 of
// g, i.e. while the module is not accelerating much.
// Level 2, the chain: the kinematics of the measured joints give each module's orientation in
// one body frame (the head module's input face, FK's base frame), W_i; each module's filter then
// says where that body frame is, B_i = R_i W_i^T, and the chain's estimate B is their chordal
// mean (the rotation nearest to sum B_i). Each module is pulled back toward B W_i with
// consensus_gain_per_s, which keeps the modules' unobservable yaws together (they would
// otherwise drift apart with their gyro biases) and lets modules whose IMU data are missing
// follow the chain.
//
// The body frame is the head's base frame rather than the virtual chassis: the fusion needs only
// a common frame, and this one has no degenerate shapes (a straight chain, A.4); the head's
// orientation, which the accuracy tables compare, is B W_head either way.
namespace snake::estimators {

struct ModuleAttitudeOptions {
  /// Proportional gain of the tilt correction (1/s): the tilt follows gravity with a time
  /// constant of about 1 / gain when the gyro is good.
  double accel_gain_per_s = 1.0;
  /// Integral gain on the same error (1/s^2), estimating each gyro's bias; 0 turns it off.
  double bias_gain_per_s2 = 0.05;
  double max_bias_rad_s = 0.1;       // the bias estimate is clamped to this per axis
  /// The tilt is corrected only while | |accel| - g | <= this (m/s^2).
  double accel_gate_m_s2 = 1.5;
  double gravity_m_s2 = 9.81;
};

struct HierarchicalAttitudeOptions {
  KinematicsOptions kinematics;  // its module_count is the chain's m (3 ... 64)
  ModuleAttitudeOptions module;
  /// Pull of each module toward the fused chain frame (1/s). Large: the modules act as one rigid
  /// IMU array; 0: independent module filters (yaws drift apart).
  double consensus_gain_per_s = 2.0;
  double max_dt_s = 1.0;  // a longer step is rejected: Initialize() again
};

enum class AttitudeStatus : uint8_t {
  kOk,
  kNoImu,                        // no module had IMU data: propagated nothing, kept the estimate
  kNotInitialized,
  kRejectedNonFinite,            // NaN or infinite input
  kRejectedDt,                   // dt < 0 or dt > max_dt_s
  kRejectedDuplicateTimestamp,   // dt == 0
  kRejectedSize,                 // a span of the wrong size
  kRejectedNoGravity,            // Initialize(): no accelerometer to level from
};
inline constexpr int kAttitudeStatusCount = 8;
std::string_view AttitudeStatusName(AttitudeStatus status);

class HierarchicalAttitude {
 public:
  /// @throws std::invalid_argument naming the bad option.
  explicit HierarchicalAttitude(const HierarchicalAttitudeOptions& options = {});

  const HierarchicalAttitudeOptions& options() const { return options_; }
  int module_count() const { return m_; }

  /// Levels the chain from the mean accelerometer direction (yaw 0) at `time_s`; missing
  /// encoders count as 0 rad. Allocation-free; never throws.
  AttitudeStatus Initialize(double time_s, std::span<const ModuleReading> readings);
  /// One step to `time_s`. A module's missing encoder keeps its last joint angle; missing IMU
  /// data skip that module's propagation (it follows the chain). Allocation-free; never throws.
  AttitudeStatus Update(double time_s, std::span<const ModuleReading> readings);

  bool initialized() const { return initialized_; }
  double time_s() const { return time_s_; }
  /// The body (head base) frame in the world, and the head module's orientation B W_0.
  const Eigen::Matrix3d& body_in_world() const { return body_; }
  Eigen::Matrix3d HeadOrientation() const { return body_ * w_[0]; }
  /// Module i's own filter (module -> world) and its gyro bias estimate.
  const Eigen::Matrix3d& module_attitude(int i) const { return r_[static_cast<size_t>(i)]; }
  const Eigen::Vector3d& gyro_bias(int i) const { return bias_[static_cast<size_t>(i)]; }
  /// Largest angle between a module's B_i and the fused B at the last step (rad): how far the
  /// module filters disagree.
  double last_spread_rad() const { return spread_rad_; }
  long count(AttitudeStatus status) const { return counts_[static_cast<size_t>(status)]; }

 private:
  AttitudeStatus Count(AttitudeStatus s) {
    ++counts_[static_cast<size_t>(s)];
    return s;
  }
  AttitudeStatus Check(std::span<const ModuleReading> readings) const;
  bool Shape(std::span<const ModuleReading> readings);  // joints -> w_; false on a kinematics error
  void Fuse();

  HierarchicalAttitudeOptions options_;
  ChainKinematics kinematics_;
  int m_;
  // State.
  bool initialized_ = false;
  double time_s_ = 0;
  Eigen::Matrix3d body_ = Eigen::Matrix3d::Identity();
  std::array<Eigen::Matrix3d, kMaxModules> r_{};     // module filters
  std::array<Eigen::Vector3d, kMaxModules> bias_{};
  std::array<Eigen::Matrix3d, kMaxModules> w_{};     // module orientations in the body frame
  std::array<double, kMaxModules> joint_rad_{};      // last known joint angles
  std::array<Eigen::Isometry3d, kMaxModules> poses_{};
  std::array<bool, kMaxModules> has_imu_{};
  double spread_rad_ = 0;
  std::array<long, kAttitudeStatusCount> counts_{};
};

}  // namespace snake::estimators
