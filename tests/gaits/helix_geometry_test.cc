// Helix radius and pitch <-> amplitude and spatial frequency: the analytic cases of the spec
// (the rolling arc r = 2L/A, its G9 circumradii; pitch 1.6 L at A = 1.2, nu = 0.015), round
// trips, the errors, and the helix built by forward kinematics (spec 1.3's chain) measured with
// the estimators' helix centreline fit; the Ch. 3 <-> Ch. 5 (pipe) forms.
#include "snake/gaits/helix_geometry.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "snake/common/gait_function.h"
#include "snake/estimators/helix_centreline.h"

namespace snake::gaits {
namespace {

constexpr double kPi = std::numbers::pi;

std::string Message(auto&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return {};
}

// Spec 1.3's chain: per module, translate L/2 along z, turn theta about x (odd n, lateral) or y
// (even n, dorsal), translate L/2. Poses at the joints.
std::vector<Eigen::Isometry3d> JointPoses(const std::vector<double>& theta, double link_m) {
  std::vector<Eigen::Isometry3d> out;
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  const Eigen::Translation3d half(0, 0, link_m / 2);
  for (std::size_t i = 0; i < theta.size(); ++i) {
    t = t * half;
    out.push_back(t);
    const Eigen::Vector3d axis = i % 2 == 0 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
    t = t * Eigen::AngleAxisd(theta[i], axis) * half;
  }
  return out;
}

std::vector<double> HelixAngles(const HelixShape& s, int joints, double gamma_cycles) {
  common::GaitFunctionOptions o;
  o.model = common::GaitModel::kHelix;
  o.joint_count = joints;
  const common::GaitFunction g(o);
  std::vector<double> theta(static_cast<std::size_t>(joints));
  const double a[3] = {gamma_cycles, s.amplitude_rad, s.spatial_frequency_cycles_per_module};
  g.Evaluate(a, theta);
  return theta;
}

double Circumradius(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const double ab = (a - b).norm(), bc = (b - c).norm(), ca = (c - a).norm();
  return ab * bc * ca / (2.0 * ((b - a).cross(c - a)).norm());
}

TEST(HelixGeometryTest, RollingArcIsTwoLinksOverAmplitude) {
  for (double a : {0.1, 0.4, 1.2}) {
    const auto g = GeometryFromHelix({a, 0.0}, 0.064);
    EXPECT_NEAR(g.radius_m, 2 * 0.064 / a, 1e-15);
    EXPECT_EQ(g.pitch_m, 0.0);
  }
}

// Spec G9: the circumradius of the first, middle and last joints of the 16-joint rolling arc
// is ~2L/A (19.99, 9.98, 4.96 for A = 0.1, 0.2, 0.4 and L = 1): the small-angle conversion is
// within 1% there.
TEST(HelixGeometryTest, RollingArcMatchesForwardKinematics) {
  for (double a : {0.1, 0.2, 0.4}) {
    const auto poses = JointPoses(HelixAngles({a, 0.0}, 16, 0.0), 1.0);
    const double fk = Circumradius(poses[0].translation(), poses[8].translation(), poses[15].translation());
    const double r = GeometryFromHelix({a, 0.0}, 1.0).radius_m;
    EXPECT_NEAR(fk, r, 0.01 * r) << "A = " << a;
  }
}

// Spec 2.4's plausibility check: A = 1.2, nu = 0.015 gives a pitch of about 1.6 L.
TEST(HelixGeometryTest, PoleClimbingPitch) {
  const auto g = GeometryFromHelix({1.2, 0.015}, 1.0);
  const double kappa = 0.6, tau = 2 * kPi * 0.015;
  EXPECT_NEAR(g.pitch_m, 2 * kPi * tau / (kappa * kappa + tau * tau), 1e-15);
  EXPECT_NEAR(g.pitch_m, 1.6, 0.01);
  EXPECT_NEAR(g.radius_m, kappa / (kappa * kappa + tau * tau), 1e-15);
}

TEST(HelixGeometryTest, StraightChains) {
  const auto straight = GeometryFromHelix({0.0, 0.0}, 1.0);
  EXPECT_EQ(straight.radius_m, 0.0);
  EXPECT_TRUE(std::isinf(straight.pitch_m));
  // A = 0, nu != 0: the straight chain twisting once per 1 / nu modules.
  const auto twist = GeometryFromHelix({0.0, 0.05}, 0.064);
  EXPECT_EQ(twist.radius_m, 0.0);
  EXPECT_NEAR(twist.pitch_m, 0.064 / 0.05, 1e-15);
  const auto back = HelixFromGeometry(twist, 0.064);
  EXPECT_EQ(back.amplitude_rad, 0.0);
  EXPECT_NEAR(back.spatial_frequency_cycles_per_module, 0.05, 1e-15);
  // An infinite pitch is the planar arc.
  const auto arc = HelixFromGeometry({0.5, std::numeric_limits<double>::infinity()}, 0.064);
  EXPECT_NEAR(arc.amplitude_rad, 2 * 0.064 / 0.5, 1e-15);
  EXPECT_EQ(arc.spatial_frequency_cycles_per_module, 0.0);
}

TEST(HelixGeometryTest, RoundTrips) {
  const double link = 0.0639;
  for (int ia = 1; ia <= 30; ++ia) {
    for (int inu = -20; inu <= 20; ++inu) {
      const double a = 0.05 * ia, nu = 0.025 * inu;
      const auto g = GeometryFromHelix({a, nu}, link);
      const auto s = HelixFromGeometry(g, link);
      EXPECT_NEAR(s.amplitude_rad, a, 1e-12);
      EXPECT_NEAR(s.spatial_frequency_cycles_per_module, nu, 1e-12);
      if (inu != 0) {
        EXPECT_EQ(std::signbit(g.pitch_m), std::signbit(nu));  // handedness follows nu
      }
    }
  }
  for (double r : {0.1, 0.2, 0.4}) {
    for (double p : {-0.3, -0.05, 0.02, 0.1, 0.4}) {
      const auto s = HelixFromGeometry({r, p}, link);
      const auto g = GeometryFromHelix(s, link);
      EXPECT_NEAR(g.radius_m, r, 1e-12 * r);
      EXPECT_NEAR(g.pitch_m, p, 1e-12 * std::abs(p));
    }
  }
}

// The helix the gait builds, by forward kinematics, measured by the estimators' centreline fit:
// radius and pitch match the conversion to a few percent at moderate amplitudes (the chain of
// alternating 1-DOF joints is only approximately the bellows helix; spec G9).
TEST(HelixGeometryTest, HelixMatchesForwardKinematics) {
  const double link = 0.0639;
  estimators::HelixCentrelineOptions o;
  o.module_count = 64;
  const estimators::HelixCentreline fit(o);
  for (const HelixShape shape : {HelixShape{0.3, 0.05}, HelixShape{0.5, 0.04}, HelixShape{0.6, 0.08}}) {
    const auto want = GeometryFromHelix(shape, link);
    const auto poses = JointPoses(HelixAngles(shape, 64, 0.1), link);
    estimators::HelixCentrelineEstimate est;
    ASSERT_EQ(fit.Compute(poses, nullptr, &est), estimators::ChainStatus::kOk);
    // The polyline of joints is 63 L long; the fraction of it along the axis is sin of the helix
    // angle, b / sqrt(r^2 + b^2), which gives b and the pitch 2 pi b from the fitted radius.
    const double s = std::abs((poses.back().translation() - poses.front().translation()).dot(est.axis)) / (63.0 * link);
    const double pitch = 2 * kPi * est.radius_m * s / std::sqrt(1 - s * s);
    EXPECT_NEAR(est.radius_m, want.radius_m, 0.05 * want.radius_m)
        << "A = " << shape.amplitude_rad << " nu = " << shape.spatial_frequency_cycles_per_module;
    EXPECT_NEAR(pitch, want.pitch_m, 0.05 * want.pitch_m)
        << "A = " << shape.amplitude_rad << " nu = " << shape.spatial_frequency_cycles_per_module;
  }
}

// Spec 2.5's conversions between the Ch. 3 and Ch. 5 forms, for N = 16 and convention (a):
// nu_3 = 0.015 -> nu_5 = 0.225; nu_5 = 1.75 -> 0.117 cycles per joint spacing; a 0.35 rad joint
// amplitude -> A_5 = 5.6 rad/SL.
TEST(HelixGeometryTest, PipeFormSpecExamples) {
  const PipeJoints joints;  // 16, endpoints, d_l = 1/16
  EXPECT_NEAR(PipeFromHelix({0.35, 0.015}, joints).spatial_frequency_cycles_per_SL, 0.225, 1e-15);
  EXPECT_NEAR(PipeFromHelix({0.35, 0.015}, joints).amplitude_rad_per_SL, 5.6, 1e-14);
  EXPECT_NEAR(HelixFromPipe({5.6, 1.75}, joints).spatial_frequency_cycles_per_module, 1.75 / 15, 1e-15);
  EXPECT_NEAR(HelixFromPipe({5.6, 1.75}, joints).amplitude_rad, 0.35, 1e-15);
  EXPECT_EQ(PipePhaseOffset_cycles({0.35, 0.015}, joints), 0.015);
}

// The converted pipe gait, with its phase offset, gives the helix gait's joint angles exactly,
// for both discretizations and an explicit joint length.
TEST(HelixGeometryTest, PipeFormGivesTheSameJointAngles) {
  for (const auto disc : {common::PipeDiscretization::kEndpoints, common::PipeDiscretization::kMidpoints}) {
    for (double joint_length : {0.0, 0.07}) {
      const PipeJoints joints{16, disc, joint_length};
      const HelixShape helix{0.8, 0.05};
      const double gamma3 = 0.3;
      const auto want = HelixAngles(helix, 16, gamma3);
      const PipeHelixShape pipe = PipeFromHelix(helix, joints);
      common::GaitFunctionOptions o;
      o.model = common::GaitModel::kPipeCrawl;
      o.discretization = disc;
      o.joint_length_SL = joint_length;
      const common::GaitFunction g(o);
      std::vector<double> got(16);
      const double a[3] = {gamma3 + PipePhaseOffset_cycles(helix, joints), pipe.amplitude_rad_per_SL,
                           pipe.spatial_frequency_cycles_per_SL};
      g.Evaluate(a, got);
      for (std::size_t i = 0; i < 16; ++i) EXPECT_NEAR(got[i], want[i], 1e-12) << i;
      const HelixShape back = HelixFromPipe(pipe, joints);
      EXPECT_NEAR(back.amplitude_rad, helix.amplitude_rad, 1e-15);
      EXPECT_NEAR(back.spatial_frequency_cycles_per_module, helix.spatial_frequency_cycles_per_module, 1e-15);
    }
  }
  EXPECT_NE(Message([] { PipeFromHelix({0.3, 0.1}, PipeJoints{1}); }).find("PipeJoints::joint_count = 1"),
            std::string::npos);
  EXPECT_NE(Message([] { HelixFromPipe({std::nan(""), 1.0}, PipeJoints{}); }).find("amplitude_rad_per_SL = nan"),
            std::string::npos);
}

TEST(HelixGeometryTest, ErrorsNameTheParameter) {
  EXPECT_NE(Message([] { GeometryFromHelix({2.0, 0.0}, 1.0); }).find("amplitude_rad = 2"), std::string::npos);
  EXPECT_NE(Message([] { GeometryFromHelix({0.5, 0.6}, 1.0); }).find("spatial_frequency_cycles_per_module = 0.6"),
            std::string::npos);
  EXPECT_NE(Message([] { GeometryFromHelix({0.5, 0.1}, 0.0); }).find("link_length_m = 0"), std::string::npos);
  EXPECT_NE(Message([] { HelixFromGeometry({-1.0, 0.1}, 1.0); }).find("radius_m = -1"), std::string::npos);
  EXPECT_NE(Message([] { HelixFromGeometry({0.0, 0.0}, 1.0); }).find("radius_m = 0"), std::string::npos);
  EXPECT_NE(Message([] { HelixFromGeometry({0.1, std::nan("")}, 1.0); }).find("pitch_m = nan"), std::string::npos);
  // A helix tighter than the joints can bend: amplitude past the joint range.
  EXPECT_NE(Message([] { HelixFromGeometry({0.2, 0.0}, 1.0); }).find("amplitude_rad <= pi/2"), std::string::npos);
  EXPECT_NE(Message([] { HelixFromGeometry({0.1, -0.1}, -1.0); }).find("valid range (0, inf) m"), std::string::npos);
}

}  // namespace
}  // namespace snake::gaits
