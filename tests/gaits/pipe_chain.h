#pragma once

// Test helpers of the pipe-navigation tests: the gait's bellows joint angles on vcan_sim's
// chain, and the world direction of a bend measured on module poses.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <span>

#include <Eigen/Geometry>

#include "snake/gaits/pipe_navigation.h"
#include "snake/vcan_sim/world.h"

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

// The world angle of a bend between two module frames: vcan_sim's BendWorldAngle_rad (the
// navigator's convention: 0 left, pi/2 down, pi right, -pi/2 up).
using vcan_sim::BendWorldAngle_rad;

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
