#include "snake/vcan_sim/world.h"

#include "snake/vcan_sim/kinematics.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Vector3d Ypr(const Eigen::Matrix3d& R) { return R.eulerAngles(2, 1, 0); }

TEST(WorldTest, FixedWorldHoldsItsTilt) {
  const FixedWorld w(0.3, -0.2, 1.0, Eigen::Vector3d(1, 2, 3));
  const Eigen::Isometry3d a = w.BodyPose(0), b = w.BodyPose(100);
  EXPECT_TRUE(a.isApprox(b));
  EXPECT_TRUE(a.linear().isApprox(EulerZyx(1.0, -0.2, 0.3)));
  EXPECT_TRUE(a.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
}

// Constant rates after a smoothstep blend: the yaw rate settles at the segment's value, the
// yaw angle is the exact integral (blend_s / 2 lost to the ramp), and the motion holds after
// the last segment.
TEST(WorldTest, PrescribedRatesIntegrateExactly) {
  PrescribedMotion m;
  m.blend_s = 0.2;
  MotionSegment turn;
  turn.duration_s = 5;
  turn.yaw_rate_rad_s = 0.3;
  turn.velocity_m_s = Eigen::Vector3d(0.1, 0, 0);
  m.segments.push_back(turn);
  const PrescribedWorld w(m);
  const double h = 1e-4;
  const double yaw_rate = (Ypr(w.BodyPose(3 + h).linear())(0) - Ypr(w.BodyPose(3 - h).linear())(0)) / (2 * h);
  EXPECT_NEAR(yaw_rate, 0.3, 1e-6);
  EXPECT_NEAR(Ypr(w.BodyPose(3).linear())(0), 0.3 * (3 - 0.1), 1e-9);
  EXPECT_NEAR(w.BodyPose(3).translation().x(), 0.1 * (3 - 0.1), 1e-9);
  // After the segment the rates blend back to 0: the pose holds.
  const Eigen::Isometry3d later = w.BodyPose(20), much_later = w.BodyPose(30);
  EXPECT_TRUE(later.isApprox(much_later));
  // Continuity at the blend start: no step in the angle.
  EXPECT_NEAR(Ypr(w.BodyPose(1e-6).linear())(0), 0.0, 1e-9);
}

TEST(WorldTest, PrescribedOscillations) {
  PrescribedMotion m;
  m.roll_amplitude_rad = 10 * kPi / 180;
  m.roll_frequency_Hz = 0.2;
  const PrescribedWorld w(m);
  const Eigen::Matrix3d R = w.BodyPose(1.25).linear();  // a quarter period: the roll peak
  EXPECT_NEAR(std::atan2(R(2, 1), R(2, 2)), 10 * kPi / 180, 1e-9);
}

TEST(WorldTest, PoleContactAmplitude) {
  // 2 L / (r + r_module): a 10 cm pole (r = 5 cm) and the SEA Snake's 6.39 cm modules.
  EXPECT_NEAR(EnvironmentConstraint::PoleContactAmplitude(0.05, 0.0639, 0.0255), 2 * 0.0639 / 0.0755, 1e-12);
}

TEST(WorldTest, ConstraintPushesBackOnlyBeyondContact) {
  EnvironmentConstraint c;
  c.schedule = {{0.0, 1.1}, {10.0, 1.5}};  // the Fig. 3.5 diameter change
  c.stiffness_Nm_rad = 50;
  c.damping_Nms_rad = 0;
  const ConstrainedWorld w(std::make_unique<FixedWorld>(), c);
  std::vector<double> angle = {1.0, 0.0, 0.0};  // pair (0,1): |(1,0)| = 1 < 1.1
  std::vector<double> rate(3, 0.0), tau(3, 0.0);
  w.JointTorques(5, {angle, rate}, tau);
  for (double t : tau) EXPECT_EQ(t, 0.0);
  angle = {1.2, 0.5, 0.0};  // |(1.2, 0.5)| = 1.3: 0.2 inside the wall
  w.JointTorques(5, {angle, rate}, tau);
  EXPECT_NEAR(tau[0], -0.5 * 50 * 0.2 * 1.2 / 1.3, 1e-12);
  EXPECT_NEAR(tau[1], -0.5 * 50 * 0.2 * 0.5 / 1.3, 1e-9);  // pair (1,2) has |0.5| < 1.1
  EXPECT_EQ(tau[2], 0.0);
  w.JointTorques(11, {angle, rate}, tau);  // after the step to 1.5 the wall is out of reach
  for (double t : tau) EXPECT_EQ(t, 0.0);
  EXPECT_DOUBLE_EQ(w.ContactAmplitude(9.99), 1.1);
  EXPECT_DOUBLE_EQ(w.ContactAmplitude(10.0), 1.5);
}

// The hold pulls each held joint back to where it was when the hold began, with its spring and
// damper, only inside its window; a later hold grabs the chain where it is then.
TEST(WorldTest, HoldPullsBackToTheHeldAnglesInsideItsWindow) {
  HoldOptions h;
  h.start_s = 1;
  h.duration_s = 2;
  h.stiffness_Nm_rad = 100;
  h.damping_Nms_rad = 2;
  const HeldWorld w(std::make_unique<FixedWorld>(), h);
  std::vector<double> angle = {0.3, -0.2}, rate = {0.5, 0.0}, tau(2, 0.0);
  w.JointTorques(0.5, {angle, rate}, tau);
  EXPECT_EQ(tau[0], 0.0);
  EXPECT_EQ(tau[1], 0.0);
  EXPECT_FALSE(w.Holding(0.5));
  w.JointTorques(1.0, {angle, rate}, tau);  // grabbed at (0.3, -0.2): only the damper acts
  EXPECT_NEAR(tau[0], -2 * 0.5, 1e-12);
  EXPECT_NEAR(tau[1], 0.0, 1e-12);
  angle = {0.35, -0.1};
  std::fill(tau.begin(), tau.end(), 0.0);
  w.JointTorques(2.0, {angle, rate}, tau);
  EXPECT_NEAR(tau[0], -100 * 0.05 - 2 * 0.5, 1e-9);
  EXPECT_NEAR(tau[1], -100 * 0.1, 1e-9);
  std::fill(tau.begin(), tau.end(), 0.0);
  w.JointTorques(3.0, {angle, rate}, tau);  // the window is [1, 3)
  EXPECT_EQ(tau[0], 0.0);
  EXPECT_FALSE(w.Holding(3.0));
}

TEST(WorldTest, HoldOfChosenJointsAndBadOptions) {
  HoldOptions h;
  h.joints = {1};
  const HeldWorld w(std::make_unique<FixedWorld>(), h);
  std::vector<double> angle = {0.0, 0.0, 0.0}, rate(3, 0.0), tau(3, 0.0);
  w.JointTorques(0.0, {angle, rate}, tau);
  angle = {0.1, 0.1, 0.1};
  w.JointTorques(0.1, {angle, rate}, tau);
  EXPECT_EQ(tau[0], 0.0);
  EXPECT_NEAR(tau[1], -h.stiffness_Nm_rad * 0.1, 1e-12);
  EXPECT_EQ(tau[2], 0.0);

  auto bad = [](HoldOptions o, const char* name) {
    try {
      HeldWorld hw(std::make_unique<FixedWorld>(), o);
      ADD_FAILURE() << name << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  };
  HoldOptions o;
  o.duration_s = 0;
  bad(o, "duration_s");
  o = {};
  o.start_s = -1;
  bad(o, "start_s");
  o = {};
  o.stiffness_Nm_rad = -1;
  bad(o, "stiffness_Nm_rad");
  o = {};
  o.damping_Nms_rad = std::nan("");
  bad(o, "damping_Nms_rad");
  o = {};
  o.joints = {-1};
  bad(o, "joints");
  o = {};
  o.joints = {5};
  const HeldWorld beyond(std::make_unique<FixedWorld>(), o);
  EXPECT_THROW(beyond.JointTorques(0.0, {angle, rate}, tau), std::invalid_argument);
}

// The junction opens the pipe's wall toward its branch only, inside its window. Poses from
// vcan_sim's forward kinematics, turned so the backbone is level (the head's +z, toward the
// tail, along world -x): pair (0, 1) of {1.2, 0.5, 0, 0, 0} is 1.3 rad, 0.2 beyond the 1.1 wall.
TEST(WorldTest, JunctionOpensTheWallTowardItsBranchOnly) {
  const std::vector<double> angle = {1.2, 0.5, 0.0, 0.0, 0.0};
  std::vector<Eigen::Isometry3d> poses(angle.size());
  ForwardKinematics(ChainGeometry{}, angle, poses);
  Eigen::Matrix3d level;
  level.col(0) = Eigen::Vector3d::UnitY();
  level.col(1) = -Eigen::Vector3d::UnitZ();
  level.col(2) = -Eigen::Vector3d::UnitX();
  for (auto& p : poses) p = Eigen::Isometry3d(level) * p;
  const double direction = BendWorldAngle_rad(poses[0].linear(), poses[2].linear());
  EnvironmentConstraint pipe;
  pipe.kind = "pipe";
  pipe.schedule = {{0.0, 1.1}};
  pipe.stiffness_Nm_rad = 50;
  pipe.damping_Nms_rad = 0;
  JunctionOptions o;
  o.start_s = 1;
  o.start_location_SL = 0.5;
  o.travel_SL_per_s = 0.1;
  o.window_SL = 10;  // the whole body
  o.branch_amplitude_rad = 1.5;
  std::vector<double> rate(angle.size(), 0.0), tau(angle.size(), 0.0);
  const double wall_push0 = -0.5 * 50 * 0.2 * 1.2 / 1.3, wall_push1 = -0.5 * 50 * 0.2 * 0.5 / 1.3;
  {
    o.branch_angle_rad = direction;  // the bend points into the branch: no push
    const JunctionWorld w(std::make_unique<FixedWorld>(), pipe, o);
    EXPECT_TRUE(w.PairOpen(2, 0, poses));
    w.JointTorques(2, {angle, rate, poses}, tau);
    for (double t : tau) EXPECT_EQ(t, 0.0);
    // Before the junction's start, and with the junction elsewhere on the body: the wall.
    w.JointTorques(0.5, {angle, rate, poses}, tau);
    EXPECT_NEAR(tau[0], wall_push0, 1e-12);
    EXPECT_NEAR(tau[1], wall_push1, 1e-9);
    EXPECT_TRUE(std::isnan(w.Location_SL(0.5)));
    EXPECT_NEAR(w.Location_SL(3), 0.5 + 0.2, 1e-12);
    JunctionOptions far = o;
    far.window_SL = 0.2;
    far.start_location_SL = 5;
    const JunctionWorld elsewhere(std::make_unique<FixedWorld>(), pipe, far);
    elsewhere.JointTorques(2, {angle, rate, poses}, tau);
    EXPECT_NEAR(tau[0], wall_push0, 1e-12);
    // Without the module poses it cannot tell where the bend points: an error, not the wall.
    EXPECT_THROW(w.JointTorques(2, {angle, rate}, tau), std::invalid_argument);
  }
  {
    o.branch_angle_rad = direction + kPi;  // the bend points away from the branch: the wall
    const JunctionWorld w(std::make_unique<FixedWorld>(), pipe, o);
    EXPECT_FALSE(w.PairOpen(2, 0, poses));
    w.JointTorques(2, {angle, rate, poses}, tau);
    EXPECT_NEAR(tau[0], wall_push0, 1e-12);
    EXPECT_NEAR(tau[1], wall_push1, 1e-9);
    EXPECT_EQ(tau[2], 0.0);
  }
  auto error = [&](auto mutate) {
    JunctionOptions bad = o;
    mutate(&bad);
    try {
      JunctionWorld w(std::make_unique<FixedWorld>(), pipe, bad);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(error([](JunctionOptions* b) { b->window_SL = 0; }).find("window_SL"), std::string::npos);
  EXPECT_NE(error([](JunctionOptions* b) { b->half_width_rad = 4; }).find("half_width_rad"), std::string::npos);
  EXPECT_NE(error([](JunctionOptions* b) { b->branch_amplitude_rad = 1.0; }).find("branch_amplitude_rad = 1"),
            std::string::npos);
  EXPECT_NE(error([](JunctionOptions* b) { b->start_s = -1; }).find("start_s"), std::string::npos);
}

// The bend direction's convention (the pipe navigator's): travelling head-ward along world +x,
// a turn toward +y is left (0), toward -z down (pi/2), toward -y right (pi), +z up (-pi/2).
TEST(WorldTest, BendWorldAngleConvention) {
  Eigen::Matrix3d tail;  // +z (toward the tail) along world -x
  tail.col(0) = Eigen::Vector3d::UnitY();
  tail.col(1) = -Eigen::Vector3d::UnitZ();
  tail.col(2) = -Eigen::Vector3d::UnitX();
  const struct {
    Eigen::Vector3d toward;
    double angle;
  } cases[] = {{Eigen::Vector3d::UnitY(), 0.0}, {-Eigen::Vector3d::UnitZ(), kPi / 2}, {-Eigen::Vector3d::UnitY(), kPi},
               {Eigen::Vector3d::UnitZ(), -kPi / 2}};
  for (const auto& c : cases) {
    // The head side turned by 0.5 rad toward c.toward: its forward axis (-z) tilts that way.
    const Eigen::Vector3d axis = Eigen::Vector3d::UnitX().cross(c.toward).normalized();
    const Eigen::Matrix3d head = Eigen::AngleAxisd(0.5, axis).toRotationMatrix() * tail;
    EXPECT_NEAR(std::remainder(BendWorldAngle_rad(head, tail) - c.angle, 2 * kPi), 0.0, 1e-12) << c.angle;
  }
}

}  // namespace
}  // namespace snake::vcan_sim
