#include "snake/estimators/virtual_chassis.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "reference_chain.h"
#include "snake/estimators/kinematics.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/kinematics.h"

namespace snake::estimators {
namespace {

using testing::AngleBetween;
using testing::kPi;
using testing::ReferenceChain;
using testing::ReferenceOptions;

BodyFrameEstimate Vc(const std::vector<Eigen::Isometry3d>& bodies, const Eigen::Matrix3d* reference = nullptr,
                     VirtualChassisOptions o = ReferenceOptions()) {
  o.module_count = static_cast<int>(bodies.size());
  const VirtualChassis dut(o);
  BodyFrameEstimate out;
  EXPECT_EQ(dut.ComputeRelativeTo(bodies, reference, &out), ChainStatus::kOk);
  return out;
}

std::vector<Eigen::Vector3d> Positions(const std::vector<Eigen::Isometry3d>& poses) {
  std::vector<Eigen::Vector3d> p;
  for (const auto& t : poses) p.push_back(t.translation());
  return p;
}

void ExpectS(const BodyFrameEstimate& e, double s1, double s2, double s3, double tol) {
  EXPECT_NEAR(e.singular_values_m(0), s1, tol);
  EXPECT_NEAR(e.singular_values_m(1), s2, tol);
  EXPECT_NEAR(e.singular_values_m(2), s3, tol);
}

// ---- 7.1 The SVD virtual chassis ----

// VC-1: COM (8, 0, 0), S = (L sqrt(n (n^2 - 1) / 12), 0, 0), x = (-1, 0, 0) toward the head, and
// the degeneracy reported: y and z come from the head-fixed fallback (up = the head's z).
TEST(VirtualChassisTest, Vc1StraightChainIsReportedAndFallsBackToTheHead) {
  const BodyFrameEstimate e = Vc(ReferenceChain(std::vector<double>(17, 0.0)));
  EXPECT_TRUE(e.body_in_base.translation().isApprox(Eigen::Vector3d(8, 0, 0), 1e-12));
  ExpectS(e, 20.19901, 0, 0, 1e-5);
  EXPECT_NEAR(e.singular_values_m(0), std::sqrt(17.0 * (17 * 17 - 1) / 12), 1e-12);
  EXPECT_NE(e.flags & kStraight, 0);
  EXPECT_EQ(e.fallback_weight, 1.0);
  const Eigen::Matrix3d r = e.body_in_base.linear();
  EXPECT_TRUE(r.col(0).isApprox(Eigen::Vector3d(-1, 0, 0), 1e-12));
  EXPECT_TRUE(r.col(2).isApprox(Eigen::Vector3d(0, 0, 1), 1e-12));  // the head's up
  EXPECT_TRUE(r.col(1).isApprox(Eigen::Vector3d(0, -1, 0), 1e-12));
  // 16 bare collinear unit-spaced points: S1 = sqrt(340).
  std::vector<Eigen::Isometry3d> points(16, Eigen::Isometry3d::Identity());
  for (size_t i = 0; i < points.size(); ++i) points[i].translation() = Eigen::Vector3d(static_cast<double>(i), 0, 0);
  const BodyFrameEstimate p = Vc(points);
  EXPECT_NEAR(p.singular_values_m(0), 18.43909, 1e-5);
  EXPECT_NE(p.flags & kStraight, 0);
}

// VC-2: planar lateral wave: COM, S, the axes (x toward the head, z the plane normal with
// z . z_head >= 0) and the head and tail in the VC; S at other phases.
TEST(VirtualChassisTest, Vc2PlanarLateralWave) {
  const auto theta = testing::ReferenceAngles(testing::PlanarWave(), 0.0);
  const double pattern[] = {+1, +1, -1, -1, +1, +1, -1, -1};  // spec: theta_odd = +-0.49497
  for (size_t j = 1; j < 17; ++j) {
    EXPECT_NEAR(theta[j], j % 2 == 1 ? pattern[j / 2] * 0.49497 : 0.0, 1e-5) << j;
  }
  const auto bodies = ReferenceChain(theta);
  const BodyFrameEstimate e = Vc(bodies);
  EXPECT_EQ(e.flags & (kStraight | kAmbiguousXY | kAmbiguousYZ), 0);  // planar is not degenerate
  EXPECT_EQ(e.fallback_weight, 0.0);
  EXPECT_TRUE(e.body_in_base.translation().isApprox(Eigen::Vector3d(6.53606, 3.78215, 0), 1e-6));
  ExpectS(e, 19.00501, 1.44461, 0, 1e-5);
  const Eigen::Matrix3d r = e.body_in_base.linear();
  EXPECT_LT((r.col(0) - Eigen::Vector3d(-0.86788, -0.49677, 0)).norm(), 1e-5);
  EXPECT_LT((r.col(1) - Eigen::Vector3d(0.49677, -0.86788, 0)).norm(), 1e-5);
  EXPECT_LT((r.col(2) - Eigen::Vector3d(0, 0, 1)).norm(), 1e-12);
  const Eigen::Isometry3d inv = e.body_in_base.inverse();
  EXPECT_LT((inv * bodies.front().translation() - Eigen::Vector3d(7.55139, 0.03556, 0)).norm(), 1e-5);
  EXPECT_LT((inv * bodies.back().translation() - Eigen::Vector3d(-7.48380, 0.40996, 0)).norm(), 1e-5);
  ExpectS(Vc(ReferenceChain(testing::PlanarWave(), 0.3)), 18.997077, 1.504056, 0, 1e-6);
  ExpectS(Vc(ReferenceChain(testing::PlanarWave(), 1.0)), 18.971954, 1.611176, 0, 1e-6);
  ExpectS(Vc(ReferenceChain(testing::PlanarWave(), 2.0)), 18.975867, 1.507773, 0, 1e-6);
}

// VC-3: the rolling arc is exactly planar with S nearly constant over the cycle, and in the VC
// (signs continuous) the modules barely move: the motion is an internal twist.
TEST(VirtualChassisTest, Vc3RollingArcIsAnInternalTwist) {
  const auto at0 = ReferenceChain(testing::RollingArc(), 0.0);
  const BodyFrameEstimate e0 = Vc(at0);
  ExpectS(e0, 17.090733, 5.856770, 0, 1e-6);
  EXPECT_TRUE(e0.body_in_base.translation().isApprox(Eigen::Vector3d(4.99591, 0, -4.46803), 1e-6));
  ExpectS(Vc(ReferenceChain(testing::RollingArc(), 0.3)), 17.09236, 5.855409, 0, 1e-5);
  ExpectS(Vc(ReferenceChain(testing::RollingArc(), 1.0)), 17.09497, 5.853240, 0, 1e-5);

  VirtualChassisOptions o = ReferenceOptions();
  VirtualChassis dut(o);
  std::vector<Eigen::Vector3d> first;
  double largest_motion = 0;
  for (int k = 0; k <= 72; ++k) {  // 73 phases over [0, 2 pi]
    const auto bodies = ReferenceChain(testing::RollingArc(), 2 * kPi * k / 72);
    BodyFrameEstimate e;
    ASSERT_EQ(dut.Compute(bodies, &e), ChainStatus::kOk);
    EXPECT_LT(e.singular_values_m(2), 1e-12) << k;
    EXPECT_GE(e.singular_values_m(0), 17.0907 - 1e-4);
    EXPECT_LE(e.singular_values_m(0), 17.0960 + 1e-4);
    EXPECT_GE(e.singular_values_m(1), 5.8524 - 1e-4);
    EXPECT_LE(e.singular_values_m(1), 5.8568 + 1e-4);
    std::vector<Eigen::Isometry3d> in_vc(bodies.size());
    ASSERT_EQ(ExpressInBody(e.body_in_base, bodies, in_vc), ChainStatus::kOk);
    if (k == 0) {
      first = Positions(in_vc);
      // The head in the VC, spec: ~(6.186, 2.58, 0). At wt = 0 the arc bends about y only, so
      // its normal z is perpendicular to the head's up and A11 leaves y's sign to a tie-break
      // (ours: y . up >= 0, giving y = -2.58); the spec fixes none, so only |y| is checked.
      EXPECT_NEAR(first[0].x(), 6.186, 1e-3);
      EXPECT_NEAR(std::abs(first[0].y()), 2.58, 5e-3);
      EXPECT_NEAR(first[0].z(), 0.0, 1e-12);
    }
    for (size_t i = 0; i < bodies.size(); ++i) {
      largest_motion = std::max(largest_motion, (in_vc[i].translation() - first[i]).norm());
    }
  }
  EXPECT_LT(largest_motion, 0.01);  // spec: < 0.01 L (measured 0.0059 L)
  RecordProperty("largest_module_motion_in_vc_L", std::to_string(largest_motion));
}

// VC-4: sidewinding: three distinct singular values; over 400 steps of 0.05 rad no axis jumps.
TEST(VirtualChassisTest, Vc4SidewindingKeepsItsSigns) {
  const BodyFrameEstimate e0 = Vc(ReferenceChain(testing::Sidewinding(), 0.0));
  ExpectS(e0, 18.517968, 1.577315, 0.631808, 1e-6);
  EXPECT_TRUE(e0.body_in_base.translation().isApprox(Eigen::Vector3d(6.69307, 3.08017, -0.47155), 1e-6));
  EXPECT_NEAR(e0.body_in_base.linear().determinant(), 1.0, 1e-12);
  EXPECT_EQ(e0.flags & (kStraight | kAmbiguousXY | kAmbiguousYZ), 0);
  ExpectS(Vc(ReferenceChain(testing::Sidewinding(), 0.3)), 18.51329, 1.633869, 0.629308, 1e-5);
  ExpectS(Vc(ReferenceChain(testing::Sidewinding(), 1.0)), 18.50758, 1.672808, 0.633046, 1e-5);
  ExpectS(Vc(ReferenceChain(testing::Sidewinding(), 2.0)), 18.51501, 1.518002, 0.650770, 1e-5);

  VirtualChassis dut(ReferenceOptions());
  Eigen::Matrix3d previous = Eigen::Matrix3d::Identity();
  double worst_dot = 1;
  for (int k = 0; k < 400; ++k) {
    BodyFrameEstimate e;
    ASSERT_EQ(dut.Compute(ReferenceChain(testing::Sidewinding(), 0.05 * k), &e), ChainStatus::kOk);
    const Eigen::Matrix3d r = e.body_in_base.linear();
    EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
    if (k > 0) {
      for (int a = 0; a < 3; ++a) worst_dot = std::min(worst_dot, r.col(a).dot(previous.col(a)));
    }
    previous = r;
  }
  EXPECT_GT(worst_dot, 0.9);
}

// VC-5: pipe-crawling helix: S2 ~ S3 (ratio 0.950) must be flagged as ambiguous (class 1).
TEST(VirtualChassisTest, Vc5HelixIsFlaggedAmbiguous) {
  const BodyFrameEstimate e = Vc(ReferenceChain(testing::Helix(), 0.0));
  ExpectS(e, 18.42191, 1.67586, 1.59218, 1e-5);
  EXPECT_NEAR(e.singular_values_m(2) / e.singular_values_m(1), 0.950, 5e-4);
  EXPECT_NE(e.flags & kAmbiguousYZ, 0);
  EXPECT_EQ(e.flags & (kStraight | kAmbiguousXY), 0);
  const BodyFrameEstimate e5 = Vc(ReferenceChain(testing::Helix(), 0.5));
  ExpectS(e5, 18.424056, 1.676499, 1.593486, 1e-6);
  EXPECT_NE(e5.flags & kAmbiguousYZ, 0);
}

Eigen::Isometry3d RandomRigid(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  const Eigen::Quaterniond q = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized();
  Eigen::Isometry3d g = Eigen::Isometry3d::Identity();
  g.linear() = q.toRotationMatrix();
  g.translation() = Eigen::Vector3d(n(rng), n(rng), n(rng)) * 10;
  return g;
}

// VC-6: a rigid motion G of all input poses moves the VC by G (signs aligned through the
// previous-frame rule with G T_VC as the reference); link poses in the VC and S unchanged.
TEST(VirtualChassisTest, Vc6RigidMotionInvariance) {
  std::mt19937 rng(6);
  for (const auto& gait : {testing::PlanarWave(), testing::RollingArc(), testing::Sidewinding(), testing::Helix()}) {
    const auto bodies = ReferenceChain(gait, 0.4);
    const BodyFrameEstimate e = Vc(bodies);
    for (int trial = 0; trial < 20; ++trial) {
      const Eigen::Isometry3d g = RandomRigid(rng);
      std::vector<Eigen::Isometry3d> moved(bodies.size());
      for (size_t i = 0; i < bodies.size(); ++i) moved[i] = g * bodies[i];
      const Eigen::Matrix3d reference = g.linear() * e.body_in_base.linear();
      const BodyFrameEstimate em = Vc(moved, &reference);
      EXPECT_LT(((g * e.body_in_base).matrix() - em.body_in_base.matrix()).cwiseAbs().maxCoeff(), 1e-12);
      EXPECT_LT((em.singular_values_m - e.singular_values_m).cwiseAbs().maxCoeff(), 1e-12);
      std::vector<Eigen::Isometry3d> a(bodies.size()), b(bodies.size());
      ASSERT_EQ(ExpressInBody(e.body_in_base, bodies, a), ChainStatus::kOk);
      ASSERT_EQ(ExpressInBody(em.body_in_base, moved, b), ChainStatus::kOk);
      for (size_t i = 0; i < bodies.size(); ++i) {
        EXPECT_LT((a[i].matrix() - b[i].matrix()).cwiseAbs().maxCoeff(), 1e-12);
      }
      // Without a reference the initial rules are rigid-invariant too (they use the head's pose).
      const BodyFrameEstimate ei = Vc(moved);
      EXPECT_LT(((g * e.body_in_base).matrix() - ei.body_in_base.matrix()).cwiseAbs().maxCoeff(), 1e-12);
    }
  }
}

// VC-7: 10^4 random non-degenerate shapes give proper rotations; a previous frame with x and y
// negated flips the returned x and y, and only those.
TEST(VirtualChassisTest, Vc7HandednessAndTheSignApi) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> angle(-1.5, 1.5);
  const VirtualChassis dut(ReferenceOptions());
  int checked = 0;
  for (int trial = 0; trial < 10000; ++trial) {
    std::vector<double> q(17);
    for (double& x : q) x = angle(rng);
    const auto bodies = ReferenceChain(q);
    BodyFrameEstimate e;
    ASSERT_EQ(dut.ComputeRelativeTo(bodies, nullptr, &e), ChainStatus::kOk);
    const Eigen::Matrix3d r = e.body_in_base.linear();
    ASSERT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12) << trial;
    ASSERT_NEAR(r.determinant(), 1.0, 1e-12) << trial;
    if (e.fallback_weight > 0) continue;  // blended y is not the principal axis
    ++checked;
    Eigen::Matrix3d flipped = r;
    flipped.col(0) = -r.col(0);
    flipped.col(1) = -r.col(1);
    BodyFrameEstimate f;
    ASSERT_EQ(dut.ComputeRelativeTo(bodies, &flipped, &f), ChainStatus::kOk);
    const Eigen::Matrix3d rf = f.body_in_base.linear();
    ASSERT_LT((rf.col(0) + r.col(0)).norm(), 1e-12) << trial;
    ASSERT_LT((rf.col(1) + r.col(1)).norm(), 1e-12) << trial;
    ASSERT_LT((rf.col(2) - r.col(2)).norm(), 1e-12) << trial;  // z = x cross y is unchanged
    ASSERT_TRUE(f.body_in_base.translation().isApprox(e.body_in_base.translation(), 1e-12));
  }
  EXPECT_GT(checked, 9000);
}

// VC-8: the VC does not depend on the order of the points, given the head's index.
TEST(VirtualChassisTest, Vc8PermutationOfThePoints) {
  std::mt19937 rng(8);
  const auto bodies = ReferenceChain(testing::Sidewinding(), 0.7);
  const BodyFrameEstimate e = Vc(bodies);
  std::vector<size_t> order(bodies.size());
  std::iota(order.begin(), order.end(), size_t{0});
  for (int trial = 0; trial < 20; ++trial) {
    std::shuffle(order.begin(), order.end(), rng);
    std::vector<Eigen::Isometry3d> permuted(bodies.size());
    VirtualChassisOptions o = ReferenceOptions();
    for (size_t i = 0; i < order.size(); ++i) {
      permuted[i] = bodies[order[i]];
      if (order[i] == 0) o.head_index = static_cast<int>(i);
    }
    const BodyFrameEstimate ep = Vc(permuted, nullptr, o);
    EXPECT_LT((ep.body_in_base.matrix() - e.body_in_base.matrix()).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((ep.singular_values_m - e.singular_values_m).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// ---- The straight-chain fallback (A.4 class 2, A.6.2) ----

// Joint 8 of the straight reference chain bends about the head's z (up) and then another
// about y: the frame turns from the head-fixed fallback to the principal axes smoothly, and
// once straight again it is the fallback frame again.
TEST(VirtualChassisTest, FallbackBlendsSmoothlyIntoThePrincipalAxes) {
  for (size_t joint : {size_t{7}, size_t{8}}) {  // 7: lateral (about z), 8: dorsal (about y)
    VirtualChassis dut(ReferenceOptions());
    std::vector<double> q(17, 0.0);
    BodyFrameEstimate start;
    ASSERT_EQ(dut.Compute(ReferenceChain(q), &start), ChainStatus::kOk);
    Eigen::Matrix3d previous = start.body_in_base.linear();
    double largest_step = 0, previous_weight = 1;
    bool saw_blend = false;
    const double step_rad = 1e-3;
    for (int k = -600; k <= 600; ++k) {
      q[joint] = step_rad * (600 - std::abs(k));
      BodyFrameEstimate e;
      ASSERT_EQ(dut.Compute(ReferenceChain(q), &e), ChainStatus::kOk);
      largest_step = std::max(largest_step, AngleBetween(previous, e.body_in_base.linear()));
      previous = e.body_in_base.linear();
      if (e.fallback_weight > 0 && e.fallback_weight < 1) saw_blend = true;
      if (k <= 0) {
        EXPECT_LE(e.fallback_weight, previous_weight + 1e-12) << k;  // bending: monotone
      }
      previous_weight = e.fallback_weight;
      if (k == 0) {
        EXPECT_EQ(e.fallback_weight, 0.0);  // 0.6 rad: well determined
        EXPECT_EQ(e.flags & kStraight, 0);
      }
    }
    EXPECT_TRUE(saw_blend);
    EXPECT_NE(start.flags & kStraight, 0);
    // The band S2/S1 in [0.02, 0.05] spans about 0.1 rad of this joint and the turn is at most
    // 90 deg with a smoothstep (slope 1.5): <= 1.5 * (pi / 2) * 1e-3 / 0.1 per step, plus the
    // principal axes' own motion. 0.05 rad rules out jumps.
    EXPECT_LT(largest_step, 0.05) << "joint " << joint;
    EXPECT_LT(AngleBetween(previous, start.body_in_base.linear()), 1e-12) << "joint " << joint;
    RecordProperty("largest_step_rad_joint_" + std::to_string(joint), std::to_string(largest_step));
  }
}

// ---- 7.2 The shape-matching (Wahba) virtual chassis ----

// WA-1: B = R0 A + t gives R = R0.
TEST(ShapeMatchingTest, Wa1RecoversARotation) {
  const auto a = Positions(ReferenceChain(testing::Sidewinding(), 0.0));
  const Eigen::Matrix3d r0 =
      (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  std::vector<Eigen::Vector3d> b;
  for (const auto& p : a) b.push_back(r0 * p + Eigen::Vector3d(1.0, -2.0, 0.5));
  Eigen::Matrix3d r;
  ASSERT_EQ(WahbaRotation(a, b, &r), ChainStatus::kOk);
  EXPECT_LT((r - r0).cwiseAbs().maxCoeff(), 1e-12);

  // The chassis: the same shape moved rigidly turns the frame by R0.
  VirtualChassisOptions o = ReferenceOptions();
  ShapeMatchingChassis dut(o);
  const auto bodies = ReferenceChain(testing::Sidewinding(), 0.0);
  BodyFrameEstimate e0, e1;
  ASSERT_EQ(dut.Compute(bodies, &e0), ChainStatus::kOk);
  std::vector<Eigen::Isometry3d> moved(bodies.size());
  Eigen::Isometry3d g = Eigen::Isometry3d::Identity();
  g.linear() = r0;
  g.translation() = Eigen::Vector3d(1.0, -2.0, 0.5);
  for (size_t i = 0; i < bodies.size(); ++i) moved[i] = g * bodies[i];
  ASSERT_EQ(dut.Compute(moved, &e1), ChainStatus::kOk);
  EXPECT_LT((e1.body_in_base.linear() - r0 * e0.body_in_base.linear()).cwiseAbs().maxCoeff(), 1e-12);
}

// WA-2: identical shapes give R = I and the origin at the COM.
TEST(ShapeMatchingTest, Wa2IdenticalShapesGiveTheIdentity) {
  const auto bodies = ReferenceChain(testing::Helix(), 0.2);
  Eigen::Matrix3d r;
  ASSERT_EQ(WahbaRotation(Positions(bodies), Positions(bodies), &r), ChainStatus::kOk);
  EXPECT_LT((r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  ShapeMatchingChassis dut(ReferenceOptions());
  BodyFrameEstimate e0, e1;
  ASSERT_EQ(dut.Compute(bodies, &e0), ChainStatus::kOk);
  // The first frame is the SVD virtual chassis (spec 3.6's initialisation).
  EXPECT_LT((e0.body_in_base.matrix() - Vc(bodies).body_in_base.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  ASSERT_EQ(dut.Compute(bodies, &e1), ChainStatus::kOk);
  EXPECT_LT((e1.body_in_base.matrix() - e0.body_in_base.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  Eigen::Vector3d com = Eigen::Vector3d::Zero();
  for (const auto& b : bodies) com += b.translation() / 17.0;
  EXPECT_LT((e1.body_in_base.translation() - com).norm(), 1e-12);
}

// WA-3: matching the non-planar sidewinding set to its mirror image still gives det R = +1
// (M forces a proper rotation), with a non-zero residual.
TEST(ShapeMatchingTest, Wa3ReflectionGuard) {
  const auto a = Positions(ReferenceChain(testing::Sidewinding(), 0.0));
  std::vector<Eigen::Vector3d> b;
  for (const auto& p : a) b.emplace_back(-p.x(), p.y(), p.z());
  Eigen::Matrix3d r;
  ASSERT_EQ(WahbaRotation(a, b, &r), ChainStatus::kOk);
  EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
  EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  Eigen::Vector3d ca = Eigen::Vector3d::Zero(), cb = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < a.size(); ++i) {
    ca += a[i] / 17.0;
    cb += b[i] / 17.0;
  }
  double residual = 0;
  for (size_t i = 0; i < a.size(); ++i) residual += (r * (a[i] - ca) - (b[i] - cb)).squaredNorm();
  EXPECT_GT(residual, 1e-3);
}

// WA-4: over 100 steps of 0.05 rad the shape-matching frame changes smoothly (largest step
// < 0.1 rad; spec measured 0.051 rad on the helix and 0.036 rad on sidewinding); a straight
// chain is reported as degenerate.
TEST(ShapeMatchingTest, Wa4StableOnTheHelixAndSidewinding) {
  for (const auto& gait : {testing::Helix(), testing::Sidewinding()}) {
    ShapeMatchingChassis dut(ReferenceOptions());
    Eigen::Matrix3d previous;
    double largest = 0;
    for (int k = 0; k <= 100; ++k) {
      BodyFrameEstimate e;
      ASSERT_EQ(dut.Compute(ReferenceChain(gait, 0.05 * k), &e), ChainStatus::kOk);
      const Eigen::Matrix3d r = e.body_in_base.linear();
      ASSERT_NEAR(r.determinant(), 1.0, 1e-12);
      if (k > 0) largest = std::max(largest, AngleBetween(previous, r));
      previous = r;
    }
    EXPECT_LT(largest, 0.1);
    RecordProperty(gait.delta > 1 ? "helix_largest_step_rad" : "sidewinding_largest_step_rad", std::to_string(largest));
  }
  const auto straight = ReferenceChain(std::vector<double>(17, 0.0));
  Eigen::Matrix3d r;
  EXPECT_EQ(WahbaRotation(Positions(straight), Positions(straight), &r), ChainStatus::kDegenerateShape);
  ShapeMatchingChassis dut(ReferenceOptions());
  BodyFrameEstimate e0, e1;
  ASSERT_EQ(dut.Compute(straight, &e0), ChainStatus::kOk);
  ASSERT_EQ(dut.Compute(straight, &e1), ChainStatus::kOk);
  EXPECT_NE(e1.flags & kStraight, 0);
  // Rotation about the line is unobservable: the frame stays where it was (head-fixed).
  EXPECT_LT((e1.body_in_base.matrix() - e0.body_in_base.matrix()).cwiseAbs().maxCoeff(), 1e-12);
}

// WA-5: over many gait cycles the shape-matching frame drifts against the SVD VC (recorded,
// not asserted zero); for a rigidly moving shape R^T (B - p_bar) reproduces the previous shape.
TEST(ShapeMatchingTest, Wa5DriftAndInternalConsistency) {
  ShapeMatchingChassis dut(ReferenceOptions());
  VirtualChassis svd(ReferenceOptions());
  double drift = 0;
  for (int k = 0; k <= 1890; ++k) {  // 15 cycles of sidewinding (126 steps of 0.05 rad each)
    const auto bodies = ReferenceChain(testing::Sidewinding(), 0.05 * k);
    BodyFrameEstimate w, s;
    ASSERT_EQ(dut.Compute(bodies, &w), ChainStatus::kOk);
    ASSERT_EQ(svd.Compute(bodies, &s), ChainStatus::kOk);
    if (k % 126 == 0) drift = AngleBetween(w.body_in_base.linear(), s.body_in_base.linear());
  }
  RecordProperty("drift_against_svd_vc_rad_after_15_cycles", std::to_string(drift));
  EXPECT_TRUE(std::isfinite(drift));

  std::mt19937 rng(55);
  ShapeMatchingChassis rigid(ReferenceOptions());
  const auto shape = ReferenceChain(testing::Helix(), 0.3);
  BodyFrameEstimate previous;
  std::vector<Eigen::Isometry3d> previous_poses = shape;
  ASSERT_EQ(rigid.Compute(shape, &previous), ChainStatus::kOk);
  for (int k = 0; k < 50; ++k) {
    const Eigen::Isometry3d g = RandomRigid(rng);
    std::vector<Eigen::Isometry3d> moved(shape.size());
    for (size_t i = 0; i < shape.size(); ++i) moved[i] = g * shape[i];
    BodyFrameEstimate e;
    ASSERT_EQ(rigid.Compute(moved, &e), ChainStatus::kOk);
    for (size_t i = 0; i < shape.size(); ++i) {
      const Eigen::Vector3d now = e.body_in_base.inverse() * moved[i].translation();
      const Eigen::Vector3d before = previous.body_in_base.inverse() * previous_poses[i].translation();
      ASSERT_LT((now - before).norm(), 1e-12) << k << " " << i;
    }
    previous = e;
    previous_poses = moved;
  }
}

// ---- The SEA Snake chain: estimators' chassis against the emulator's ----

// Sidewinding on the SEA Snake geometry with the default options: signs stay continuous, and
// where the shape determines the frame (no flags) it is the emulator's virtual chassis, the
// body frame of the ground truth.
TEST(VirtualChassisTest, SeaSnakeSidewindingMatchesTheEmulatorsChassis) {
  const ChainKinematics fk;
  VirtualChassis dut;
  vcan_sim::BodyFrameTracker truth(vcan_sim::BodyFrameKind::kVirtualChassis, vcan_sim::ChainGeometry{},
                                   vcan_sim::VirtualChassisBlend{1e-6, 1e-4});
  std::vector<double> q(16);
  std::vector<Eigen::Isometry3d> poses(16);
  Eigen::Matrix3d previous = Eigen::Matrix3d::Identity();
  double worst_dot = 1, worst_difference = 0;
  for (int k = 0; k < 400; ++k) {
    const double t = 0.01 * k;  // 100 Hz, 0.5 Hz gait
    for (size_t i = 0; i < 16; ++i) {
      q[i] = 0.6 * std::sin(2 * kPi * 0.5 * t + kPi / 4 * static_cast<double>(i) + (i % 2 == 0 ? kPi / 4 : 0.0));
    }
    ASSERT_EQ(fk.ForwardKinematics(q, poses), ChainStatus::kOk);
    BodyFrameEstimate e;
    ASSERT_EQ(dut.Compute(poses, &e), ChainStatus::kOk);
    ASSERT_EQ(e.flags & (kStraight | kAmbiguousXY | kAmbiguousYZ), 0) << k;
    const Eigen::Isometry3d t_truth = truth.Compute(poses, true);
    worst_difference = std::max(worst_difference, (t_truth.matrix() - e.body_in_base.matrix()).cwiseAbs().maxCoeff());
    if (k > 0) {
      for (int a = 0; a < 3; ++a) worst_dot = std::min(worst_dot, e.body_in_base.linear().col(a).dot(previous.col(a)));
    }
    previous = e.body_in_base.linear();
  }
  EXPECT_GT(worst_dot, 0.9);
  EXPECT_LT(worst_difference, 1e-9);
}

// ---- Real time and bad input ----

TEST(VirtualChassisTest, ComputeDoesNotAllocate) {
  VirtualChassisOptions o;
  o.module_count = kMaxModules;
  KinematicsOptions ko;
  ko.module_count = kMaxModules;
  const ChainKinematics fk(ko);
  std::vector<double> q(kMaxModules);
  for (size_t i = 0; i < q.size(); ++i) q[i] = 0.5 * std::sin(0.4 * static_cast<double>(i));
  std::vector<Eigen::Isometry3d> poses(kMaxModules), in_body(kMaxModules);
  ASSERT_EQ(fk.ForwardKinematics(q, poses), ChainStatus::kOk);
  VirtualChassis vc(o);
  ShapeMatchingChassis wahba(o);
  std::vector<Eigen::Isometry3d> straight(kMaxModules);
  ASSERT_EQ(fk.ForwardKinematics(std::vector<double>(kMaxModules, 0.0), straight), ChainStatus::kOk);
  std::vector<Eigen::Vector3d> a = Positions(poses);
  BodyFrameEstimate e;
  Eigen::Matrix3d r;
  long allocations = -1;
  int failures = 0;
  {
    snake::testing::LimitMalloc guard;
    for (int k = 0; k < 3; ++k) {
      failures += vc.Compute(poses, &e) != ChainStatus::kOk;
      failures += vc.Compute(straight, &e) != ChainStatus::kOk;
      failures += vc.ComputeRelativeTo(poses, &vc.previous_rotation(), &e) != ChainStatus::kOk;
      failures += wahba.Compute(poses, &e) != ChainStatus::kOk;
      failures += wahba.Compute(straight, &e) != ChainStatus::kOk;
      failures += WahbaRotation(a, a, &r) != ChainStatus::kOk;
      failures += ExpressInBody(e.body_in_base, poses, in_body) != ChainStatus::kOk;
    }
    allocations = guard.allocations();
  }
  EXPECT_EQ(failures, 0);
  EXPECT_EQ(allocations, 0);
}

void ExpectThrowsNaming(const VirtualChassisOptions& o, const std::string& name) {
  try {
    VirtualChassis dut(o);
    FAIL() << "expected std::invalid_argument naming " << name;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
  }
  EXPECT_THROW(ShapeMatchingChassis{o}, std::invalid_argument);
}

TEST(VirtualChassisTest, BadOptionsThrowNamingTheOption) {
  VirtualChassisOptions o;
  o.module_count = 2;
  ExpectThrowsNaming(o, "module_count");
  o.module_count = kMaxModules + 1;
  ExpectThrowsNaming(o, "module_count");
  o = {};
  o.head_index = 16;
  ExpectThrowsNaming(o, "head_index");
  o = {};
  o.up_in_head = Eigen::Vector3d::Zero();
  ExpectThrowsNaming(o, "up_in_head");
  o = {};
  o.up_in_head.x() = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowsNaming(o, "up_in_head");
  o = {};
  o.straight_ratio = -0.1;
  ExpectThrowsNaming(o, "straight_ratio");
  o = {};
  o.determined_ratio = 0.01;  // below straight_ratio
  ExpectThrowsNaming(o, "determined_ratio");
  o = {};
  o.straight_s2_m = std::numeric_limits<double>::infinity();
  ExpectThrowsNaming(o, "straight_s2_m");
  o = {};
  o.ambiguous_ratio = 0;
  ExpectThrowsNaming(o, "ambiguous_ratio");
}

TEST(VirtualChassisTest, BadCycleInputReturnsAStatusAndKeepsTheState) {
  VirtualChassis dut(ReferenceOptions());
  ShapeMatchingChassis wahba(ReferenceOptions());
  const auto good = ReferenceChain(testing::Sidewinding(), 0.0);
  BodyFrameEstimate e, before;
  ASSERT_EQ(dut.Compute(good, &before), ChainStatus::kOk);
  ASSERT_EQ(wahba.Compute(good, &e), ChainStatus::kOk);
  e = before;
  auto bad = good;
  bad[5].translation().y() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(dut.Compute(bad, &e), ChainStatus::kNonFinite);
  EXPECT_EQ(wahba.Compute(bad, &e), ChainStatus::kNonFinite);
  EXPECT_TRUE(e.body_in_base.isApprox(before.body_in_base));  // output untouched
  EXPECT_EQ(dut.Compute(std::span(good).first(16), &e), ChainStatus::kWrongSize);
  EXPECT_EQ(wahba.Compute(std::span(good).first(16), &e), ChainStatus::kWrongSize);
  std::vector<Eigen::Isometry3d> coincident(17, Eigen::Isometry3d::Identity());
  EXPECT_EQ(dut.Compute(coincident, &e), ChainStatus::kDegenerateShape);
  EXPECT_EQ(wahba.Compute(coincident, &e), ChainStatus::kDegenerateShape);
  Eigen::Matrix3d nan_reference = Eigen::Matrix3d::Identity();
  nan_reference(0, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(dut.ComputeRelativeTo(good, &nan_reference, &e), ChainStatus::kNonFinite);
  EXPECT_TRUE(dut.previous_rotation().isApprox(before.body_in_base.linear()));  // state kept
  Eigen::Matrix3d r;
  const auto a = Positions(good);
  EXPECT_EQ(WahbaRotation(std::span(a).first(2), std::span(a).first(2), &r), ChainStatus::kWrongSize);
  EXPECT_EQ(WahbaRotation(a, std::span(a).first(16), &r), ChainStatus::kWrongSize);
  std::vector<Eigen::Isometry3d> out(3);
  EXPECT_EQ(ExpressInBody(before.body_in_base, good, out), ChainStatus::kWrongSize);
}

}  // namespace
}  // namespace snake::estimators
