#include "snake/estimators/helix_centreline.h"

#include <cmath>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "reference_chain.h"
#include "snake/common/random.h"

// Spec 3.3 (A.3.3, eq. A.5-A.6): the helix centreline refinement of the virtual chassis.
namespace snake::estimators {
namespace {

using testing::kPi;
using testing::kReferenceBodies;
using testing::ReferenceChain;

HelixCentrelineOptions Options(int m) {
  HelixCentrelineOptions o;
  o.module_count = m;
  return o;
}

// Points on an exact helix: radius r about the line through c along unit u, `turns` turns over
// m points, rising `rise_m` in all; as poses (identity rotations: the fit uses positions only).
std::vector<Eigen::Isometry3d> ExactHelix(int m, double r, double turns, double rise_m, const Eigen::Vector3d& c,
                                          const Eigen::Vector3d& u) {
  const Eigen::Vector3d e1 = u.unitOrthogonal(), e2 = u.cross(e1);
  std::vector<Eigen::Isometry3d> poses(static_cast<size_t>(m), Eigen::Isometry3d::Identity());
  for (int i = 0; i < m; ++i) {
    const double s = static_cast<double>(i) / (m - 1);
    const double phi = 2 * kPi * turns * s;
    poses[static_cast<size_t>(i)].translation() =
        c + r * (std::cos(phi) * e1 + std::sin(phi) * e2) + (rise_m * (s - 0.5)) * u;
  }
  return poses;
}

double LineDistance(const Eigen::Vector3d& point, const Eigen::Vector3d& axis, const Eigen::Vector3d& c) {
  const Eigen::Vector3d r = c - point;
  return (r - r.dot(axis) * axis).norm();
}

TEST(HelixCentrelineTest, RecoversTheAxisOfAWideHelixTheSvdMisses) {
  // A wide, short helix (pole climbing: diameter 0.2 m > length 0.12 m): the first principal
  // axis is not the helix axis (A.3.4), the refinement finds it.
  const Eigen::Vector3d c(0.3, -0.2, 0.1), u = Eigen::Vector3d(0.2, -0.5, 1).normalized();
  const auto poses = ExactHelix(16, 0.1, 1.25, 0.12, c, u);
  const HelixCentreline dut(Options(16));
  HelixCentrelineEstimate e;
  ASSERT_EQ(dut.Compute(poses, nullptr, &e), ChainStatus::kOk);
  std::printf("wide helix: start angle %.3f rad, start residual %.3g, residual %.3g m^2, %ld evaluations\n",
              e.start_angle_rad, e.start_residual_m2, e.residual_m2, e.evaluations);
  EXPECT_GT(e.start_angle_rad, 0.2);  // the SVD start is far off
  EXPECT_LT(e.axis.cross(u).norm(), 1e-6);
  EXPECT_LT(LineDistance(e.body_in_base.translation(), e.axis, c), 1e-6);
  EXPECT_NEAR(e.radius_m, 0.1, 1e-6);
  EXPECT_LT(e.residual_m2, 1e-14);
  EXPECT_LT(e.residual_m2, 1e-6 * e.start_residual_m2);
}

TEST(HelixCentrelineTest, NoisyHelix) {
  const Eigen::Vector3d c(0, 0, 0), u = Eigen::Vector3d(1, 0.3, -0.2).normalized();
  auto poses = ExactHelix(16, 0.08, 1.5, 0.3, c, u);
  Rng rng(5);
  for (auto& p : poses) p.translation() += 0.001 * Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
  const HelixCentreline dut(Options(16));
  HelixCentrelineEstimate e;
  ASSERT_EQ(dut.Compute(poses, nullptr, &e), ChainStatus::kOk);
  // 1 mm of noise on a 0.08 m radius: the axis within 2 deg, the radius within 2 mm.
  EXPECT_LT(std::asin(std::min(1.0, e.axis.cross(u).norm())), 2 * kPi / 180);
  EXPECT_NEAR(e.radius_m, 0.08, 0.002);
  EXPECT_LT(LineDistance(e.body_in_base.translation(), e.axis, c), 0.003);
}

TEST(HelixCentrelineTest, FrameConventions) {
  const Eigen::Vector3d c(0.1, 0.2, 0.3), u = Eigen::Vector3d(0, 0, 1);
  const auto poses = ExactHelix(16, 0.1, 1.5, 0.4, c, u);
  const HelixCentreline dut(Options(16));
  HelixCentrelineEstimate e;
  ASSERT_EQ(dut.Compute(poses, nullptr, &e), ChainStatus::kOk);
  const Eigen::Matrix3d r = e.body_in_base.linear();
  EXPECT_NEAR(r.determinant(), 1, 1e-12);
  EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_LT((r.col(2) - e.axis).norm(), 1e-15);
  // z toward the head (module 0 lies at the helix's low end here, so z = -u).
  EXPECT_LT((e.axis + u).norm(), 1e-6);
  // y: from the centreline toward the reference link (the middle one, index 8).
  const Eigen::Vector3d to_ref = poses[8].translation() - e.body_in_base.translation();
  const Eigen::Vector3d perp = to_ref - to_ref.dot(e.axis) * e.axis;
  EXPECT_LT((r.col(1) - perp.normalized()).norm(), 1e-6);
  EXPECT_LT((r.col(0) - r.col(1).cross(r.col(2))).norm(), 1e-15);  // x = y x z
  // Origin: the foot of p_bar on the centreline.
  Eigen::Vector3d p_bar = Eigen::Vector3d::Zero();
  for (const auto& p : poses) p_bar += p.translation() / 16.0;
  EXPECT_LT((e.body_in_base.translation() - (c + (p_bar - c).dot(u) * u)).norm(), 1e-6);
  // A previous axis sets the sign instead.
  const Eigen::Vector3d previous = u;
  ASSERT_EQ(dut.Compute(poses, &previous, &e), ChainStatus::kOk);
  EXPECT_LT((e.axis - u).norm(), 1e-6);
}

TEST(HelixCentrelineTest, PoleClimbingShapeFromTheReferenceChain) {
  // The spec's reference chain (17 bodies) in a wide, shallow helix (A = 0.9, 0.5 waves per
  // body): the refinement must leave the links far closer to equidistant from its axis than the
  // SVD start does.
  const auto poses = ReferenceChain(testing::ReferenceGait{0.9, 0.9, 2 * kPi * 0.5 / 16, kPi / 2}, 0.0);
  const HelixCentreline dut(Options(kReferenceBodies));
  HelixCentrelineEstimate e;
  ASSERT_EQ(dut.Compute(poses, nullptr, &e), ChainStatus::kOk);
  std::printf("pole climbing: start angle %.3f rad, start residual %.4g, residual %.4g m^2, radius %.3f\n",
              e.start_angle_rad, e.start_residual_m2, e.residual_m2, e.radius_m);
  EXPECT_LT(e.residual_m2, 0.01 * e.start_residual_m2);
}

TEST(HelixCentrelineTest, RigidMotionInvariance) {
  const auto poses = ReferenceChain(testing::Helix(), 0.0);
  const HelixCentreline dut(Options(kReferenceBodies));
  HelixCentrelineEstimate e, g_e;
  ASSERT_EQ(dut.Compute(poses, nullptr, &e), ChainStatus::kOk);
  Eigen::Isometry3d g = Eigen::Isometry3d::Identity();
  g.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  g.translation() = Eigen::Vector3d(5, -3, 2);
  std::vector<Eigen::Isometry3d> moved;
  for (const auto& p : poses) moved.push_back(g * p);
  ASSERT_EQ(dut.Compute(moved, nullptr, &g_e), ChainStatus::kOk);
  EXPECT_LT((g_e.body_in_base.matrix() - (g * e.body_in_base).matrix()).norm(), 1e-6);
  EXPECT_NEAR(g_e.residual_m2, e.residual_m2, 1e-9);
}

TEST(HelixCentrelineTest, BadInput) {
  const HelixCentreline dut(Options(16));
  HelixCentrelineEstimate e;
  auto poses = ExactHelix(16, 0.1, 1.5, 0.4, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ());
  EXPECT_EQ(dut.Compute(std::span<const Eigen::Isometry3d>(poses.data(), 15), nullptr, &e), ChainStatus::kWrongSize);
  poses[3].translation().x() = std::nan("");
  EXPECT_EQ(dut.Compute(poses, nullptr, &e), ChainStatus::kNonFinite);
  // A straight chain: every link on the fitted line, so no y.
  std::vector<Eigen::Isometry3d> line(16, Eigen::Isometry3d::Identity());
  for (int i = 0; i < 16; ++i) line[static_cast<size_t>(i)].translation() = Eigen::Vector3d(0.064 * i, 0, 0);
  EXPECT_EQ(dut.Compute(line, nullptr, &e), ChainStatus::kDegenerateShape);
  HelixCentrelineOptions o = Options(4);
  EXPECT_THROW(HelixCentreline{o}, std::invalid_argument);
  o = Options(16);
  o.reference_index = 16;
  EXPECT_THROW(HelixCentreline{o}, std::invalid_argument);
  o = Options(16);
  o.restart_angle_rad = std::nan("");
  EXPECT_THROW(HelixCentreline{o}, std::invalid_argument);
}

}  // namespace
}  // namespace snake::estimators
