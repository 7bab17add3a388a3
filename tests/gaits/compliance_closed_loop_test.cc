// Gait-based compliant control in closed loop against vcan_sim (gait spec 4.3, C2/C3's
// mechanisms, thesis Figs. 3.5 and 3.6): an in-process Chain of 16 SEA modules with their
// firmware's low-gain position loops (they lag: not perfect trackers), position commands at
// 20 Hz from the CompliantController, the reported joint angles (0.01 rad host-visible noise,
// the thesis's R) into the GaitParameterEkf.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <memory>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "../estimators/emulated_chain.h"
#include "compliance_loop.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace snake::gaits {
namespace {

using common::kAmplitude;
using common::kGamma_cycles;
using testing::ComplianceLoop;

constexpr double kDt = 0.05;            // 20 Hz commands and feedback
constexpr int kTicksPerCycle = 50;      // the chain steps at 1 kHz
constexpr double kSettle_s = 2.0;       // the chain is brought to the first command first
constexpr double kInf = std::numeric_limits<double>::infinity();

vcan_sim::ChainConfig Config(uint64_t seed) {
  vcan_sim::ChainConfig c;
  c.num_modules = 16;
  c.seed = seed;
  c.module.sensors.reported_position_noise_rad = 0.01;
  return c;
}

std::unique_ptr<vcan_sim::World> Pole(std::vector<vcan_sim::ContactPhase> schedule) {
  vcan_sim::EnvironmentConstraint env;
  env.kind = "pole";
  env.schedule = std::move(schedule);
  return std::make_unique<vcan_sim::ConstrainedWorld>(std::make_unique<vcan_sim::FixedWorld>(), env);
}

class EmulatedLoop {
 public:
  EmulatedLoop(const CompliantControllerOptions& options, uint64_t seed, std::unique_ptr<vcan_sim::World> world)
      : chain_(Config(seed), std::move(world)), loop_(options, kSettle_s), z_(16) {
    // Bring the chain to the first command (the EKF starts from it, gait spec 3.7).
    const std::vector<double> start(loop_.controller().last_joint_command_rad().begin(),
                                    loop_.controller().last_joint_command_rad().end());
    for (int tick = 0; chain_.time_s() < kSettle_s - 1e-9; ++tick) {
      if (tick % kTicksPerCycle == 0) estimators::testing::Command(chain_, start);
      chain_.Step();
    }
    loop_.ResetEkf(chain_.time_s());
    for (int k = 0; k < kTicksPerCycle; ++k) chain_.Step();  // the first feedback one cycle later
  }

  // Runs until end_s (chain time); `each` sees the time, the loop and the result every cycle.
  void Run(double end_s, const std::function<void(double, ComplianceLoop&, const CompliantResult&)>& each) {
    while (chain_.time_s() < end_s - 1e-9) {
      const double t = chain_.time_s();
      for (int i = 0; i < 16; ++i) z_[static_cast<std::size_t>(i)] = chain_.module(i).reported_position_rad();
      const CompliantResult r = loop_.Tick(t, z_, kDt);
      ASSERT_TRUE(estimators::Accepted(loop_.ekf_status())) << t;
      ASSERT_TRUE(r.status == GaitStatus::kOk || r.status == GaitStatus::kLimited) << t;
      each(t, loop_, r);
      estimators::testing::Command(chain_, loop_.joints());
      for (int k = 0; k < kTicksPerCycle; ++k) chain_.Step();
    }
  }

  vcan_sim::Chain& chain() { return chain_; }

 private:
  vcan_sim::Chain chain_;
  ComplianceLoop loop_;
  std::vector<double> z_;
};

// (a) Fig. 3.5 / C2: curvature compliance (A rho 0.1 rad, gamma manual 0.2 cycles/s, nu 0.015)
// on a pole whose contact amplitude steps from 1.1 rad ("4 in") to 1.5 rad ("2 in") at 12 s.
// Expected band of A_hat on each plateau (derived): with nu = 0.015 a helix's lateral/dorsal pair
// magnitude is A sqrt(1 - sin(2 pi nu) sin(2 xi + 2 pi nu)), between 0.952 A and 1.046 A along
// the body, so a rigid contact at A_env stops the fitted amplitude between 0.956 A_env (the
// largest pair at the wall) and A_env; the position loops push the pairs into the 50 Nm/rad wall
// by (5 Nm/rad x ~0.1 rad) / 50 Nm/rad ~ 0.01 rad more. Band: [0.95 A_env, A_env + 0.02], from
// 2 s after each change (measured, seeds 3, 5, 8: see the printout), and within it 1 s after
// the step (C2's "by t = 11 s"). The command is the estimate plus rho on every tick once the
// start-up ramp of rho (0.2 s) is over.
TEST(ComplianceClosedLoopTest, PoleClimbingAcrossADiameterChange) {
  for (uint64_t seed : {3u, 5u, 8u}) {
    CompliantControllerOptions o = CurvatureComplianceProfile(16, 0.2, 1.0);
    EmulatedLoop e(o, seed, Pole({{0.0, 1.1}, {12.0, 1.5}}));
    double lo[2] = {kInf, kInf}, hi[2] = {-kInf, -kInf}, at_13 = 0, gamma_4 = 0, gamma_22 = 0;
    int exact = 0, slewing_late = 0;
    e.Run(22.0, [&](double t, ComplianceLoop& l, const CompliantResult& r) {
      const double a_hat = l.estimate(kAmplitude);
      if (!r.slewing) {
        EXPECT_EQ(l.command(kAmplitude), a_hat + 0.1) << t;
        ++exact;
      } else if (t > 2.5) {
        ++slewing_late;
      }
      const int plateau = t >= 4.0 && t < 12.0 ? 0 : t >= 14.0 ? 1 : -1;
      if (plateau >= 0) {
        lo[plateau] = std::min(lo[plateau], a_hat);
        hi[plateau] = std::max(hi[plateau], a_hat);
      }
      if (std::abs(t - 13.0) < 1e-6) at_13 = a_hat;
      if (std::abs(t - 4.0) < 1e-6) gamma_4 = l.estimate(kGamma_cycles);
      gamma_22 = l.estimate(kGamma_cycles);
    });
    std::printf("seed %d: A_hat in [%.4f, %.4f] on 1.1, [%.4f, %.4f] on 1.5, %.4f 1 s after the step; "
                "gamma_hat rate %.4f cycles/s; %d exact ticks\n",
                static_cast<int>(seed), lo[0], hi[0], lo[1], hi[1], at_13, (gamma_22 - gamma_4) / (22.0 - 4.0 - kDt),
                exact);
    EXPECT_EQ(slewing_late, 0);
    EXPECT_GT(exact, 380);
    EXPECT_GE(lo[0], 0.95 * 1.1);
    EXPECT_LE(hi[0], 1.1 + 0.02);
    EXPECT_GE(lo[1], 0.95 * 1.5);
    EXPECT_LE(hi[1], 1.5 + 0.02);
    EXPECT_GE(at_13, 0.95 * 1.5);
    // gamma is manual: the lagging joints still follow it at 0.2 cycles/s on average (0.01: the
    // EKF's per-tick gamma error, ~1e-3 cycles, over 18 s, plus the lag's varying phase).
    EXPECT_NEAR((gamma_22 - gamma_4) / (22.0 - 4.0 - kDt), 0.2, 0.01);
  }
}

// (b) Fig. 3.6 / C3: position compliance (A rho 0.1 rad, gamma rho 0.05 cycles) on the 1.1 rad
// pole, every joint held by a hand for 3 s from 12 s.
// Free: the SEA position loops follow a step with an effective lag T; gamma then advances at
// about rho / T, but no faster than the velocity limit allows: |d theta / d gamma| = 2 pi A, so
// gamma' <= 3.456 / (2 pi A_hat) ~ 0.5 cycles/s at A_hat ~ 1.08. Measured 0.45-0.47 cycles/s
// (T ~ 0.11 s: the emulated SEA Snake follows faster than the thesis's Unified Snake, whose Fig.
// 3.6 suggests 0.2-0.3 cycles/s), with the limiter acting on some joints. Tolerances: the free
// rate in [0.3, bound + 0.02]; held (0.5 s into the hold to its end) the estimate moves less
// than 0.02 cycles/s and gamma_cmd stays within 0.01 cycles of gamma_held + rho (gamma_held:
// the estimate 0.5 s into the hold; 0.01 covers the EKF's ~1e-3 cycles noise and the SEA's
// creep against the 100 Nm/rad hand) with no growth; released, over 0.5-3 s after it the rate
// is within 20% of the free rate (the free rate itself varies by ~15% over a gait cycle).
TEST(ComplianceClosedLoopTest, PositionComplianceStallsWhenHeldAndResumes) {
  for (uint64_t seed : {3u, 5u, 8u}) {
    CompliantControllerOptions o = PositionComplianceProfile(16, 1.1);
    vcan_sim::HoldOptions h;
    h.start_s = 12.0;
    h.duration_s = 3.0;
    EmulatedLoop e(o, seed, std::make_unique<vcan_sim::HeldWorld>(Pole({{0.0, 1.1}}), h));
    double g5 = 0, g12 = 0, g_held = 0, g15 = 0, g155 = 0, g18 = 0, a_hat_free = 0;
    double held_lo = kInf, held_hi = -kInf;
    double spring_Nm = 0;
    const auto at = [](double t, double when) { return std::abs(t - when) < 1e-6; };
    e.Run(18.0 + kDt, [&](double t, ComplianceLoop& l, const CompliantResult& r) {
      const double g = l.estimate(kGamma_cycles), cmd = l.command(kGamma_cycles);
      if (!r.slewing) {
        EXPECT_EQ(cmd, g + 0.05) << t;
      }
      if (at(t, 5.0)) g5 = g;
      if (at(t, 12.0)) {
        g12 = g;
        a_hat_free = l.estimate(kAmplitude);
      }
      if (at(t, 12.5)) g_held = g;
      if (t >= 12.5 - 1e-6 && t < 15.0 - 1e-6) {
        held_lo = std::min(held_lo, cmd - (g_held + 0.05));
        held_hi = std::max(held_hi, cmd - (g_held + 0.05));
        for (const vcan_sim::ModuleTruth& m : e.chain().truth().modules) {
          spring_Nm = std::max(spring_Nm, std::abs(m.spring_torque_Nm));
        }
      }
      if (at(t, 15.0)) g15 = g;
      if (at(t, 15.5)) g155 = g;
      if (at(t, 18.0)) g18 = g;
    });
    const double free_rate = (g12 - g5) / 7.0, held_rate = (g15 - g_held) / 2.5, resumed = (g18 - g155) / 2.5;
    const double bound = JointLimits{}.max_joint_velocity_rad_s / (2 * std::numbers::pi * a_hat_free);
    std::printf("seed %d: free %.4f cycles/s (velocity bound %.4f), held %.4f cycles/s, gamma_cmd - (gamma_held + "
                "rho) in [%.4f, %.4f], peak spring torque %.2f Nm, resumed %.4f cycles/s\n",
                static_cast<int>(seed), free_rate, bound, held_rate, held_lo, held_hi, spring_Nm, resumed);
    EXPECT_GT(free_rate, 0.3);
    EXPECT_LT(free_rate, bound + 0.02);
    EXPECT_LT(std::abs(held_rate), 0.02);
    EXPECT_GT(held_lo, -0.01);
    EXPECT_LT(held_hi, 0.01);
    EXPECT_GT(spring_Nm, 0.5);  // the chain pushes against the hand: the springs carry the command
    EXPECT_NEAR(resumed, free_rate, 0.2 * free_rate);
    EXPECT_GT((g155 - g15) / 0.5, 0.5 * free_rate);  // it starts moving within the first 0.5 s
  }
}

}  // namespace
}  // namespace snake::gaits
