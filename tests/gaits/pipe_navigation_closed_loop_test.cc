// The pipe-navigation controller in closed loop against vcan_sim: a 16-module chain of
// series-elastic modules (their position loops lag the commands: not perfect trackers) inside a
// pipe (ConstrainedWorld: the wall stops the joints' curvature beyond the pipe's), the body
// corkscrewing about the pipe's axis (PrescribedWorld's roll: a kinematic world does not derive
// the roll from the gait, so it is prescribed). The loop is the thesis's: at 20 Hz the
// gait-parameter EKF fits the 7 parameters to the joint feedback, the pose filter (its EKF, at
// 100 Hz on the modules' IMUs and encoders) gives the head's orientation and so its roll, and
// the navigator commands the joints. The bend's world direction is measured on the emulator's
// true module poses, which no part of the loop sees.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <numbers>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "../estimators/emulated_chain.h"
#include "pipe_chain.h"
#include "snake/estimators/gait_parameter_ekf.h"
#include "snake/estimators/pose_filter.h"
#include "snake/gaits/pipe_navigation.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace snake::gaits {
namespace {

using common::kBendLocation_SL;
using testing::WrapAngle;

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180;
constexpr int kModules = 16;

struct NavigationRun {
  double max_error_rad = 0;        // the bend's world direction against the request
  double rms_error_rad = 0;
  int samples = 0;                 // while the bend is on the body
  double body_roll_rad = 0;        // how far the head rolled over those samples (truth)
  double max_roll_error_rad = 0;   // pose filter's head roll against the truth
  double rms_roll_error_rad = 0;
  double max_bend_amplitude_hat = 0;  // A_kappa^ (it winds up while the bend leaves the tail)
  double t_request_s = 0, t_passing_s = -1, t_off_s = -1;
  double max_mu_hat = -10;
  double max_bend_rad = 0;         // the largest true bend across the joint nearest mu^ (on the body)
  double max_bend_amplitude_on_body = 0;  // A_kappa^ over the same samples
  uint64_t transitions = 0;
};

// follow_roll false freezes the roll given to the navigator at its value when the turn is
// requested: the control run, where the bend must not stay aligned. With a junction, the pipe
// has a branch in that world direction (vcan_sim::JunctionWorld), from the request on, its
// centre passing from the head tail-ward at junction_travel_SL_per_s.
NavigationRun Navigate(BendDirection direction, bool follow_roll, const BendDirection* junction = nullptr,
                       double junction_travel_SL_per_s = 0.15) {
  vcan_sim::ChainConfig config;
  config.num_modules = kModules;
  config.seed = 21;
  vcan_sim::PrescribedMotion motion;
  vcan_sim::MotionSegment roll;
  roll.duration_s = 60;
  roll.roll_rate_rad_s = 2 * kPi * 0.3;  // corkscrewing at the gait's own rate, 2 pi omega
  motion.segments.push_back(roll);
  vcan_sim::EnvironmentConstraint pipe;
  pipe.kind = "pipe";
  // The wall allows 0.42 rad per joint pair: A = 6.7 rad/SL at d_l = 1/16, so the compliant A
  // (rho1 = 1.5) and A_kappa (rho2 = 2) push on it instead of growing without bound.
  pipe.schedule = {vcan_sim::ContactPhase{0.0, 0.42}};
  constexpr double kRequest_s = 4.0;  // the straight pipe first: A settles on the wall, the filters converge
  std::unique_ptr<vcan_sim::World> world;
  if (junction != nullptr) {
    vcan_sim::JunctionOptions branch;
    branch.start_s = kRequest_s;
    branch.start_location_SL = 0;
    branch.travel_SL_per_s = junction_travel_SL_per_s;
    branch.branch_angle_rad = WorldAngle_rad(*junction);
    world = std::make_unique<vcan_sim::JunctionWorld>(std::make_unique<vcan_sim::PrescribedWorld>(motion), pipe,
                                                      branch);
  } else {
    world = std::make_unique<vcan_sim::ConstrainedWorld>(std::make_unique<vcan_sim::PrescribedWorld>(motion), pipe);
  }
  vcan_sim::Chain chain(config, std::move(world));

  PipeNavigatorOptions nav_options;
  PipeNavigator nav(nav_options);
  estimators::GaitParameterEkf ekf{estimators::GaitParameterEkfOptions{}};
  estimators::PoseFilterOptions pose_options;
  pose_options.kind = estimators::PoseFilterKind::kEkf;
  pose_options.model.kinematics.module_count = kModules;
  pose_options.model.chassis.module_count = kModules;
  pose_options.model.body_frame = estimators::BodyFrameKind::kHeadFixed;
  estimators::PoseFilter pose(pose_options);

  std::vector<estimators::ModuleReading> readings(kModules);
  std::vector<double> z(kModules), q(kModules), chain_q(kModules, 0.0);
  std::vector<double> seed_p(7), seed_r(7);
  ekf.Reset(0.0, nav.command(), nav.command_rates_per_s());
  NavigationRun r;
  r.t_request_s = kRequest_s;
  double frozen_roll = 0, last_roll = 0, sum_sq = 0, roll_sum_sq = 0;
  int roll_samples = 0;
  bool requested = false;
  for (int tick = 1; chain.time_s() < 45.0 && r.t_off_s < 0; ++tick) {
    chain.Step();
    const double t = chain.time_s();
    if (tick % 10 == 0) {  // pose filter at 100 Hz
      estimators::testing::Sample(chain, &readings);
      const auto s = pose.initialized() ? pose.Step(t, readings) : pose.Initialize(t, readings);
      EXPECT_EQ(s, estimators::PoseFilterStatus::kOk) << t;
    }
    if (tick % 50 != 0) continue;  // the gait loop at 20 Hz
    for (int i = 0; i < kModules; ++i) chain_q[static_cast<size_t>(i)] = chain.module(i).reported_position_rad();
    testing::ToChain(chain_q, z);  // chain angles to the gait's bellows convention
    const auto es = ekf.Update({t, z, {}}, {{}, nav.command_rates_per_s()});
    EXPECT_TRUE(estimators::Accepted(es)) << t << " " << estimators::ToString(es);

    const double roll_est = HeadRoll_rad(pose.HeadOrientation());
    const double roll_true = HeadRoll_rad(chain.truth().modules[0].world_pose.linear());
    if (t > 2.0) {
      const double e = WrapAngle(roll_est - roll_true);
      r.max_roll_error_rad = std::max(r.max_roll_error_rad, std::abs(e));
      roll_sum_sq += e * e;
      ++roll_samples;
    }
    if (!requested && t >= r.t_request_s - 1e-9) {
      EXPECT_EQ(nav.RequestTurn(direction), TurnRequestStatus::kAccepted);
      requested = true;
      frozen_roll = roll_est;
    }
    const JunctionState before = nav.state();
    if (before == JunctionState::kPassing) {
      r.max_mu_hat = std::max(r.max_mu_hat, ekf.params()[kBendLocation_SL]);
      r.max_bend_amplitude_hat = std::max(r.max_bend_amplitude_hat, ekf.params()[common::kBendAmplitude_rad_per_SL]);
    }
    const auto ns = nav.Update(ekf.params(), follow_roll || !requested ? roll_est : frozen_roll, 0.05, q);
    EXPECT_TRUE(ns == NavigatorStatus::kOk || ns == NavigatorStatus::kLimited) << t << " " << ToString(ns);
    if (nav.telemetry().reseed_bend_estimate) {
      std::copy(ekf.params().begin(), ekf.params().end(), seed_p.begin());
      std::copy(ekf.rates_per_s().begin(), ekf.rates_per_s().end(), seed_r.begin());
      nav.SeedBend(seed_p, seed_r);
      ekf.Reset(t, seed_p, seed_r);
    }
    if (before != JunctionState::kPassing && nav.state() == JunctionState::kPassing) r.t_passing_s = t;
    if (before == JunctionState::kPassing && nav.state() == JunctionState::kStraight) r.t_off_s = t;
    testing::ToChain(q, chain_q);
    estimators::testing::Command(chain, chain_q);

    const double mu = ekf.params()[kBendLocation_SL];
    // The bend's direction where it lies on the body (modules c - 1 and c + 2 around the joint
    // c nearest mu, where the 2 sigma taper leaves under 20% of the helix), from 1 s into the
    // passing (the bend formed and its direction settled).
    if (nav.state() != JunctionState::kPassing || t < r.t_passing_s + 1.0 || mu < 0.15 || mu > 0.8) continue;
    const int c = static_cast<int>(std::lround(mu * (kModules - 1)));
    const auto& m = chain.truth().modules;
    const Eigen::Matrix3d head_side = m[static_cast<size_t>(c - 1)].world_pose.linear();
    const Eigen::Matrix3d tail_side = m[static_cast<size_t>(c + 2)].world_pose.linear();
    const double error = WrapAngle(testing::BendWorldAngle_rad(head_side, tail_side) - WorldAngle_rad(direction));
    r.body_roll_rad += std::abs(WrapAngle(roll_true - (r.samples == 0 ? roll_true : last_roll)));
    last_roll = roll_true;
    r.max_error_rad = std::max(r.max_error_rad, std::abs(error));
    r.max_bend_rad = std::max(r.max_bend_rad, testing::BendAngle_rad(head_side, tail_side));
    r.max_bend_amplitude_on_body = std::max(r.max_bend_amplitude_on_body, ekf.params()[common::kBendAmplitude_rad_per_SL]);
    sum_sq += error * error;
    ++r.samples;
    if (r.samples % 10 == 1) {
      std::printf("  t %5.2f mu^ %5.2f A_kappa^ %5.2f phi %6.2f roll %6.2f (true %6.2f) bend %5.2f rad, error %6.1f deg\n",
                  t, mu, ekf.params()[common::kBendAmplitude_rad_per_SL], nav.command()[common::kBendDirection_rad],
                  roll_est, roll_true, testing::BendAngle_rad(head_side, tail_side), error / kDeg);
    }
  }
  r.rms_error_rad = r.samples > 0 ? std::sqrt(sum_sq / r.samples) : 0;
  r.rms_roll_error_rad = roll_samples > 0 ? std::sqrt(roll_sum_sq / roll_samples) : 0;
  r.transitions = nav.telemetry().transition_count;
  return r;
}

void Report(const char* what, const NavigationRun& r) {
  std::printf("%s: passing at %.2f s, off at %.2f s (request %.2f s), mu^ up to %.2f, %d samples on the body, "
              "body rolled %.0f deg: bend direction error max %.1f deg, rms %.1f deg; head roll error max %.1f deg, "
              "rms %.1f deg; A_kappa^ up to %.1f rad/SL; bend up to %.2f rad\n",
              what, r.t_passing_s, r.t_off_s, r.t_request_s, r.max_mu_hat, r.samples, r.body_roll_rad / kDeg,
              r.max_error_rad / kDeg, r.rms_error_rad / kDeg, r.max_roll_error_rad / kDeg,
              r.rms_roll_error_rad / kDeg, r.max_bend_amplitude_hat, r.max_bend_rad);
}

class PipeNavigationClosedLoopTest : public ::testing::TestWithParam<BendDirection> {};

TEST_P(PipeNavigationClosedLoopTest, BendHoldsItsWorldDirectionWhileTheBodyRollsAndPassesOff) {
  const NavigationRun r = Navigate(GetParam(), true);
  Report(std::string(ToString(GetParam())).c_str(), r);
  // The junction procedure ran to its end: bend on, passed tail-ward, off.
  EXPECT_GT(r.t_passing_s, r.t_request_s);
  EXPECT_GT(r.t_off_s, r.t_passing_s) << "the bend never switched off";
  EXPECT_GT(r.max_mu_hat, 1.5);
  EXPECT_EQ(r.transitions, 3u);
  // The body rolled while the bend was on it, and the bend stayed on the junction's side.
  ASSERT_GT(r.samples, 10);
  EXPECT_GT(r.body_roll_rad, 60 * kDeg);
  // The bounds: the head's roll is estimated to ~3 deg (Table 4.1), the joints lag the bend's
  // rotation by ~0.1 s at 1.9 rad/s (~11 deg), and the helix between the head and the bend turns
  // the bend's frame against the head's (the roll is the head's, as in the thesis). Measured:
  // max 21 deg, rms 12-14 deg.
  EXPECT_LT(r.max_error_rad, 35 * kDeg);
  EXPECT_LT(r.rms_error_rad, 20 * kDeg);
  // The pose filter: rms against the thesis's ~3 deg mean, max with the fast roll (measured 7.5
  // and 10.4 deg max).
  EXPECT_LT(r.rms_roll_error_rad, 5 * kDeg);
  EXPECT_LT(r.max_roll_error_rad, 15 * kDeg);
}

INSTANTIATE_TEST_SUITE_P(Directions, PipeNavigationClosedLoopTest,
                         ::testing::Values(BendDirection::kRight, BendDirection::kUp),
                         [](const auto& param_info) { return std::string(ToString(param_info.param)); });

// The control: with the roll frozen at the request, the bend turns with the body and leaves the
// junction's direction (what the alignment above is not).
TEST(PipeNavigationClosedLoopControlTest, WithoutTheRollTheBendTurnsWithTheBody) {
  const NavigationRun r = Navigate(BendDirection::kRight, false);
  Report("right, roll frozen", r);
  ASSERT_GT(r.samples, 10);
  EXPECT_GT(r.max_error_rad, 60 * kDeg);  // measured 180 deg: half a turn of the body
}

// A pipe with a junction (vcan_sim::JunctionWorld): the wall opens toward the branch only. Asked
// for the branch's direction, the navigator's bend forms through the opening, aligned with it,
// and its compliant amplitude grows into it; asked for the opposite direction, the bend meets the
// wall and stays as small as in the plain pipe: the bend converges on the junction's direction.
// The kinematic world does not translate, so the junction is moved along the body at 0.3 SL/s,
// about the rate at which the compliant mu passes the bend (mu^ from 0 to 1.5 SL in ~4 s).
// Measured: into the branch, the bend reaches 2.12 rad with A_kappa^ 21.9 rad/SL and a
// direction error of 7.6 deg rms; against it 0.85 rad and 8.3 rad/SL (the plain pipe: 0.84-0.86
// rad). A junction passing at 0.15 or 0.45 SL/s leaves the bend behind or ahead of the opening
// within a second, and the bend reaches only 0.90 / 1.00 rad: the test needs the rates matched.
TEST(PipeNavigationJunctionTest, TheBendFormsTowardTheBranchAndNotAgainstTheWall) {
  const BendDirection branch = BendDirection::kRight;
  const NavigationRun into = Navigate(BendDirection::kRight, true, &branch, 0.3);
  Report("junction right, turn right", into);
  const NavigationRun against = Navigate(BendDirection::kLeft, true, &branch, 0.3);
  Report("junction right, turn left", against);
  std::printf("on the body: bend %.2f vs %.2f rad, A_kappa^ %.1f vs %.1f rad/SL\n", into.max_bend_rad,
              against.max_bend_rad, into.max_bend_amplitude_on_body, against.max_bend_amplitude_on_body);
  ASSERT_GT(into.samples, 10);
  ASSERT_GT(against.samples, 10);
  EXPECT_LT(into.rms_error_rad, 15 * kDeg);
  // Through the opening the bend turns the body by more than the wall lets any bend do (the
  // plain pipe's 0.86 rad); against the wall it does not.
  EXPECT_GT(into.max_bend_rad, 1.5);
  EXPECT_LT(against.max_bend_rad, 1.0);
  EXPECT_GT(into.max_bend_amplitude_on_body, 1.5 * against.max_bend_amplitude_on_body);
}

}  // namespace
}  // namespace snake::gaits
