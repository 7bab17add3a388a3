#pragma once

// Test helpers shared by the estimators' tests that run against vcan_sim's chains: read the
// modules' reports into ModuleReadings, command joint positions, compare head attitudes.
#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "snake/estimators/pose_filter.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace snake::estimators::testing {

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kDeg = kPi / 180;

// ZYX roll and pitch (invariant under a change of world yaw, which no IMU observes).
inline Eigen::Vector2d RollPitch(const Eigen::Matrix3d& r) {
  return {std::atan2(r(2, 1), r(2, 2)), std::asin(std::clamp(-r(2, 0), -1.0, 1.0))};
}

inline double Wrap(double a) { return std::remainder(a, 2 * kPi); }

// What every module reports now: joint angle, accelerometer and gyro, nothing missing.
inline void Sample(vcan_sim::Chain& chain, std::vector<ModuleReading>* out) {
  for (int i = 0; i < chain.size(); ++i) {
    const vcan_sim::ImuReading& imu = chain.module(i).imu_reading();
    ModuleReading& r = (*out)[static_cast<size_t>(i)];
    r.joint_rad = chain.module(i).reported_position_rad();
    r.accel_m_s2 = {imu.accel_m_s2[0], imu.accel_m_s2[1], imu.accel_m_s2[2]};
    r.gyro_rad_s = {imu.gyro_rad_s[0], imu.gyro_rad_s[1], imu.gyro_rad_s[2]};
    r.missing = 0;
  }
}

// Position commands to every joint (the firmware's position loop).
inline void Command(vcan_sim::Chain& chain, const std::vector<double>& targets) {
  for (int i = 0; i < chain.size(); ++i) {
    vcan_sim::CommandUpdate u;
    u.has_position = true;
    u.position_rad = targets[static_cast<size_t>(i)];
    chain.module(i).SubmitCommand(u);
  }
}

// A bend of both joint planes: joint i at amplitude sin(0.8 i).
inline std::vector<double> Bend(int m, double amplitude_rad) {
  std::vector<double> q(static_cast<size_t>(m));
  for (int i = 0; i < m; ++i) q[static_cast<size_t>(i)] = amplitude_rad * std::sin(0.8 * i);
  return q;
}

// The body motion of a rolling gait: rolling about the world x at 0.5 rad/s and turning in yaw
// at 0.3 rad/s, for 20 s.
inline std::unique_ptr<vcan_sim::PrescribedWorld> RollingAndTurningWorld() {
  vcan_sim::PrescribedMotion motion;
  vcan_sim::MotionSegment seg;
  seg.duration_s = 20;
  seg.roll_rate_rad_s = 0.5;
  seg.yaw_rate_rad_s = 0.3;
  motion.segments.push_back(seg);
  return std::make_unique<vcan_sim::PrescribedWorld>(motion);
}

}  // namespace snake::estimators::testing
