#include "snake/estimators/kinematics.h"

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/kinematics.h"

namespace snake::estimators {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Eigen::Isometry3d> Fk(const ChainKinematics& dut, const std::vector<double>& q) {
  std::vector<Eigen::Isometry3d> out(q.size());
  EXPECT_EQ(dut.ForwardKinematics(q, out), ChainStatus::kOk);
  return out;
}

ChainKinematics Chain(int m) {
  KinematicsOptions o;
  o.module_count = m;
  return ChainKinematics(o);
}

// Straight chain: the modules' joints lie on the base z axis, 36.6 mm + i * 63.9 mm (the notes'
// geometry), each frame twisted by i * -90 deg about the backbone.
TEST(ChainKinematicsTest, StraightChainFollowsTheNotesGeometry) {
  const ChainKinematics dut = Chain(16);
  EXPECT_NEAR(dut.options().link_length_m(), 0.0639, 1e-12);
  const auto m = Fk(dut, std::vector<double>(16, 0.0));
  for (int i = 0; i < 16; ++i) {
    const Eigen::Isometry3d& t = m[static_cast<size_t>(i)];
    EXPECT_TRUE(t.translation().isApprox(Eigen::Vector3d(0, 0, 0.0366 + 0.0639 * i), 1e-12)) << i;
    const Eigen::Matrix3d expected(Eigen::AngleAxisd(-kPi / 2 * i, Eigen::Vector3d::UnitZ()));
    EXPECT_LT((t.linear() - expected).norm(), 1e-12) << i;
  }
}

// The thesis's lateral/dorsal alternation: consecutive joint axes (each module's y) orthogonal,
// every second one parallel.
TEST(ChainKinematicsTest, JointAxesAlternateBetweenTwoPlanes) {
  const auto m = Fk(Chain(8), std::vector<double>(8, 0.0));
  for (size_t i = 0; i + 2 < m.size(); ++i) {
    EXPECT_NEAR(m[i].linear().col(1).dot(m[i + 1].linear().col(1)), 0.0, 1e-12);
    EXPECT_NEAR(std::abs(m[i].linear().col(1).dot(m[i + 2].linear().col(1))), 1.0, 1e-12);
  }
}

// Joint i turns the output half about module i's y: a +90 deg joint 0 sends the rest of the
// chain from +z to +x (Ry(90) z = x); module 0 itself does not move.
TEST(ChainKinematicsTest, AJointMovesOnlyTheModulesAfterIt) {
  const ChainKinematics dut = Chain(3);
  const auto m = Fk(dut, {kPi / 2, 0.0, 0.0});
  EXPECT_TRUE(m[0].isApprox(Fk(dut, {0.0, 0.0, 0.0})[0], 1e-12));
  const Eigen::Vector3d d = m[1].translation() - m[0].translation();
  EXPECT_TRUE(d.isApprox(Eigen::Vector3d(0.0639, 0, 0), 1e-12));
}

// The emulator is the ground truth: both implementations give the same module frames for
// random joint angles and chain lengths (so estimates and truth share the module frames).
TEST(ChainKinematicsTest, MatchesTheEmulatorsForwardKinematics) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> angle(-1.57, 1.57);
  for (int m : {1, 2, 7, 16, 64}) {
    const ChainKinematics dut = Chain(m);
    for (int trial = 0; trial < 50; ++trial) {
      std::vector<double> q(static_cast<size_t>(m));
      for (double& x : q) x = angle(rng);
      std::vector<Eigen::Isometry3d> truth(q.size());
      vcan_sim::ForwardKinematics(vcan_sim::ChainGeometry{}, q, truth);
      const auto ours = Fk(dut, q);
      for (size_t i = 0; i < q.size(); ++i) {
        ASSERT_LT((ours[i].matrix() - truth[i].matrix()).cwiseAbs().maxCoeff(), 1e-12)
            << m << " modules, trial " << trial << ", module " << i;
      }
    }
  }
}

// The analytic Jacobian against central differences of the forward kinematics (h = 1e-6:
// truncation ~h^2 * |p| ~ 1e-12, rounding ~1e-16 / h ~ 1e-10).
TEST(ChainKinematicsTest, JacobianMatchesCentralDifferences) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> angle(-1.5, 1.5);
  const int m = 12;
  const ChainKinematics dut = Chain(m);
  const double h = 1e-6;
  for (int trial = 0; trial < 10; ++trial) {
    std::vector<double> q(m);
    for (double& x : q) x = angle(rng);
    const auto poses = Fk(dut, q);
    for (int i = 0; i < m; ++i) {
      ModuleJacobian j;
      ASSERT_EQ(dut.Jacobian(poses, i, &j), ChainStatus::kOk);
      ASSERT_EQ(j.cols(), m);
      for (int k = 0; k < m; ++k) {
        std::vector<double> plus = q, minus = q;
        plus[static_cast<size_t>(k)] += h;
        minus[static_cast<size_t>(k)] -= h;
        const Eigen::Isometry3d tp = Fk(dut, plus)[static_cast<size_t>(i)];
        const Eigen::Isometry3d tm = Fk(dut, minus)[static_cast<size_t>(i)];
        const Eigen::Vector3d dp = (tp.translation() - tm.translation()) / (2 * h);
        const Eigen::AngleAxisd dr(tp.linear() * tm.linear().transpose());  // base-frame increment
        const Eigen::Vector3d w = dr.angle() * dr.axis() / (2 * h);
        EXPECT_LT((j.col(k).tail<3>() - dp).norm(), 1e-8) << "module " << i << " joint " << k;
        EXPECT_LT((j.col(k).head<3>() - w).norm(), 1e-8) << "module " << i << " joint " << k;
      }
    }
  }
}

TEST(ChainKinematicsTest, ForwardKinematicsAndJacobianDoNotAllocate) {
  const ChainKinematics dut = Chain(kMaxModules);
  std::vector<double> q(kMaxModules, 0.3);
  std::vector<Eigen::Isometry3d> poses(kMaxModules);
  ModuleJacobian j;
  ChainStatus fk = ChainStatus::kNonFinite, jac = ChainStatus::kNonFinite;
  long allocations = -1;
  {
    snake::testing::LimitMalloc guard;
    fk = dut.ForwardKinematics(q, poses);
    jac = dut.Jacobian(poses, kMaxModules - 1, &j);
    allocations = guard.allocations();
  }
  EXPECT_EQ(fk, ChainStatus::kOk);
  EXPECT_EQ(jac, ChainStatus::kOk);
  EXPECT_EQ(allocations, 0);
}

void ExpectThrowsNaming(const KinematicsOptions& o, const std::string& name) {
  try {
    ChainKinematics dut(o);
    FAIL() << "expected std::invalid_argument naming " << name;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
  }
}

TEST(ChainKinematicsTest, BadOptionsThrowNamingTheOption) {
  KinematicsOptions o;
  o.module_count = 0;
  ExpectThrowsNaming(o, "module_count");
  o.module_count = kMaxModules + 1;
  ExpectThrowsNaming(o, "module_count");
  o = {};
  o.joint_from_input_m = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowsNaming(o, "joint_from_input_m");
  o = {};
  o.output_from_joint_m = -0.01;
  ExpectThrowsNaming(o, "output_from_joint_m");
  o = {};
  o.joint_from_input_m = 0;
  o.output_from_joint_m = 0;
  ExpectThrowsNaming(o, "joint_from_input_m + output_from_joint_m");
  o = {};
  o.twist_rad = std::numeric_limits<double>::infinity();
  ExpectThrowsNaming(o, "twist_rad");
}

TEST(ChainKinematicsTest, BadCycleInputReturnsAStatusAndLeavesTheOutput) {
  const ChainKinematics dut = Chain(4);
  std::vector<Eigen::Isometry3d> out(4, Eigen::Isometry3d(Eigen::Translation3d(1, 2, 3)));
  const std::vector<double> nan_angle = {0.0, std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0};
  EXPECT_EQ(dut.ForwardKinematics(nan_angle, out), ChainStatus::kNonFinite);
  EXPECT_TRUE(out[0].translation().isApprox(Eigen::Vector3d(1, 2, 3)));
  EXPECT_EQ(dut.ForwardKinematics(std::vector<double>(3, 0.0), out), ChainStatus::kWrongSize);
  std::vector<Eigen::Isometry3d> short_out(3);
  EXPECT_EQ(dut.ForwardKinematics(std::vector<double>(4, 0.0), short_out), ChainStatus::kWrongSize);
  ModuleJacobian j;
  EXPECT_EQ(dut.Jacobian(out, 4, &j), ChainStatus::kWrongSize);
  EXPECT_EQ(dut.Jacobian(out, -1, &j), ChainStatus::kWrongSize);
  out[2].translation().x() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(dut.Jacobian(out, 3, &j), ChainStatus::kNonFinite);
  EXPECT_EQ(ChainStatusName(ChainStatus::kNonFinite), "non-finite input");
}

}  // namespace
}  // namespace snake::estimators
