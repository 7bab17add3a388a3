#include "snake/vcan_sim/kinematics.h"

#include <algorithm>
#include <cmath>
#include <random>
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

// ---- The module-mean frame (the default anchor) ----

double Angle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return Eigen::AngleAxisd(a.transpose() * b).angle(); }

// The axes the mean frame has for a straight chain: x = -z (toward the head), y = -y, z = -x of
// the head module.
Eigen::Matrix3d StraightMeanAxes() {
  Eigen::Matrix3d d;
  d.col(0) = -Eigen::Vector3d::UnitZ();
  d.col(1) = -Eigen::Vector3d::UnitY();
  d.col(2) = -Eigen::Vector3d::UnitX();
  return d;
}

TEST(KinematicsTest, ModuleMeanOfAStraightChain) {
  for (size_t n : {size_t{1}, size_t{2}, size_t{9}, size_t{16}, size_t{64}}) {
    const auto m = Fk(std::vector<double>(n, 0.0));
    BodyFrameTracker dut(BodyFrameKind::kModuleMean);
    const Eigen::Isometry3d b = dut.Compute(m, true);
    EXPECT_TRUE(b.linear().isApprox(StraightMeanAxes(), 1e-12)) << n;
    EXPECT_NEAR(b.translation().z(), 0.5 * (m.front().translation().z() + m.back().translation().z()), 1e-12);
    EXPECT_NEAR(b.translation().head<2>().norm(), 0.0, 1e-12);
  }
}

// One bent joint: the 5 modules before joint 4 have the head's orientation, the 11 after it
// are turned by theta about joint 4's axis (the head's y: four -90 deg twists make a full turn).
// The chordal mean of 5 I + 11 Ry(theta) is Ry(phi) with tan(phi) = 11 sin / (5 + 11 cos)
// (every module within 60 deg of the middle one, so all weigh 1).
TEST(KinematicsTest, ModuleMeanSplitsABendByTheModuleCounts) {
  for (double theta : {0.01, 0.3, -0.45, 1.0}) {
    std::vector<double> q(16, 0.0);
    q[4] = theta;
    const Eigen::Matrix3d R = MeanModuleRotation(ChainGeometry{}, Fk(q));
    const double phi = std::atan2(11 * std::sin(theta), 5 + 11 * std::cos(theta));
    const Eigen::Matrix3d expected = Eigen::AngleAxisd(phi, Eigen::Vector3d::UnitY()).toRotationMatrix() * StraightMeanAxes();
    EXPECT_TRUE(R.isApprox(expected, 1e-12)) << theta;
  }
}

// The mean frame is a frame of the chain, not of the coordinates: moving every module by G
// moves it by G (so it does not matter which frame the forward kinematics starts from).
TEST(KinematicsTest, ModuleMeanIsCovariant) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<double> q(16);
    for (double& x : q) x = u(rng);
    auto m = Fk(q);
    BodyFrameTracker dut(BodyFrameKind::kModuleMean);
    const Eigen::Isometry3d b = dut.Compute(m, true);
    Eigen::Isometry3d G = Eigen::Isometry3d::Identity();
    G.linear() = (Eigen::AngleAxisd(u(rng), Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(u(rng), Eigen::Vector3d::UnitX()))
                     .toRotationMatrix();
    G.translation() = Eigen::Vector3d(u(rng), u(rng), u(rng));
    for (auto& p : m) p = G * p;
    const Eigen::Isometry3d moved = dut.Compute(m, true);
    EXPECT_TRUE(moved.isApprox(G * b, 1e-12));
    EXPECT_NEAR((b.linear().transpose() * b.linear() - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-13);
    EXPECT_NEAR(b.linear().determinant(), 1.0, 1e-13);
  }
}

// A straight chain with encoder-sized noise on its joints: the mean frame stays within the
// spread of the module orientations (no amplification, unlike the principal axes of an almost
// degenerate scatter), and it is back exactly when the noise is gone (no history).
TEST(KinematicsTest, ModuleMeanOfANoisyStraightChainStaysPut) {
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 1e-3);
  BodyFrameTracker dut(BodyFrameKind::kModuleMean);
  const Eigen::Isometry3d straight = dut.Compute(Fk(std::vector<double>(16, 0.0)), true);
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<double> q(16);
    for (double& x : q) x = noise(rng);
    const auto m = Fk(q);
    const Eigen::Isometry3d b = dut.Compute(m, true);
    double spread = 0;  // the largest turn of a module from its straight orientation
    const auto s = Fk(std::vector<double>(16, 0.0));
    for (size_t i = 0; i < m.size(); ++i) spread = std::max(spread, Angle(s[i].linear(), m[i].linear()));
    EXPECT_LE(Angle(straight.linear(), b.linear()), spread + 1e-12);
  }
  EXPECT_TRUE(dut.Compute(Fk(std::vector<double>(16, 0.0)), true).isApprox(straight, 1e-15));
}

// Where a plain chordal mean is undefined (all joints in phase: the chain coils into about a
// turn and the untwisted orientations cancel), the weighted one still moves boundedly: along
// random and coiling paths over the whole joint range, no step turns it by more than n times
// the largest joint step (what a frame fixed to the far end of the chain could turn). A jump
// would be hundreds of times that.
TEST(KinematicsTest, ModuleMeanHasNoJumpsForAnyShape) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.57, 1.57);
  for (size_t n : {size_t{4}, size_t{16}, size_t{64}}) {
    std::vector<std::vector<double>> waypoints;
    for (double amplitude : {1.57, -1.57}) waypoints.push_back(std::vector<double>(n, amplitude));  // coils
    for (int k = 0; k < 30; ++k) {
      std::vector<double> q(n);
      for (double& x : q) x = u(rng);
      waypoints.push_back(q);
    }
    std::vector<double> from(n, 0.0), q(n);
    Eigen::Matrix3d previous = MeanModuleRotation(ChainGeometry{}, Fk(from));
    double worst_ratio = 0;
    for (const auto& to : waypoints) {
      constexpr int kSteps = 400;
      for (int k = 1; k <= kSteps; ++k) {
        const double s = static_cast<double>(k) / kSteps;
        double step = 0;
        for (size_t j = 0; j < n; ++j) {
          const double next = from[j] + s * (to[j] - from[j]);
          step = std::max(step, std::abs(next - q[j]));
          q[j] = next;
        }
        const Eigen::Matrix3d R = MeanModuleRotation(ChainGeometry{}, Fk(q));
        worst_ratio = std::max(worst_ratio, Angle(previous, R) / step);
        previous = R;
      }
      from = to;
    }
    EXPECT_LT(worst_ratio, static_cast<double>(n)) << n << " modules";
  }
}

// ---- The virtual chassis (the truth's body frame, and an anchor on request) ----

// thesis_estimation.md 7.1 VC-2 on the extract's reference chain (17 unit-spaced bodies, joint
// axes z and y alternating, no twist): S, the centroid and the axes of a planar lateral wave,
// with the truth's blend (S2/S1 = 0.076 is well determined: the thesis's principal axes).
TEST(KinematicsTest, VirtualChassisOfThePlanarWaveVc2) {
  std::vector<Eigen::Isometry3d> bodies(17);
  bodies[0].setIdentity();
  for (size_t j = 1; j < 17; ++j) {
    const double theta = j % 2 == 1 ? 0.7 * std::sin(kPi / 4 * static_cast<double>(j)) : 0.0;
    const Eigen::Vector3d axis = j % 2 == 1 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitY();
    bodies[j] = bodies[j - 1] * Eigen::Translation3d(0.5, 0, 0) * Eigen::AngleAxisd(theta, axis) *
                Eigen::Translation3d(0.5, 0, 0);
  }
  ChainGeometry untwisted;
  untwisted.twist_rad = 0;
  BodyFrameTracker dut(BodyFrameKind::kVirtualChassis, untwisted, VirtualChassisBlend{1e-6, 1e-4});  // ChainConfig's
  const Eigen::Isometry3d vc = dut.Compute(bodies, true);
  EXPECT_NEAR(dut.singular_values_m()(0), 19.00501, 1e-5);
  EXPECT_NEAR(dut.singular_values_m()(1), 1.44461, 1e-5);
  EXPECT_NEAR(dut.singular_values_m()(2), 0.0, 1e-6);
  EXPECT_TRUE(vc.translation().isApprox(Eigen::Vector3d(6.53606, 3.78215, 0), 1e-6));
  EXPECT_TRUE(vc.linear().col(0).isApprox(Eigen::Vector3d(-0.86788, -0.49677, 0), 1e-5));  // toward the head
  EXPECT_TRUE(vc.linear().col(1).isApprox(Eigen::Vector3d(0.49677, -0.86788, 0), 1e-5));
  EXPECT_TRUE(vc.linear().col(2).isApprox(Eigen::Vector3d(0, 0, 1), 1e-9));
  const Eigen::Vector3d head = vc.inverse() * bodies[0].translation();
  EXPECT_TRUE(head.isApprox(Eigen::Vector3d(7.55139, 0.03556, 0), 1e-5));
}

// A straight chain determines only the backbone; the rest comes from the mean frame, so the
// virtual chassis of a straight chain is the mean frame.
TEST(KinematicsTest, VirtualChassisOfAStraightChainIsTheModuleMean) {
  const auto m = Fk(std::vector<double>(16, 0.0));
  BodyFrameTracker vc(BodyFrameKind::kVirtualChassis);
  BodyFrameTracker mean(BodyFrameKind::kModuleMean);
  EXPECT_TRUE(vc.Compute(m, true).isApprox(mean.Compute(m, true), 1e-9));
  EXPECT_NEAR(vc.singular_values_m()(1), 0.0, 1e-9);
}

// The A.4 reproduction in the shape alone: joint 4 of a straight chain bends to 0.45 rad and
// back (its axis is the mean's y, so the bent shape's principal y is the mean's z: the virtual
// chassis has to turn by 90 deg about the backbone). It turns without jumps, and once the chain
// is straight again it is where it started: the undetermined axes come from the current
// shape's mean frame, not from the frame's history (which used to leave it turned by 90 deg).
TEST(KinematicsTest, VirtualChassisComesBackAfterABend) {
  BodyFrameTracker dut(BodyFrameKind::kVirtualChassis);
  std::vector<double> q(16, 0.0);
  const Eigen::Isometry3d start = dut.Compute(Fk(q), true);
  Eigen::Matrix3d previous = start.linear();
  double largest_step = 0, turned = 0;
  for (int k = -450; k <= 450; ++k) {
    q[4] = 1e-3 * (450 - std::abs(k));
    const Eigen::Isometry3d b = dut.Compute(Fk(q), true);
    largest_step = std::max(largest_step, Angle(previous, b.linear()));
    turned = std::max(turned, Angle(start.linear(), b.linear()));
    previous = b.linear();
  }
  EXPECT_GT(turned, 1.2);           // the principal axes did turn by most of 90 deg...
  EXPECT_LT(largest_step, 0.1);     // ...without jumps (1 mrad joint steps)...
  EXPECT_TRUE(previous.isApprox(start.linear(), 1e-9));  // ...and came back
}

// 7.1 VC-7, extended to degenerate shapes (1 or 2 modules, straight, a ring-like coil): a proper
// rotation, finite, for random shapes tracked over time.
TEST(KinematicsTest, VirtualChassisIsAlwaysAProperRotation) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.57, 1.57);
  for (size_t n : {size_t{1}, size_t{2}, size_t{3}, size_t{16}}) {
    BodyFrameTracker dut(BodyFrameKind::kVirtualChassis);
    for (int trial = 0; trial < 2000; ++trial) {
      std::vector<double> q(n, trial % 3 == 0 ? 0.0 : (trial % 3 == 1 ? 1.2 : 0.0));
      if (trial % 3 == 2) {
        for (double& x : q) x = u(rng);
      }
      const Eigen::Matrix3d R = dut.Compute(Fk(q), true).linear();
      ASSERT_TRUE(R.allFinite()) << n << " modules, trial " << trial;
      EXPECT_NEAR((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
      EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
    }
  }
}

TEST(KinematicsTest, BodyFrameNames) {
  for (BodyFrameKind k : {BodyFrameKind::kModuleMean, BodyFrameKind::kVirtualChassis, BodyFrameKind::kHead}) {
    EXPECT_EQ(BodyFrameKindFromName(BodyFrameKindName(k)), k);
  }
  EXPECT_FALSE(BodyFrameKindFromName("vc").has_value());
}

TEST(KinematicsTest, LogSO3) {
  const Eigen::Vector3d w(0.1, -0.2, 0.3);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  EXPECT_TRUE(LogSO3(R).isApprox(w, 1e-12));
  EXPECT_NEAR(LogSO3(Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
}

}  // namespace
}  // namespace snake::vcan_sim
