#include "snake/vcan_sim/kinematics.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Eigen::Isometry3d> Fk(const std::vector<double>& q, const ChainGeometry& g = {}) {
  std::vector<Eigen::Isometry3d> out(q.size());
  ForwardKinematics(g, q, out);
  return out;
}

TEST(KinematicsTest, StraightChainGeometry) {
  const ChainGeometry g;
  EXPECT_NEAR(g.link_length_m(), 0.0639, 1e-12);  // the notes' 6.39 cm, face to face
  const auto m = Fk(std::vector<double>(16, 0.0));
  for (int i = 0; i < 16; ++i) {
    const Eigen::Vector3d p = m[static_cast<size_t>(i)].translation();
    EXPECT_NEAR(p.z(), 0.0366 + 0.0639 * i, 1e-12);
    EXPECT_NEAR(p.x(), 0.0, 1e-12);
    EXPECT_NEAR(p.y(), 0.0, 1e-12);
  }
}

// Consecutive joint axes alternate between two orthogonal directions (lateral/dorsal).
TEST(KinematicsTest, JointAxesAlternate) {
  const auto m = Fk(std::vector<double>(6, 0.0));
  for (size_t i = 0; i + 1 < m.size(); ++i) {
    const Eigen::Vector3d a = m[i].linear().col(1);      // joint axis: the module's y
    const Eigen::Vector3d b = m[i + 1].linear().col(1);
    EXPECT_NEAR(a.dot(b), 0.0, 1e-12);
    const Eigen::Vector3d c = m[std::min(i + 2, m.size() - 1)].linear().col(1);
    if (i + 2 < m.size()) {
      EXPECT_NEAR(std::abs(a.dot(c)), 1.0, 1e-12);
    }
  }
}

// A 90 degree bend of joint 0 about its y axis turns the rest of the chain from +z to +x
// (Ry(90) maps z to x); the next module starts output_from_joint beyond the joint.
TEST(KinematicsTest, BendTurnsTheDistalChain) {
  const ChainGeometry g;
  const auto m = Fk({kPi / 2, 0.0, 0.0});
  const Eigen::Vector3d j0 = m[0].translation();
  const Eigen::Vector3d j1 = m[1].translation();
  EXPECT_NEAR(j1.x() - j0.x(), g.output_from_joint_m + g.joint_from_input_m, 1e-12);
  EXPECT_NEAR(j1.z() - j0.z(), 0.0, 1e-12);
}

TEST(KinematicsTest, VirtualChassisOfAStraightChain) {
  const auto m = Fk(std::vector<double>(9, 0.0));
  BodyFrameTracker vc(BodyFrameKind::kVirtualChassis);
  const Eigen::Isometry3d b = vc.Compute(m, true);
  EXPECT_NEAR(b.translation().z(), m[4].translation().z(), 1e-12);  // the middle module
  EXPECT_NEAR(std::abs(b.linear().col(0).z()), 1.0, 1e-12);         // x along the backbone
  EXPECT_NEAR(b.linear().determinant(), 1.0, 1e-12);
  // Straight: y is not determined by the shape, so it is kept from the head frame.
  EXPECT_NEAR(std::abs(b.linear().col(1).dot(m[0].linear().col(1))), 1.0, 1e-9);
}

// A planar arc: the principal axes are the chord (x), the sagitta (y) and the plane normal (z);
// signs stay continuous as the shape changes.
TEST(KinematicsTest, VirtualChassisSignContinuity) {
  BodyFrameTracker vc(BodyFrameKind::kVirtualChassis);
  Eigen::Matrix3d prev = Eigen::Matrix3d::Identity();
  for (int k = 0; k <= 40; ++k) {
    std::vector<double> q(16, 0.0);
    for (size_t i = 0; i < 16; i += 2) q[i] = 0.05 + 0.01 * k;  // one joint plane bends more
    const Eigen::Isometry3d b = vc.Compute(Fk(q), true);
    if (k > 0) {
      EXPECT_GT(b.linear().col(0).dot(prev.col(0)), 0.9);
      EXPECT_GT(b.linear().col(1).dot(prev.col(1)), 0.9);
    }
    prev = b.linear();
  }
}

TEST(KinematicsTest, LogSO3) {
  const Eigen::Vector3d w(0.1, -0.2, 0.3);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  EXPECT_TRUE(LogSO3(R).isApprox(w, 1e-12));
  EXPECT_NEAR(LogSO3(Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
}

}  // namespace
}  // namespace snake::vcan_sim
