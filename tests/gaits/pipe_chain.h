#pragma once

// Test helpers of the pipe-navigation tests: the gait's bellows joint angles on vcan_sim's
// chain, and the world direction of a bend measured on module poses.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <span>

#include <Eigen/Geometry>

#include "snake/gaits/pipe_navigation.h"

namespace snake::gaits::testing {

// vcan_sim's modules are twisted by -90 deg about the backbone one to the next and each joint
// turns about its module's y, so along a straight chain the joint axes run y, x, -y, -x, y, ...
// The gait equations are written for a bellows chain whose lateral joints share one axis and
// whose dorsal joints share another, so joint i's physical angle is BellowsSign(i) times its
// gait angle (the driver's job on a robot; the signs repeat every 4 modules for -90 deg).
inline double BellowsSign(std::size_t joint) { return joint % 4 < 2 ? 1.0 : -1.0; }

// Gait angles to chain angles and back (the map is its own inverse).
inline void ToChain(std::span<const double> gait_rad, std::span<double> chain_rad) {
  for (std::size_t i = 0; i < gait_rad.size(); ++i) chain_rad[i] = BellowsSign(i) * gait_rad[i];
}

// The world angle of a bend between modules `head_side` and `tail_side` (module frames: +z runs
// to the tail), in HeadRoll_rad()'s convention: 0 when travelling head-ward turns to the world's
// left, pi/2 down, pi right, -pi/2 up, all about the tail side's forward direction.
inline double BendWorldAngle_rad(const Eigen::Matrix3d& world_from_head_side,
                                 const Eigen::Matrix3d& world_from_tail_side) {
  const Eigen::Vector3d f_tail = -world_from_tail_side.col(2);
  const Eigen::Vector3d f_head = -world_from_head_side.col(2);
  const Eigen::Vector3d turn = f_head - f_head.dot(f_tail) * f_tail;
  const Eigen::Vector3d left = Eigen::Vector3d::UnitZ().cross(f_tail).normalized();
  const Eigen::Vector3d down = left.cross(f_tail);
  return std::atan2(turn.dot(down), turn.dot(left));
}

// The angle through which the body turns across the bend (rad).
inline double BendAngle_rad(const Eigen::Matrix3d& world_from_head_side, const Eigen::Matrix3d& world_from_tail_side) {
  const double c = world_from_head_side.col(2).dot(world_from_tail_side.col(2));
  return std::acos(std::clamp(c, -1.0, 1.0));
}

// The head's orientation for roll 0 with the head travelling along world +x: its lateral +x to
// the world's left (+y), its backbone +z to the tail (-x), so its +y points down.
inline Eigen::Matrix3d LevelHead() {
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d::UnitY();
  r.col(1) = -Eigen::Vector3d::UnitZ();
  r.col(2) = -Eigen::Vector3d::UnitX();
  return r;
}

inline double WrapAngle(double a) { return std::remainder(a, 2 * 3.14159265358979323846); }

}  // namespace snake::gaits::testing
