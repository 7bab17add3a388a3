// The gait-based compliant controller (gait spec 4; test cases C1-C5 of section 7): the laws
// are exact, C2 and C3 in the spec's derived first-order-lag model closed through the real
// GaitParameterEkf, operator transitions that never step a joint, joint limits reported, the
// commanded rates for the EKF's mixing (angles unwrapped), errors, and the malloc guard.
// (The closed loop through vcan_sim's SEA chain is compliance_closed_loop_test.cc.)
#include "snake/gaits/compliant_controller.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "compliance_loop.h"
#include "snake/common/random.h"
#include "snake/testing/limit_malloc.h"

namespace snake::gaits {
namespace {

using common::kAmplitude;
using common::kGamma_cycles;
using common::kNu;
using testing::ComplianceLoop;

constexpr double kDt = 0.05;  // 20 Hz, the thesis's feedback and EKF rate
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = std::numbers::pi;

// Gait spec C2/C3's derived model: the actual gait parameters follow the command through a
// first-order lag T = 0.25 s, the amplitude capped at A_env, gamma frozen while held; the
// feedback is helix(actual) + N(0, 0.01^2). Reading taken: the lag advances by Euler steps at
// the 20 Hz tick (actual += dt / T (cmd - actual)). That is the discretization whose free rate
// is rho / T = 0.20 cycles/s, the spec's observed 0.199-0.201; a zero-order-hold step would give
// (1 - e^-0.2) rho / dt = 0.181 cycles/s.
class LagModel {
 public:
  LagModel(const ComplianceLoop& loop, uint64_t seed) : g_(loop.controller().gait()), rng_(seed) {
    actual_.assign(loop.controller().command().begin(), loop.controller().command().end());
    z_.resize(static_cast<std::size_t>(g_.joint_count()));
  }
  double lag_s = 0.25;
  double contact_amplitude_rad = kInf;
  bool held = false;
  double noise_rad = 0.01;

  const std::vector<double>& Feedback() {
    g_.Evaluate(actual_, z_);
    for (double& v : z_) v += noise_rad * rng_.Normal();
    return z_;
  }
  void Follow(std::span<const double> command, double dt_s) {
    for (std::size_t i = 0; i < actual_.size(); ++i) {
      if (held && i == kGamma_cycles) continue;
      actual_[i] += dt_s / lag_s * (command[i] - actual_[i]);
    }
    actual_[kAmplitude] = std::min(actual_[kAmplitude], contact_amplitude_rad);
  }
  double actual(int i) const { return actual_[static_cast<std::size_t>(i)]; }

 private:
  const common::GaitFunction& g_;
  Rng rng_;
  std::vector<double> actual_;
  std::vector<double> z_;
};

// Runs the loop through the lag model for duration_s; `each` sees the time, the loop, the
// model and the result after every tick (before the model follows the new command).
void RunLag(ComplianceLoop* loop, LagModel* model, double duration_s,
            const std::function<void(double, ComplianceLoop&, LagModel&, const CompliantResult&)>& each) {
  const int ticks = static_cast<int>(std::lround(duration_s / kDt));
  for (int k = 1; k <= ticks; ++k) {
    const double t = k * kDt;
    const CompliantResult r = loop->Tick(t, model->Feedback(), kDt);
    ASSERT_TRUE(estimators::Accepted(loop->ekf_status())) << t;
    ASSERT_TRUE(r.status == GaitStatus::kOk || r.status == GaitStatus::kLimited) << ToString(r.status);
    each(t, *loop, *model, r);
    model->Follow(loop->controller().command(), kDt);
  }
}

// The 7-parameter modified pipe gait (G6's A, nu, A_kappa; the bend at mu = 0.3), 16 joints,
// every parameter manual and fixed.
CompliantControllerOptions PipeBend(double phi_rad) {
  CompliantControllerOptions o;
  o.gait.model = common::GaitModel::kPipeCrawlBend;
  o.gait.joint_count = 16;
  o.operator_slew_per_s = DefaultOperatorSlew(o.gait.model);
  o.initial_command = {0.0, 5.6, 1.75, 8.0, phi_rad, 0.3, 0.1};
  return o;
}

double MaxStep(std::span<const double> a, std::span<const double> b) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) s = std::max(s, std::abs(a[i] - b[i]));
  return s;
}

// C1: every tick and every compliant parameter, alpha_cmd = alpha_hat + rho exactly (bitwise:
// no filter in the law), manual parameters ignore the estimate (gamma_cmd += omega dt exactly,
// nu fixed), and the joints are g(alpha_cmd) whenever no limit acted.
TEST(CompliantControllerTest, LawsAreExactC1) {
  for (bool position : {false, true}) {
    CompliantControllerOptions o = position ? PositionComplianceProfile() : CurvatureComplianceProfile();
    o.slew_rho_at_start = false;
    CompliantController ctl(o);
    Rng rng(11);
    std::vector<double> est = {0.0, 1.1, 0.015}, q(16), g(16);
    double gamma_prev = ctl.command()[kGamma_cycles];
    for (int k = 0; k < 400; ++k) {
      est[kGamma_cycles] += 0.01 + 0.002 * rng.Normal();  // an estimate that wanders
      est[kAmplitude] = 1.1 + 0.05 * rng.Normal();
      est[kNu] = 0.015 + 0.001 * rng.Normal();
      const CompliantResult r = ctl.Update({est, {}, kDt}, q);
      ASSERT_TRUE(r.status == GaitStatus::kOk || r.status == GaitStatus::kLimited);
      EXPECT_FALSE(r.slewing);
      EXPECT_EQ(ctl.command()[kAmplitude], est[kAmplitude] + 0.1);
      EXPECT_EQ(ctl.command()[kNu], 0.015);
      if (position) {
        EXPECT_EQ(ctl.command()[kGamma_cycles], est[kGamma_cycles] + 0.05);
      } else {
        EXPECT_EQ(ctl.command()[kGamma_cycles], gamma_prev + 0.2 * kDt);
      }
      gamma_prev = ctl.command()[kGamma_cycles];
      if (r.status == GaitStatus::kOk) {
        ctl.gait().Evaluate(ctl.command(), g);
        for (int j = 0; j < 16; ++j) EXPECT_EQ(q[static_cast<std::size_t>(j)], g[static_cast<std::size_t>(j)]);
      }
    }
  }
  // Generic over the parameter vector: Table 5.1's rho = (1.5, 2.0, 0.05) for (A, A_kappa, mu) of
  // the 7-parameter pipe gait, gamma manual, the rest fixed.
  CompliantControllerOptions o = PipeBend(0.0);
  o.controls[common::kGamma_cycles] = {ParameterMode::kManual, 0, 0.3};
  o.controls[common::kAmplitude] = {ParameterMode::kCompliant, 1.5, 0};
  o.controls[common::kBendAmplitude_rad_per_SL] = {ParameterMode::kCompliant, 2.0, 0};
  o.controls[common::kBendLocation_SL] = {ParameterMode::kCompliant, 0.05, 0};
  o.slew_rho_at_start = false;
  CompliantController pipe(o);
  std::vector<double> est = {0.0, 4.0, 1.75, 6.0, 0.0, 0.3, 0.1}, q(16);
  for (int k = 0; k < 50; ++k) {
    est[5] += 0.01;
    ASSERT_NE(pipe.Update({est, {}, kDt}, q).status, GaitStatus::kNonFinite);
    EXPECT_EQ(pipe.command()[1], est[1] + 1.5);
    EXPECT_EQ(pipe.command()[3], est[3] + 2.0);
    EXPECT_EQ(pipe.command()[5], est[5] + 0.05);
    EXPECT_EQ(pipe.command()[6], 0.1);
  }
}

// C4: with ideal actuators position compliance is a pure integrator, rho per tick. Exactly when
// the estimate is the last command; through the real EKF fed the last joint command (perfect
// tracking, no noise) the estimated rate approaches rho / dt = 1 cycle/s: the speed is set by
// the actuators, which is why every closed-loop test here has lagging joints.
TEST(CompliantControllerTest, IdealActuatorsIntegrateRhoPerTickC4) {
  CompliantControllerOptions o = PositionComplianceProfile(16, 0.3);
  o.controls[kAmplitude] = {ParameterMode::kManual, 0, 0};  // A fixed: only gamma integrates
  o.slew_rho_at_start = false;
  o.limits.max_joint_velocity_rad_s = kInf;  // 1 cycle/s at A = 0.3 is 1.9 rad/s: not limited anyway
  {
    CompliantController ctl(o);
    std::vector<double> q(16);
    std::vector<double> est(ctl.command().begin(), ctl.command().end());
    for (int k = 1; k <= 20; ++k) {
      ctl.Update({est, {}, kDt}, q);
      EXPECT_NEAR(ctl.command()[kGamma_cycles], 0.05 * k, 1e-12);
      est.assign(ctl.command().begin(), ctl.command().end());
    }
  }
  ComplianceLoop loop(o, 0.0);
  std::vector<double> feedback(loop.controller().last_joint_command_rad().begin(),
                               loop.controller().last_joint_command_rad().end());
  double gamma_at_2s = 0;
  for (int k = 1; k <= 80; ++k) {
    loop.Tick(k * kDt, feedback, kDt);
    feedback = loop.joints();
    if (k == 40) gamma_at_2s = loop.estimate(kGamma_cycles);
  }
  const double rate = (loop.estimate(kGamma_cycles) - gamma_at_2s) / 2.0;
  std::printf("C4 through the EKF: gamma_hat rate %.4f cycles/s (rho / dt = 1)\n", rate);
  // The EKF's constant-velocity model tracks a ramp without lag once converged; 2% allows for
  // the remaining transient of the mixing (3.7).
  EXPECT_NEAR(rate, 1.0, 0.02);
}

// C2: curvature compliance against an environment constraint, A_env 1.1 ("4 in") then 1.5
// ("2 in") at 10 s, over 5 seeds, with the spec's tolerances.
TEST(CompliantControllerTest, CurvatureComplianceFollowsTheDiameterChangeC2) {
  double worst_plateau_est = 0, worst_plateau_cmd = 0, worst_after = 0, worst_settled = 0;
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    CompliantControllerOptions o = CurvatureComplianceProfile(16, 0.2, 1.0);
    o.slew_rho_at_start = false;  // the spec's model has rho from the start
    ComplianceLoop loop(o, 0.0);
    LagModel model(loop, seed);
    model.contact_amplitude_rad = 1.1;
    RunLag(&loop, &model, 15.0, [&](double t, ComplianceLoop& l, LagModel& m, const CompliantResult&) {
      const double a_hat = l.estimate(kAmplitude), a_cmd = l.command(kAmplitude);
      EXPECT_EQ(a_cmd, a_hat + 0.1) << t;  // every tick
      if (t >= 3.0 && t < 10.0) {
        worst_plateau_est = std::max(worst_plateau_est, std::abs(a_hat - 1.1));
        worst_plateau_cmd = std::max(worst_plateau_cmd, std::abs(a_cmd - 1.2));
      }
      if (t >= 11.0) worst_after = std::max(worst_after, std::abs(a_hat - 1.5));
      if (t >= 12.0) worst_settled = std::max(worst_settled, std::abs(a_cmd - 1.6));
      if (t >= 10.0 - 1e-9) m.contact_amplitude_rad = 1.5;
    });
  }
  std::printf("C2: worst |A_hat - 1.1| %.4f, |A_cmd - 1.2| %.4f (3-10 s); |A_hat - 1.5| %.4f (>= 11 s); "
              "|A_cmd - 1.6| %.4f (>= 12 s)\n",
              worst_plateau_est, worst_plateau_cmd, worst_after, worst_settled);
  EXPECT_LT(worst_plateau_est, 0.02);
  EXPECT_LT(worst_plateau_cmd, 0.02);
  EXPECT_LT(worst_after, 0.05);
  EXPECT_LT(worst_settled, 0.02);  // "A_cmd ~ 1.6 once settled": the plateau's tolerance
}

struct PositionRun {
  double free_rate = 0;     // gamma_hat slope over 5-12 s
  double held_min = kInf;   // gamma_cmd - gamma_held from 0.5 s into the hold to its end
  double held_max = -kInf;
  double release_rate = 0;  // gamma_hat slope over the first 0.5 s after release
};

// C3's model: position compliance (and the profile's A compliance on a 1.1 rad contact), held
// 12-15 s.
PositionRun RunPositionCompliance(uint64_t seed, double rho_cycles) {
  CompliantControllerOptions o = PositionComplianceProfile(16, 1.1);
  o.controls[kGamma_cycles].rho = rho_cycles;
  o.slew_rho_at_start = false;
  ComplianceLoop loop(o, 0.0);
  LagModel model(loop, seed);
  model.contact_amplitude_rad = 1.1;
  PositionRun run;
  double g5 = 0, g12 = 0, g15 = 0, g155 = 0;
  RunLag(&loop, &model, 20.0, [&](double t, ComplianceLoop& l, LagModel& m, const CompliantResult&) {
    const double g_hat = l.estimate(kGamma_cycles);
    EXPECT_EQ(l.command(kGamma_cycles), g_hat + rho_cycles) << t;
    const auto at = [&](double when) { return std::abs(t - when) < 1e-9; };
    if (at(5.0)) g5 = g_hat;
    if (at(12.0)) g12 = g_hat;
    if (at(15.0)) g15 = g_hat;
    if (at(15.5)) g155 = g_hat;
    if (t >= 12.5 - 1e-9 && t < 15.0 - 1e-9) {
      const double d = l.command(kGamma_cycles) - m.actual(kGamma_cycles);
      run.held_min = std::min(run.held_min, d);
      run.held_max = std::max(run.held_max, d);
    }
    m.held = t >= 12.0 - 1e-9 && t < 15.0 - 1e-9;  // the model follows after this tick
  });
  run.free_rate = (g12 - g5) / 7.0;
  run.release_rate = (g155 - g15) / 0.5;
  return run;
}

// C3: free rate rho / T, bounded command while held (no wind-up), resumption after release.
TEST(CompliantControllerTest, PositionComplianceStopsWhenHeldAndResumesC3) {
  PositionRun worst;
  worst.free_rate = 0.2;
  worst.release_rate = 0.2;
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    const PositionRun r = RunPositionCompliance(seed, 0.05);
    std::printf("C3 seed %d: free %.4f cycles/s, held gamma_cmd - gamma_held in [%.4f, %.4f], release %.4f cycles/s\n",
                static_cast<int>(seed), r.free_rate, r.held_min, r.held_max, r.release_rate);
    EXPECT_NEAR(r.free_rate, 0.20, 0.02);
    EXPECT_GE(r.held_min, 0.04);
    EXPECT_LE(r.held_max, 0.06);
    EXPECT_NEAR(r.release_rate, 0.20, 0.03);
  }
}

// C5: signs. rho_A < 0 commands less than estimated; rho_gamma < 0 drives the gait backward at
// about -rho / T; rho = 0 leaves the command at the estimate with no drift beyond the noise.
TEST(CompliantControllerTest, SignSemanticsC5) {
  const PositionRun back = RunPositionCompliance(3, -0.05);
  EXPECT_NEAR(back.free_rate, -0.20, 0.02);

  CompliantControllerOptions o = PositionComplianceProfile(16, 1.1);
  o.controls[kAmplitude].rho = -0.1;
  o.slew_rho_at_start = false;
  {
    ComplianceLoop loop(o, 0.0);
    LagModel model(loop, 4);
    RunLag(&loop, &model, 3.0, [&](double, ComplianceLoop& l, LagModel&, const CompliantResult&) {
      EXPECT_LT(l.command(kAmplitude), l.estimate(kAmplitude));
    });
    // Nothing holds the helix open: loosening shrinks it at about rho / T (0.4 rad/s).
    EXPECT_LT(loop.estimate(kAmplitude), 0.5);
  }
  o.controls[kAmplitude].rho = 0.0;
  o.controls[kGamma_cycles].rho = 0.0;
  ComplianceLoop loop(o, 0.0);
  LagModel model(loop, 5);
  RunLag(&loop, &model, 10.0, [&](double, ComplianceLoop& l, LagModel&, const CompliantResult&) {
    EXPECT_EQ(l.command(kGamma_cycles), l.estimate(kGamma_cycles));
    EXPECT_EQ(l.command(kAmplitude), l.estimate(kAmplitude));
  });
  const double drift_gamma = loop.estimate(kGamma_cycles), drift_a = loop.estimate(kAmplitude) - 1.1;
  std::printf("C5 rho = 0: drift over 10 s gamma %.5f cycles, A %.5f rad\n", drift_gamma, drift_a);
  // Only the noise moves a neutral loop: a random walk of the EKF's per-tick error (~5e-4 cycles
  // and ~1e-3 rad for 16 joints at 0.01 rad) times the lag's dt / T = 0.2 over 200 ticks is
  // ~1.5e-3 cycles and ~3e-3 rad; rho = 0.05 would have moved gamma 2 cycles.
  EXPECT_LT(std::abs(drift_gamma), 0.01);
  EXPECT_LT(std::abs(drift_a), 0.02);
}

// An operator change applied at 3 s into a running lag-model loop; every tick of the run is
// checked (the start included: compliance switched on ramps its rho).
struct Transition {
  const char* name;
  bool position_profile;
  std::function<void(CompliantController&)> before;  // at the start (after construction)
  std::function<void(CompliantController&)> change;  // at 3 s
};

struct TransitionOutcome {
  int velocity_limited_ticks = 0;
  int limited_after_change = 0;
  double max_step_rad = 0;
};

TransitionOutcome RunTransition(const Transition& tr, double slew_scale) {
  CompliantControllerOptions o = tr.position_profile ? PositionComplianceProfile(16, 1.0) : CurvatureComplianceProfile(16, 0.2, 1.0);
  for (double& s : o.operator_slew_per_s) s *= slew_scale;
  ComplianceLoop loop(o, 0.0);
  LagModel model(loop, 21);
  model.contact_amplitude_rad = 1.1;
  if (tr.before) tr.before(loop.controller());
  TransitionOutcome out;
  std::vector<double> last(loop.controller().last_joint_command_rad().begin(),
                           loop.controller().last_joint_command_rad().end());
  RunLag(&loop, &model, 6.0, [&](double t, ComplianceLoop& l, LagModel&, const CompliantResult& r) {
    if (r.velocity_limited_joints > 0) ++out.velocity_limited_ticks;
    if (r.velocity_limited_joints > 0 && t > 3.0 + 1e-9) ++out.limited_after_change;
    out.max_step_rad = std::max(out.max_step_rad, MaxStep(l.joints(), last));
    last = l.joints();
    if (std::abs(t - 3.0) < 1e-9) tr.change(l.controller());
  });
  return out;
}

// Changing rho, a manual value, or switching compliance on or off never steps a joint by more
// than the velocity limit times dt, and the limiter never has to act: the operator smoothing
// alone keeps the steps small. The same changes without the smoothing (slew +inf) do step (the
// limiter acts), so each case is large enough to test it; switching compliance off cannot step
// (the command carries on from where it is), so it has no such control.
TEST(CompliantControllerTest, OperatorChangesNeverStepAJoint) {
  const double max_step = JointLimits{}.max_joint_velocity_rad_s * kDt;
  const std::vector<Transition> cases = {
      {"rho_A 0.1 -> 0.5", false, nullptr,
       [](CompliantController& c) { c.SetControl(kAmplitude, {ParameterMode::kCompliant, 0.5, 0}); }},
      {"rho_gamma 0.05 -> -0.05", true, nullptr,
       [](CompliantController& c) { c.SetControl(kGamma_cycles, {ParameterMode::kCompliant, -0.05, 0}); }},
      {"manual nu 0.015 -> 0.03", false, nullptr, [](CompliantController& c) { c.SetManualValue(kNu, 0.03); }},
      {"manual A -> 0.6", false,
       [](CompliantController& c) { c.SetControl(kAmplitude, {ParameterMode::kManual, 0, 0}); },
       [](CompliantController& c) { c.SetManualValue(kAmplitude, 0.6); }},
      {"gamma compliance on (rho -0.05)", false, nullptr,
       [](CompliantController& c) { c.SetControl(kGamma_cycles, {ParameterMode::kCompliant, -0.05, 0}); }},
      {"A compliance on (rho 0.4)", false,
       [](CompliantController& c) { c.SetControl(kAmplitude, {ParameterMode::kManual, 0, 0}); },
       [](CompliantController& c) { c.SetControl(kAmplitude, {ParameterMode::kCompliant, 0.4, 0}); }},
      {"gamma compliance off", true, nullptr,
       [](CompliantController& c) { c.SetControl(kGamma_cycles, {ParameterMode::kManual, 0, 0.2}); }},
      {"A compliance off", false, nullptr,
       [](CompliantController& c) { c.SetControl(kAmplitude, {ParameterMode::kManual, 0, 0}); }},
  };
  for (const Transition& tr : cases) {
    const TransitionOutcome smooth = RunTransition(tr, 1.0);
    EXPECT_EQ(smooth.velocity_limited_ticks, 0) << tr.name;
    EXPECT_LE(smooth.max_step_rad, max_step + 1e-12) << tr.name;
    const TransitionOutcome raw = RunTransition(tr, kInf);
    std::printf("%-32s max joint step %.3f rad (limit %.3f); without smoothing %d limited ticks after it\n", tr.name,
                smooth.max_step_rad, max_step, raw.limited_after_change);
    if (std::string(tr.name).find("off") == std::string::npos) {
      EXPECT_GT(raw.limited_after_change, 0) << tr.name << ": the control case does not step";
    } else {
      EXPECT_EQ(raw.limited_after_change, 0) << tr.name;
    }
  }
}

// The slews end: after a rho change the law is exact again, and a manual value is reached.
TEST(CompliantControllerTest, SlewsReachTheOperatorValueThenTheLawIsExact) {
  CompliantControllerOptions o = CurvatureComplianceProfile();
  CompliantController ctl(o);
  std::vector<double> est = {0.0, 1.1, 0.015}, q(16);
  CompliantResult r = ctl.Update({est, {}, kDt}, q);
  EXPECT_TRUE(r.slewing);  // rho ramps from 0 at start: 0.1 rad at 0.5 rad/s is 4 ticks
  for (int k = 0; k < 3; ++k) r = ctl.Update({est, {}, kDt}, q);
  EXPECT_FALSE(r.slewing);
  EXPECT_EQ(ctl.command()[kAmplitude], 1.1 + 0.1);
  ctl.SetManualValue(kNu, 0.02);  // 0.005 at 0.002 /s: 2.5 s = 50 ticks
  for (int k = 0; k < 49; ++k) ctl.Update({est, {}, kDt}, q);
  EXPECT_LT(ctl.command()[kNu], 0.02);
  r = ctl.Update({est, {}, kDt}, q);
  EXPECT_NEAR(ctl.command()[kNu], 0.02, 1e-15);
  r = ctl.Update({est, {}, kDt}, q);
  EXPECT_FALSE(r.slewing);
  EXPECT_NEAR(ctl.command()[kNu], 0.02, 1e-15);
  // A rho change whose steps do not add up to it exactly in floating point still ends on it:
  // 0.1 -> 0.33 at 0.025 per tick, 10 ticks.
  ctl.SetControl(kAmplitude, {ParameterMode::kCompliant, 0.33, 0});
  for (int k = 0; k < 9; ++k) EXPECT_TRUE(ctl.Update({est, {}, kDt}, q).slewing) << k;
  r = ctl.Update({est, {}, kDt}, q);
  EXPECT_FALSE(r.slewing);
  EXPECT_EQ(ctl.command()[kAmplitude], est[kAmplitude] + 0.33);
}

// The commanded rates for the EKF's mixing: from the last two commands, a manual gamma's is
// omega before and after the first tick, and an automatic phi wrapped by its source through +-pi
// is differentiated unwrapped (no 2 pi / dt spike) with continuous joints.
TEST(CompliantControllerTest, CommandedRatesAreUnwrapped) {
  CompliantController helix(CurvatureComplianceProfile(16, 0.2));
  EXPECT_EQ(helix.commanded_rates_per_s()[kGamma_cycles], 0.2);
  std::vector<double> q(16), est = {0.0, 1.2, 0.015};
  helix.Update({est, {}, kDt}, q);
  EXPECT_NEAR(helix.commanded_rates_per_s()[kGamma_cycles], 0.2, 1e-12);

  CompliantControllerOptions o = PipeBend(3.0);
  o.controls[common::kBendDirection_rad] = {ParameterMode::kAutomatic, 0, 0};
  CompliantController pipe(o);
  std::vector<double> pest(o.initial_command.begin(), o.initial_command.begin() + 7);
  std::vector<double> external(7, 0.0), last(pipe.last_joint_command_rad().begin(), pipe.last_joint_command_rad().end());
  const double roll_rate = 1.0;  // rad/s
  double phi = 3.0 - roll_rate * kDt;  // the first external value is the first command: no offset
  for (int k = 1; k <= 100; ++k) {
    phi += roll_rate * kDt;
    external[common::kBendDirection_rad] = std::remainder(phi, 2 * kPi);  // wraps at +-pi
    const CompliantResult r = pipe.Update({pest, external, kDt}, q);
    ASSERT_NE(r.status, GaitStatus::kNonFinite);
    EXPECT_EQ(r.velocity_limited_joints, 0) << k;
    // The first tick commands the initial value again (rate 0); then the roll rate throughout.
    EXPECT_NEAR(pipe.commanded_rates_per_s()[common::kBendDirection_rad], k == 1 ? 0.0 : roll_rate, 1e-9) << k;
    // |d theta / d phi| <= d_l A_kappa = 0.5: the joints move by at most 0.5 x the roll change.
    EXPECT_LE(MaxStep(q, last), 0.5 * roll_rate * kDt + 1e-9) << k;
    last = q;
  }
}

TEST(CompliantControllerTest, JointLimitsAreAppliedLastAndReported) {
  CompliantControllerOptions o = CurvatureComplianceProfile();
  o.slew_rho_at_start = false;
  CompliantController ctl(o);
  std::vector<double> q(16), est = {0.0, 1.6, 0.015};  // A_cmd = 1.7 > pi/2
  CompliantResult r;
  for (int k = 0; k < 20; ++k) r = ctl.Update({est, {}, kDt}, q);
  EXPECT_EQ(r.status, GaitStatus::kLimited);
  EXPECT_GT(r.angle_limited_joints, 0);
  for (int j = 0; j < 16; ++j) {
    EXPECT_LE(std::abs(q[static_cast<std::size_t>(j)]), kPi / 2);
    if (r.joint_flags[static_cast<std::size_t>(j)] & kJointAngleLimited) {
      EXPECT_EQ(std::abs(q[static_cast<std::size_t>(j)]), kPi / 2);
    }
  }
  EXPECT_EQ(ctl.command()[kAmplitude], est[kAmplitude] + 0.1);  // the law is not clamped: only the joints are
  // A command far from the last joint command is velocity-limited and flagged.
  ctl.Reset(std::vector<double>{0.0, 1.2, 0.015}, std::vector<double>(16, 0.0));
  r = ctl.Update({std::vector<double>{0.0, 1.2, 0.015}, {}, kDt}, q);
  EXPECT_GT(r.velocity_limited_joints, 0);
  EXPECT_LE(MaxStep(q, std::vector<double>(16, 0.0)), JointLimits{}.max_joint_velocity_rad_s * kDt + 1e-12);
}

TEST(CompliantControllerTest, BadTicksReturnAStatusAndChangeNothing) {
  CompliantController ctl(PositionComplianceProfile());
  std::vector<double> q(16), est = {0.1, 1.1, 0.015};
  ctl.Update({est, {}, kDt}, q);
  const std::vector<double> before_cmd(ctl.command().begin(), ctl.command().end());
  const std::vector<double> before_q = q;
  const auto expect = [&](const CompliantInput& in, GaitStatus s) {
    std::vector<double> out(16, 9.0);
    EXPECT_EQ(ctl.Update(in, out).status, s);
    EXPECT_EQ(out, before_q);
    EXPECT_EQ(std::vector<double>(ctl.command().begin(), ctl.command().end()), before_cmd);
  };
  expect({est, {}, 0.0}, GaitStatus::kBadTimeStep);
  expect({est, {}, -kDt}, GaitStatus::kBadTimeStep);
  expect({est, {}, kNaN}, GaitStatus::kBadTimeStep);
  expect({est, {}, 0.6}, GaitStatus::kBadTimeStep);
  expect({std::vector<double>{0.1, 1.1}, {}, kDt}, GaitStatus::kWrongSize);
  expect({est, std::vector<double>(2, 0.0), kDt}, GaitStatus::kWrongSize);
  expect({std::vector<double>{kNaN, 1.1, 0.015}, {}, kDt}, GaitStatus::kNonFinite);
  // A manual parameter's estimate is not used, so its NaN does not matter.
  EXPECT_NE(ctl.Update({std::vector<double>{0.1, 1.1, kNaN}, {}, kDt}, q).status, GaitStatus::kNonFinite);
  std::vector<double> short_out(15);
  EXPECT_EQ(ctl.Update({est, {}, kDt}, short_out).status, GaitStatus::kWrongSize);
  // Automatic without external values.
  ctl.SetControl(kNu, {ParameterMode::kAutomatic, 0, 0});
  EXPECT_EQ(ctl.Update({est, {}, kDt}, q).status, GaitStatus::kWrongSize);
}

TEST(CompliantControllerTest, BadOptionsAndOperatorInputThrowNamingThem) {
  const auto expect_throw = [](const std::function<void()>& f, const std::string& needle) {
    try {
      f();
      ADD_FAILURE() << "no throw for " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  CompliantControllerOptions o = PositionComplianceProfile();
  o.controls[1].rho = kNaN;
  expect_throw([&] { CompliantController c(o); }, "controls[1].rho");
  o = PositionComplianceProfile();
  o.operator_slew_per_s[2] = 0;
  expect_throw([&] { CompliantController c(o); }, "operator_slew_per_s[2] = 0");
  o = PositionComplianceProfile();
  o.initial_command[0] = kInf;
  expect_throw([&] { CompliantController c(o); }, "initial_command[0]");
  o = PositionComplianceProfile();
  o.limits.max_joint_angle_rad = 4.0;
  expect_throw([&] { CompliantController c(o); }, "CompliantControllerOptions::limits.max_joint_angle_rad = 4");
  o = PositionComplianceProfile();
  o.max_time_step_s = 0;
  expect_throw([&] { CompliantController c(o); }, "max_time_step_s");
  o = PositionComplianceProfile();
  o.gait.joint_count = 65;
  expect_throw([&] { CompliantController c(o); }, "joint_count");

  CompliantController ctl(PositionComplianceProfile());
  expect_throw([&] { ctl.SetControl(3, {}); }, "parameter 3 is outside [0, 2]");
  expect_throw([&] { ctl.SetControl(0, {ParameterMode::kCompliant, kInf, 0}); }, "control.rho = inf is not finite (parameter 0)");
  expect_throw([&] { ctl.SetManualValue(0, 1.0); }, "is compliant, not manual");
  expect_throw([&] { ctl.SetManualValue(2, kNaN); }, "not finite");
  expect_throw([&] { ctl.Reset(std::vector<double>(2, 0.0), std::vector<double>(16, 0.0)); }, "parameter_count 3");
  EXPECT_EQ(ctl.state().controls[0].rho, 0.05);  // a rejected change leaves the state
}

// Update(), SetControl() and SetManualValue() allocate nothing: 16, 32 and 64 joints, every
// mode, slews, clamps and bad ticks.
TEST(CompliantControllerTest, UpdateDoesNotAllocate) {
  for (int m : {16, 32, 64}) {
    CompliantController ctl(PositionComplianceProfile(m));
    std::vector<double> q(static_cast<std::size_t>(m)), est = {0.0, 1.1, 0.015}, ext(3, 0.0);
    snake::testing::LimitMalloc guard;
    for (int k = 0; k < 100; ++k) {
      est[0] += 0.01;
      if (k == 20) ctl.SetControl(kAmplitude, {ParameterMode::kCompliant, 0.6, 0});  // angle clamps
      if (k == 40) ctl.SetControl(kGamma_cycles, {ParameterMode::kManual, 0, 0.2});
      if (k == 50) ctl.SetManualValue(kNu, 0.03);
      if (k == 60) ctl.SetControl(kNu, {ParameterMode::kAutomatic, 0, 0});
      const CompliantResult r = ctl.Update({est, ext, kDt}, q);
      EXPECT_TRUE(r.status == GaitStatus::kOk || r.status == GaitStatus::kLimited);
    }
    ctl.Update({est, ext, kNaN}, q);
    ctl.Update({std::vector<double>{}, ext, kDt}, q);
    EXPECT_EQ(guard.allocations(), 0) << m;
  }
}

}  // namespace
}  // namespace snake::gaits
