// The pipe-navigation controller: the gait spec's cases P1-P5 (thesis_gaits_compliance.md
// section 7), the exact laws (C1), the junction state machine, bad input and options, and no
// allocation in the cycle. P2's sign convention is checked on vcan_sim's forward kinematics, an
// implementation of the chain written apart from the gait function.
#include "snake/gaits/pipe_navigation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "pipe_chain.h"
#include "snake/common/gait_function.h"
#include "snake/estimators/gait_parameter_ekf.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/kinematics.h"

namespace snake::gaits {
namespace {

using common::kAmplitude;
using common::kBendAmplitude_rad_per_SL;
using common::kBendDirection_rad;
using common::kBendLocation_SL;
using common::kBendWidth_SL;
using common::kGamma_cycles;
using common::kNu;
using testing::WrapAngle;

constexpr double kPi = std::numbers::pi;
constexpr double kDt = 0.05;  // 20 Hz (thesis 3.1.2)
constexpr double kInf = std::numeric_limits<double>::infinity();

PipeNavigatorOptions Unlimited(int joints = 16) {
  PipeNavigatorOptions o;
  o.gait.joint_count = joints;
  o.gait.max_joint_velocity_rad_s = kInf;
  return o;
}

// An estimate: Table 5.1's nominal shape with a bend at mu.
PipeVector Estimate(double mu = 0.3, double bend_amplitude = 8.0) {
  return {1.2, 5.6, 1.75, bend_amplitude, 0.4, mu, 0.1};
}

// Ticks until the navigator is in `state` (at most `max_ticks`).
void RunTo(PipeNavigator& nav, JunctionState state, const PipeVector& est, double roll, std::vector<double>& q,
           int max_ticks = 100) {
  for (int k = 0; k < max_ticks && nav.state() != state; ++k) nav.Update(est, roll, kDt, q);
  ASSERT_EQ(nav.state(), state);
}

TEST(PipeNavigationTest, P1DefaultsAreTables51And52) {
  const PipeNavigatorOptions o;
  const auto& c = o.control;
  EXPECT_EQ(c[kGamma_cycles].mode, ParameterMode::kManual);
  EXPECT_GT(c[kGamma_cycles].manual_rate_per_s, 0.0);  // gamma = omega t, omega not reported
  EXPECT_EQ(c[kAmplitude].mode, ParameterMode::kCompliant);
  EXPECT_EQ(c[kAmplitude].rho, 1.5);
  EXPECT_EQ(c[kNu].mode, ParameterMode::kManual);
  EXPECT_EQ(c[kNu].manual_rate_per_s, 0.0);
  EXPECT_EQ(o.initial_command[kNu], 1.75);
  EXPECT_EQ(c[kBendAmplitude_rad_per_SL].mode, ParameterMode::kCompliant);
  EXPECT_EQ(c[kBendAmplitude_rad_per_SL].rho, 2.0);
  EXPECT_EQ(c[kBendDirection_rad].mode, ParameterMode::kAutomatic);
  EXPECT_EQ(c[kBendLocation_SL].mode, ParameterMode::kCompliant);
  EXPECT_EQ(c[kBendLocation_SL].rho, 0.05);
  EXPECT_EQ(c[kBendWidth_SL].mode, ParameterMode::kManual);
  EXPECT_EQ(c[kBendWidth_SL].manual_rate_per_s, 0.0);
  EXPECT_EQ(o.initial_command[kBendWidth_SL], 0.1);
  EXPECT_EQ(o.bend_off_sigmas, 5.0);

  // Table 5.2 and R, lambda of the EKF the caller runs (7 parameters, 16 joints).
  estimators::GaitParameterEkfOptions e;
  EXPECT_EQ(e.gait.model, common::GaitModel::kPipeCrawlBend);
  EXPECT_EQ(e.gait.joint_count, 16);
  EXPECT_EQ(e.joint_variance_rad2, 1e-4);
  EXPECT_EQ(e.mixing_lambda, 0.5);
  const estimators::GaitParameterEkf ekf(e);
  const double psi[7] = {1e-3, 1e-2, 1e-4, 1e-2, 1e-5, 1e-3, 1e-4};
  ASSERT_EQ(ekf.parameter_count(), 7);
  for (int i = 0; i < 7; ++i) EXPECT_EQ(ekf.Psi(i), psi[i]) << i;
}

// C1: every compliant command is the estimate plus rho exactly; manual ones ignore the estimate.
TEST(PipeNavigationTest, LawsAreExact) {
  PipeNavigator nav(Unlimited());
  std::vector<double> q(16);
  ASSERT_EQ(nav.RequestTurn(BendDirection::kLeft), TurnRequestStatus::kAccepted);
  PipeVector est = Estimate();
  RunTo(nav, JunctionState::kPassing, est, 0.0, q);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.2);
  double gamma = nav.command()[kGamma_cycles];
  const double omega = nav.options().control[kGamma_cycles].manual_rate_per_s;
  for (int k = 0; k < 20; ++k) {
    for (double& v : est) v += noise(rng);
    est[kBendLocation_SL] = 0.3 + 0.01 * k;
    est[kBendWidth_SL] = 0.1 + 0.01 * noise(rng);
    nav.Update(est, 0.1 * k, kDt, q);
    ASSERT_EQ(nav.state(), JunctionState::kPassing);
    const PipeVector& c = nav.command();
    EXPECT_EQ(c[kAmplitude], est[kAmplitude] + 1.5);
    EXPECT_EQ(c[kBendAmplitude_rad_per_SL], est[kBendAmplitude_rad_per_SL] + 2.0);
    EXPECT_EQ(c[kBendLocation_SL], est[kBendLocation_SL] + 0.05);
    EXPECT_EQ(c[kNu], 1.75);
    EXPECT_EQ(c[kBendWidth_SL], 0.1);
    gamma += omega * kDt;
    EXPECT_DOUBLE_EQ(c[kGamma_cycles], gamma);
    EXPECT_DOUBLE_EQ(c[kBendDirection_rad], WrapAngle(-0.1 * k));
    // The rates the EKF mixes with are the commands' differences.
    EXPECT_NEAR(nav.command_rates_per_s()[kGamma_cycles], omega, 1e-9);
  }
}

// P2 on vcan_sim's chain: the bend the navigator commands, placed in the world by the head's
// orientation, points where it was asked to for any roll.
TEST(PipeNavigationTest, P2BendDirectionFromRollOnForwardKinematics) {
  PipeNavigatorOptions o = Unlimited();
  o.initial_command[kAmplitude] = 0.0;  // only the bend: its plane is then the whole shape's
  o.control[kAmplitude] = {ParameterMode::kManual, 0.0, 0.0};
  o.initial_bend_location_SL = 0.5;
  const vcan_sim::ChainGeometry geometry;
  const common::GaitFunction pipe_bend(common::GaitFunctionOptions{});
  for (BendDirection d : {BendDirection::kLeft, BendDirection::kRight, BendDirection::kUp, BendDirection::kDown}) {
    for (double roll : {0.0, kPi / 2, -kPi / 2, 0.65, 2.9}) {
      PipeNavigator nav(o);
      std::vector<double> q(16), chain(16);
      ASSERT_EQ(nav.RequestTurn(d), TurnRequestStatus::kAccepted);
      nav.Update(Estimate(), roll, kDt, q);
      ASSERT_EQ(nav.state(), JunctionState::kBendInitialising);
      const double phi = nav.command()[kBendDirection_rad];
      EXPECT_NEAR(WrapAngle(phi - (WorldAngle_rad(d) - roll)), 0.0, 1e-12);

      testing::ToChain(q, chain);
      std::vector<Eigen::Isometry3d> poses(16);
      vcan_sim::ForwardKinematics(geometry, chain, poses);
      // The head rolled by `roll` about its backbone; the bend between joints 4 and 11.
      const Eigen::Matrix3d world_from_head =
          testing::LevelHead() * Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      ASSERT_NEAR(WrapAngle(HeadRoll_rad(world_from_head) - roll), 0.0, 1e-12);
      const Eigen::Matrix3d head_inv = poses[0].linear().transpose();
      const Eigen::Matrix3d head_side = world_from_head * head_inv * poses[4].linear();
      const Eigen::Matrix3d tail_side = world_from_head * head_inv * poses[12].linear();
      const double measured = testing::BendWorldAngle_rad(head_side, tail_side);
      // 2 deg: the lateral and dorsal halves of the bend are rotations about alternating axes,
      // which do not commute; the bend turns the body by ~0.9 rad, so their order tilts it
      // slightly (measured < 1 deg).
      EXPECT_NEAR(WrapAngle(measured - WorldAngle_rad(d)), 0.0, 2 * kPi / 180)
          << ToString(d) << " roll " << roll << " phi " << phi;
      EXPECT_GT(testing::BendAngle_rad(head_side, tail_side), 0.5);
    }
  }
}

// P2's numbers: left at roll 0 is phi = 0 (lateral, positive), right is pi, and rolling by +90
// deg moves the left bend into the dorsal joints.
TEST(PipeNavigationTest, P2PhiAndBendTerms) {
  PipeNavigatorOptions o = Unlimited();
  o.initial_command[kAmplitude] = 0.0;
  o.control[kAmplitude] = {ParameterMode::kManual, 0.0, 0.0};
  o.initial_bend_location_SL = 0.5;
  const common::GaitFunction f(common::GaitFunctionOptions{});
  const auto run = [&](BendDirection d, double roll, std::vector<double>& q) {
    PipeNavigator nav(o);
    nav.RequestTurn(d);
    nav.Update(Estimate(), roll, kDt, q);
    return nav.command()[kBendDirection_rad];
  };
  std::vector<double> q(16);
  EXPECT_EQ(run(BendDirection::kLeft, 0.0, q), 0.0);
  for (int i = 0; i < 16; ++i) {
    const double bend = f.JointLength_SL(i) * 8.0 * common::UnitGaussian(f.NormalizedPosition_SL(i), 0.5, 0.1);
    EXPECT_NEAR(q[static_cast<std::size_t>(i)], f.IsLateral(i) ? bend : 0.0, 1e-12) << i;
  }
  EXPECT_NEAR(std::abs(run(BendDirection::kRight, 0.0, q)), kPi, 1e-12);
  EXPECT_NEAR(run(BendDirection::kLeft, kPi / 2, q), -kPi / 2, 1e-12);
  for (int i = 0; i < 16; ++i) {
    const double bend = f.JointLength_SL(i) * 8.0 * common::UnitGaussian(f.NormalizedPosition_SL(i), 0.5, 0.1);
    // -sin(-pi/2) A_kappa g = +d A_kappa g on the dorsal joints; cos(-pi/2) ~ 6e-17 laterally.
    EXPECT_NEAR(q[static_cast<std::size_t>(i)], f.IsLateral(i) ? 0.0 : bend, 1e-12) << i;
  }
}

// P3: the roll swept through +-pi: joint commands continuous, phi's rate never spikes.
TEST(PipeNavigationTest, P3PhiUnwrappedThroughPi) {
  PipeNavigatorOptions o = Unlimited();
  o.control[kGamma_cycles].manual_rate_per_s = 0.0;  // only phi moves
  o.initialise_time_s = 0.0;
  PipeNavigator nav(o);
  std::vector<double> q(16), prev(16);
  nav.RequestTurn(BendDirection::kDown);
  const PipeVector est = Estimate(0.5);
  double roll = 2.5;
  nav.Update(est, roll, kDt, q);
  nav.Update(est, roll, kDt, q);
  ASSERT_EQ(nav.state(), JunctionState::kPassing);
  const double roll_rate = 2.0;  // rad/s: 0.1 rad per tick, through +-pi several times
  const common::GaitFunction f(common::GaitFunctionOptions{});
  double max_d = 0;
  for (int i = 0; i < 16; ++i) max_d = std::max(max_d, f.JointLength_SL(i));
  prev = q;
  int wraps = 0;
  double last_phi = nav.command()[kBendDirection_rad];
  for (int k = 0; k < 200; ++k) {
    roll = WrapAngle(roll + roll_rate * kDt);
    nav.Update(est, roll, kDt, q);
    const double phi = nav.command()[kBendDirection_rad];
    if (std::abs(phi - last_phi) > kPi) ++wraps;
    last_phi = phi;
    EXPECT_LE(std::abs(nav.command_rates_per_s()[kBendDirection_rad]), roll_rate + 1e-9) << k;
    // A_kappa = 8 + 2 commanded; the bend term's step is at most d_l A_kappa |dphi|.
    for (std::size_t i = 0; i < 16; ++i) {
      EXPECT_LE(std::abs(q[i] - prev[i]), max_d * 10.0 * roll_rate * kDt + 1e-9) << k << " joint " << i;
    }
    prev = q;
  }
  EXPECT_GE(wraps, 3);  // the sweep (20 rad) did cross +-pi
}

// P4: mu is never clamped; a lagging plant with the real EKF passes the bend tail-ward, the
// command leading the estimate by rho3 on every tick, and the bend switches off in finite time.
TEST(PipeNavigationTest, P4MuPassesTailwardAndSwitchesOff) {
  {
    PipeNavigator nav(Unlimited());
    std::vector<double> q(16);
    nav.RequestTurn(BendDirection::kUp);
    for (double mu : {-0.3, 1.4}) {
      RunTo(nav, JunctionState::kPassing, Estimate(mu), 0.0, q);
      nav.Update(Estimate(mu), 0.0, kDt, q);
      EXPECT_EQ(nav.command()[kBendLocation_SL], mu + 0.05);
      for (double v : q) EXPECT_TRUE(std::isfinite(v));
    }
  }
  // The plant: the actual parameters follow the commands through a first-order lag T = 0.25 s
  // (gait spec C2's model), the joints are the gait of the actual parameters plus N(0, 0.01^2).
  PipeNavigatorOptions o;
  o.control[kAmplitude] = {ParameterMode::kManual, 0.0, 0.0};    // no wall here to hold A
  o.control[kBendAmplitude_rad_per_SL] = {ParameterMode::kManual, 0.0, 0.0};  // nor A_kappa
  PipeNavigator nav(o);
  estimators::GaitParameterEkf ekf{estimators::GaitParameterEkfOptions{}};
  const common::GaitFunction truth(common::GaitFunctionOptions{});
  PipeVector actual = nav.command();
  ekf.Reset(0.0, actual, std::vector<double>(7, 0.0));
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<double> q(16), z(16);
  const double k_lag = 1 - std::exp(-kDt / 0.25);
  double t = 0, t_off = -1, last_mu_second = -kInf;
  int passing_ticks = 0;
  nav.Update(ekf.params(), 0.0, kDt, q);
  ASSERT_EQ(nav.RequestTurn(BendDirection::kRight), TurnRequestStatus::kAccepted);
  for (int k = 0; k < 1200 && t_off < 0; ++k) {
    t += kDt;
    for (std::size_t i = 0; i < 7; ++i) actual[i] += k_lag * (nav.command()[i] - actual[i]);
    if (nav.telemetry().reseed_bend_estimate) actual[kBendLocation_SL] = nav.command()[kBendLocation_SL];
    truth.Evaluate(actual, z);
    for (double& v : z) v += noise(rng);
    ASSERT_TRUE(estimators::Accepted(ekf.Update({t, z, {}}, {{}, nav.command_rates_per_s()})));
    const JunctionState before = nav.state();
    nav.Update(ekf.params(), 0.0, kDt, q);
    if (nav.telemetry().reseed_bend_estimate) {
      std::vector<double> p(ekf.params().begin(), ekf.params().end()), r(ekf.rates_per_s().begin(), ekf.rates_per_s().end());
      nav.SeedBend(p, r);
      ekf.Reset(t, p, r);
    }
    if (nav.state() == JunctionState::kPassing) {
      ++passing_ticks;
      EXPECT_EQ(nav.command()[kBendLocation_SL], ekf.params()[kBendLocation_SL] + 0.05);
      // Monotonic apart from noise: compared once a second, mu must have grown.
      if (passing_ticks % 20 == 0) {
        EXPECT_GT(ekf.params()[kBendLocation_SL], last_mu_second) << "t = " << t;
        last_mu_second = ekf.params()[kBendLocation_SL];
      }
    }
    if (before == JunctionState::kPassing && nav.state() == JunctionState::kStraight) t_off = t;
  }
  // rho3 / T = 0.2 SL/s: from 0 to 1.5 SL in ~7.5 s (less where the EKF's mu leads).
  ASSERT_GT(t_off, 0) << "the bend never switched off";
  std::printf("P4: bend off %.2f s after the request, mu^ %.3f SL\n", t_off, ekf.params()[kBendLocation_SL]);
  EXPECT_LT(t_off, 15.0);
  EXPECT_GT(t_off, 3.0);
  EXPECT_EQ(nav.telemetry().turns_completed, 1u);
  EXPECT_GT(ekf.params()[kBendLocation_SL], 1.5);
}

// P5: with phi = 0 and mu on a dorsal joint, the taper zeroes that joint's helix term and the
// bend term is cos(phi)-only: the joint's angle is 0.
TEST(PipeNavigationTest, P5PlanarBendAtTheCentre) {
  PipeNavigatorOptions o = Unlimited();
  const common::GaitFunction f(common::GaitFunctionOptions{});
  for (int joint : {1, 5, 9}) {
    ASSERT_FALSE(f.IsLateral(joint));
    o.initial_bend_location_SL = f.NormalizedPosition_SL(joint);
    PipeNavigator nav(o);
    std::vector<double> q(16);
    nav.RequestTurn(BendDirection::kLeft);
    nav.Update(Estimate(), 0.0, kDt, q);
    ASSERT_EQ(nav.command()[kBendDirection_rad], 0.0);
    EXPECT_NEAR(q[static_cast<std::size_t>(joint)], 0.0, 1e-15) << joint;
    // The lateral neighbours carry the bend.
    EXPECT_GT(q[static_cast<std::size_t>(joint + 1)], 0.2 * f.JointLength_SL(joint) * 8.0);
  }
}

TEST(PipeNavigationTest, JunctionStateMachine) {
  PipeNavigatorOptions o = Unlimited();
  o.initialise_time_s = 0.5;
  PipeNavigator nav(o);
  std::vector<double> q(16);
  EXPECT_EQ(ToString(nav.state()), "straight");
  EXPECT_EQ(nav.CancelTurn(), TurnRequestStatus::kNothingToCancel);

  // Straight: eq. 5.1 exactly, the bend parked.
  nav.Update(Estimate(), 0.0, kDt, q);
  const common::GaitFunction base({.model = common::GaitModel::kPipeCrawl});
  std::vector<double> expect(16);
  base.Evaluate(std::span<const double>(nav.command()).first(3), expect);
  for (std::size_t i = 0; i < 16; ++i) EXPECT_EQ(q[i], expect[i]);
  EXPECT_EQ(nav.command()[kBendAmplitude_rad_per_SL], 0.0);
  EXPECT_EQ(nav.command()[kBendLocation_SL], -1.0);
  EXPECT_FALSE(nav.telemetry().bending_mode_on);

  EXPECT_EQ(nav.RequestTurn(BendDirection::kDown), TurnRequestStatus::kAccepted);
  EXPECT_EQ(nav.RequestTurn(BendDirection::kUp), TurnRequestStatus::kBusy);
  EXPECT_TRUE(nav.telemetry().turn_pending);
  EXPECT_EQ(nav.telemetry().requested_direction, BendDirection::kDown);
  EXPECT_EQ(nav.state(), JunctionState::kStraight);  // applied on the next tick

  nav.Update(Estimate(), 0.0, kDt, q);
  const auto& t = nav.telemetry();
  EXPECT_EQ(t.state, JunctionState::kBendInitialising);
  EXPECT_EQ(ToString(t.state), "bend_initialising");
  EXPECT_EQ(t.transition_count, 1u);
  EXPECT_TRUE(t.reseed_bend_estimate);
  EXPECT_TRUE(t.bending_mode_on);
  EXPECT_FALSE(t.turn_pending);
  EXPECT_DOUBLE_EQ(t.time_in_state_s, kDt);
  EXPECT_EQ(nav.command()[kBendLocation_SL], 0.0);
  EXPECT_EQ(nav.command()[kBendAmplitude_rad_per_SL], 8.0);
  // The jump of the bend's entries has no rate.
  EXPECT_EQ(nav.command_rates_per_s()[kBendLocation_SL], 0.0);
  EXPECT_EQ(nav.command_rates_per_s()[kBendAmplitude_rad_per_SL], 0.0);
  EXPECT_EQ(nav.RequestTurn(BendDirection::kUp), TurnRequestStatus::kBusy);
  std::vector<double> seed_p(7, 9.0), seed_r(7, 9.0);
  nav.SeedBend(seed_p, seed_r);
  EXPECT_EQ(seed_p[kBendLocation_SL], 0.0);
  EXPECT_EQ(seed_p[kBendAmplitude_rad_per_SL], 8.0);
  EXPECT_EQ(seed_p[kBendDirection_rad], nav.command()[kBendDirection_rad]);
  EXPECT_EQ(seed_p[kAmplitude], 9.0);  // not a bend entry
  EXPECT_EQ(seed_r[kBendLocation_SL], 0.0);

  // Held at the head for 0.5 s whatever the estimate says, then passed.
  int ticks = 1;
  while (nav.state() == JunctionState::kBendInitialising) {
    EXPECT_FALSE(nav.Update(Estimate(0.7, 3.0), 0.0, kDt, q) == NavigatorStatus::kWrongSize);
    if (nav.state() == JunctionState::kBendInitialising) {
      EXPECT_EQ(nav.command()[kBendLocation_SL], 0.0);
      EXPECT_FALSE(nav.telemetry().reseed_bend_estimate);
    }
    ++ticks;
  }
  EXPECT_EQ(ticks, 11);  // 10 ticks of 0.05 s held, the 11th passes
  EXPECT_EQ(nav.state(), JunctionState::kPassing);
  EXPECT_EQ(ToString(nav.state()), "passing");
  EXPECT_EQ(nav.telemetry().transition_count, 2u);
  EXPECT_EQ(nav.command()[kBendLocation_SL], 0.7 + 0.05);

  // Off once the estimate passes 1 + 5 sigma = 1.5 SL (not before).
  nav.Update(Estimate(1.49), 0.0, kDt, q);
  EXPECT_EQ(nav.state(), JunctionState::kPassing);
  nav.Update(Estimate(1.51), 0.0, kDt, q);
  EXPECT_EQ(nav.state(), JunctionState::kStraight);
  EXPECT_EQ(nav.telemetry().transition_count, 3u);
  EXPECT_EQ(nav.telemetry().turns_completed, 1u);
  EXPECT_FALSE(nav.telemetry().bending_mode_on);
  EXPECT_EQ(nav.command_rates_per_s()[kBendLocation_SL], 0.0);

  // Cancel: from the pending request, from the hold and while passing.
  EXPECT_EQ(nav.RequestTurn(BendDirection::kLeft), TurnRequestStatus::kAccepted);
  EXPECT_EQ(nav.CancelTurn(), TurnRequestStatus::kAccepted);
  nav.Update(Estimate(), 0.0, kDt, q);
  EXPECT_EQ(nav.state(), JunctionState::kStraight);
  EXPECT_EQ(nav.telemetry().turns_cancelled, 1u);
  for (JunctionState at : {JunctionState::kBendInitialising, JunctionState::kPassing}) {
    EXPECT_EQ(nav.RequestTurn(BendDirection::kLeft), TurnRequestStatus::kAccepted);
    RunTo(nav, at, Estimate(), 0.0, q);
    EXPECT_EQ(nav.CancelTurn(), TurnRequestStatus::kAccepted);
    nav.Update(Estimate(), 0.0, kDt, q);
    EXPECT_EQ(nav.state(), JunctionState::kStraight) << ToString(at);
  }
  EXPECT_EQ(nav.telemetry().turns_cancelled, 3u);
  EXPECT_EQ(nav.telemetry().turns_completed, 1u);

  EXPECT_THROW(nav.RequestTurn(static_cast<BendDirection>(7)), std::invalid_argument);
  std::vector<double> short_seed(3);
  EXPECT_THROW(nav.SeedBend(short_seed, short_seed), std::invalid_argument);
  EXPECT_THROW(nav.SetManualRate(7, 1.0), std::invalid_argument);
  EXPECT_THROW(nav.SetManualRate(0, std::nan("")), std::invalid_argument);
  EXPECT_EQ(ToString(BendDirection::kUp), "up");
  EXPECT_EQ(ToString(TurnRequestStatus::kBusy), "busy");
}

// Switching the bend on jumps the desired angles: with the default velocity limit the jump is
// spread over ticks and reported.
TEST(PipeNavigationTest, LimitsAppliedLastAndReported) {
  PipeNavigator nav{PipeNavigatorOptions{}};
  std::vector<double> q(16);
  nav.Update(Estimate(), 0.0, kDt, q);
  nav.RequestTurn(BendDirection::kLeft);
  std::vector<double> before = q;
  EXPECT_EQ(nav.Update(Estimate(), 0.0, kDt, q), NavigatorStatus::kLimited);
  EXPECT_GT(nav.telemetry().joints.velocity_limited_joints, 0);
  const double max_step = nav.options().gait.max_joint_velocity_rad_s * kDt;
  for (std::size_t i = 0; i < 16; ++i) EXPECT_LE(std::abs(q[i] - before[i]), max_step + 1e-12);
  // A huge estimate: A clamped to its range, the joints to +-90 deg.
  PipeVector est = Estimate();
  est[kAmplitude] = 100.0;
  PipeNavigator wild(Unlimited());
  EXPECT_EQ(wild.Update(est, 0.0, kDt, q), NavigatorStatus::kLimited);
  EXPECT_EQ(wild.command()[kAmplitude], 40.0);
  EXPECT_EQ(wild.telemetry().clamped_parameters, 1u << kAmplitude);
  est[kAmplitude] = 5.6;
  est[kBendLocation_SL] = -7.0;  // mu is never clamped
  wild.RequestTurn(BendDirection::kLeft);
  RunTo(wild, JunctionState::kPassing, est, 0.0, q);
  wild.Update(est, 0.0, kDt, q);
  EXPECT_EQ(wild.command()[kBendLocation_SL], -7.0 + 0.05);
  EXPECT_EQ(wild.telemetry().clamped_parameters, 0u);
}

TEST(PipeNavigationTest, BadInputHoldsTheLastCommand) {
  PipeNavigator nav(Unlimited());
  std::vector<double> q(16), held(16);
  nav.Update(Estimate(), 0.0, kDt, q);
  held = q;
  const uint64_t ticks = nav.telemetry().ticks;
  const auto expect_held = [&](NavigatorStatus got, NavigatorStatus want) {
    EXPECT_EQ(got, want) << ToString(got);
    EXPECT_EQ(q, held);
    EXPECT_EQ(nav.telemetry().ticks, ticks);
  };
  for (double dt : {0.0, -kDt, 0.6, std::nan(""), kInf}) {
    std::fill(q.begin(), q.end(), 3.0);
    expect_held(nav.Update(Estimate(), 0.0, dt, q), NavigatorStatus::kBadTimeStep);
  }
  PipeVector est = Estimate();
  est[kAmplitude] = std::nan("");
  expect_held(nav.Update(est, 0.0, kDt, q), NavigatorStatus::kNonFiniteInput);
  expect_held(nav.Update(Estimate(), std::nan(""), kDt, q), NavigatorStatus::kNonFiniteInput);
  // A NaN in an estimate no law uses (nu is manual) is ignored.
  est = Estimate();
  est[kNu] = std::nan("");
  EXPECT_EQ(nav.Update(est, 0.0, kDt, q), NavigatorStatus::kOk);
  held = q;
  std::vector<double> wrong(15, 3.0);
  EXPECT_EQ(nav.Update(Estimate(), 0.0, kDt, wrong), NavigatorStatus::kWrongSize);
  EXPECT_EQ(wrong, std::vector<double>(15, 3.0));
  EXPECT_EQ(nav.Update(std::span<const double>(Estimate()).first(6), 0.0, kDt, q), NavigatorStatus::kWrongSize);
  EXPECT_EQ(q, held);
  EXPECT_EQ(ToString(NavigatorStatus::kNonFiniteInput), "non_finite_input");
}

TEST(PipeNavigationTest, HeadRoll) {
  EXPECT_NEAR(HeadRoll_rad(testing::LevelHead()), 0.0, 1e-15);
  for (double roll : {0.3, -1.2, 3.0}) {
    for (double yaw : {0.0, 1.0, -2.5}) {
      for (double pitch : {0.0, 0.4, -0.7}) {
        // Heading and pitch do not change the roll about the backbone.
        const Eigen::Matrix3d r = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                                  Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()).toRotationMatrix() *
                                  testing::LevelHead() *
                                  Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
        EXPECT_NEAR(WrapAngle(HeadRoll_rad(r) - roll), 0.0, 1e-12) << roll << " " << yaw << " " << pitch;
      }
    }
  }
  const Eigen::Matrix3d vertical = Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitY()).toRotationMatrix() *
                                   testing::LevelHead();
  EXPECT_TRUE(std::isnan(HeadRoll_rad(vertical)));
}

TEST(PipeNavigationTest, BadOptionsAreNamed) {
  const auto expect_bad = [](PipeNavigatorOptions o, const std::string& what) {
    try {
      PipeNavigator nav(o);
      ADD_FAILURE() << "no throw for " << what;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  PipeNavigatorOptions o;
  o.control[kBendLocation_SL].rho = std::nan("");
  expect_bad(o, "control[mu].rho");
  o = {};
  o.initialise_time_s = -1;
  expect_bad(o, "initialise_time_s = -1");
  o = {};
  o.bend_off_sigmas = 0;
  expect_bad(o, "bend_off_sigmas");
  o = {};
  o.parked_bend_location_SL = 0.5;
  expect_bad(o, "parked_bend_location_SL = 0.5");
  o = {};
  o.roll_sign = 0.5;
  expect_bad(o, "roll_sign");
  o = {};
  o.initial_command[kBendWidth_SL] = 0;
  expect_bad(o, "initial_command[sigma]");
  o = {};
  o.initial_bend_amplitude_rad_per_SL = -1;
  expect_bad(o, "initial_bend_amplitude_rad_per_SL");
  o = {};
  o.gait.joint_count = 1;
  expect_bad(o, "joint_count");
  o = {};
  o.gait.max_joint_velocity_rad_s = 0;
  expect_bad(o, "max_joint_velocity_rad_s");
}

TEST(PipeNavigationTest, UpdateDoesNotAllocate) {
  for (int joints : {16, 32}) {
    PipeNavigatorOptions o;
    o.gait.joint_count = joints;
    PipeNavigator nav(o);
    std::vector<double> q(static_cast<std::size_t>(joints));
    std::vector<double> wrong(3);
    std::vector<double> seed_p(7), seed_r(7);
    snake::testing::LimitMalloc guard;
    for (int turn = 0; turn < 3; ++turn) {
      nav.RequestTurn(static_cast<BendDirection>(turn));
      for (int k = 0; k < 60; ++k) {
        const PipeVector est = Estimate(0.05 * k);
        nav.Update(est, 0.2 * k, kDt, q);
        if (nav.telemetry().reseed_bend_estimate) nav.SeedBend(seed_p, seed_r);
      }
      nav.CancelTurn();
      nav.RequestTurn(BendDirection::kUp);
      nav.Update(Estimate(), 0.0, kDt, q);
      nav.CancelTurn();
      nav.Update(Estimate(), 0.0, std::nan(""), q);
      nav.Update(Estimate(), std::nan(""), kDt, q);
      nav.Update(Estimate(), 0.0, kDt, wrong);
      nav.Update(Estimate(), 0.0, kDt, q);
    }
    EXPECT_EQ(guard.allocations(), 0) << joints;
    EXPECT_GE(nav.telemetry().turns_completed + nav.telemetry().turns_cancelled, 3u);
  }
}

}  // namespace
}  // namespace snake::gaits
