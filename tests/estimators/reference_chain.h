#pragma once

#include <cmath>
#include <vector>

#include <Eigen/Geometry>

#include "snake/estimators/virtual_chassis.h"

// The spec's "reference chain" for the virtual-chassis test cases (thesis_estimation.md 7,
// a convention for tests only): 17 rigid bodies, body 0 the head at the identity, body j after
// joint j; T_j = T_{j-1} Trans(L/2,0,0) Rot(a_j, theta_j) Trans(L/2,0,0) with a_j = z for odd j
// (lateral) and y for even j (dorsal), L = 1; gait theta_j = A_lat sin(wt + nu j) (odd j),
// A_dor sin(wt + nu j + delta) (even j).
namespace snake::estimators::testing {

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr int kReferenceBodies = 17;

struct ReferenceGait {
  double a_lat = 0, a_dor = 0, nu = 0, delta = 0;
};

inline std::vector<double> ReferenceAngles(const ReferenceGait& g, double wt) {
  std::vector<double> theta(kReferenceBodies, 0.0);  // theta[0] unused (the head has no joint before it)
  for (int j = 1; j < kReferenceBodies; ++j) {
    const double phase = wt + g.nu * j;
    theta[static_cast<size_t>(j)] = j % 2 == 1 ? g.a_lat * std::sin(phase) : g.a_dor * std::sin(phase + g.delta);
  }
  return theta;
}

inline std::vector<Eigen::Isometry3d> ReferenceChain(const std::vector<double>& theta) {
  std::vector<Eigen::Isometry3d> bodies(kReferenceBodies, Eigen::Isometry3d::Identity());
  for (size_t j = 1; j < bodies.size(); ++j) {
    const Eigen::Vector3d axis = j % 2 == 1 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitY();
    bodies[j] = bodies[j - 1] * Eigen::Translation3d(0.5, 0, 0) * Eigen::AngleAxisd(theta[j], axis) *
                Eigen::Translation3d(0.5, 0, 0);
  }
  return bodies;
}

inline std::vector<Eigen::Isometry3d> ReferenceChain(const ReferenceGait& g, double wt) {
  return ReferenceChain(ReferenceAngles(g, wt));
}

// The gaits of 7.1.
inline ReferenceGait PlanarWave() { return {0.7, 0.0, kPi / 4, 0.0}; }          // VC-2
inline ReferenceGait RollingArc() { return {0.3, 0.3, 0.0, kPi / 2}; }          // VC-3
inline ReferenceGait Sidewinding() { return {0.6, 0.6, kPi / 4, kPi / 4}; }     // VC-4
inline ReferenceGait Helix() { return {0.5, 0.5, 2 * kPi * 1.5 / 16, kPi / 2}; }  // VC-5

// Chassis options for the reference chain: 17 bodies, head = body 0, up = the head's z (A11).
inline VirtualChassisOptions ReferenceOptions() {
  VirtualChassisOptions o;
  o.module_count = kReferenceBodies;
  o.up_in_head = Eigen::Vector3d::UnitZ();
  return o;
}

// Rotation angle between two rotations (rad).
inline double AngleBetween(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle();
}

}  // namespace snake::estimators::testing
