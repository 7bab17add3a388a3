// Online spring-stiffness calibration: convergence on exact synthetic SEA signals, tracking a
// 50 % softening, holding without excitation, the dynamic gate, sample-rate independence, bad
// input with counted reasons, no allocation, and closed loop against the emulator (vcan_sim)
// with its spring-softening fault: the torque estimate within 10 % of the true spring torque.
#include "snake/estimators/spring_stiffness.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <limits>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "snake/common/random.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/module.h"

namespace snake::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = std::numbers::pi;

SpringStiffnessOptions OneModule() {
  SpringStiffnessOptions o;
  o.num_modules = 1;
  return o;
}

/// Exact signals of the motor side of the SEA (spec 3.3) for a motion given analytically:
/// deflection d(t) and motor angle g(t) with their derivatives, and the current that makes the
/// equation K_I I = k d + b_s d' + b_m g' + J g'' hold.
struct Synthetic {
  std::function<double(double)> k = [](double) { return 5.0; };
  double deflection_amp = 0.2, deflection_bias = 0.05, motor_amp = 0.4, freq_hz = 0.5;
  SpringStiffnessOptions o = OneModule();

  SpringSample At(double t) const {
    const double w = 2 * kPi * freq_hz;
    const double d = deflection_bias + deflection_amp * std::sin(w * t);
    const double dd = deflection_amp * w * std::cos(w * t);
    const double g = motor_amp * std::sin(w * t + 0.3);
    const double gd = motor_amp * w * std::cos(w * t + 0.3);
    const double gdd = -motor_amp * w * w * std::sin(w * t + 0.3);
    const double torque = k(t) * d + o.spring_damping_Nms_per_rad * dd + o.motor_damping_Nms_per_rad * gd +
                          o.reflected_inertia_kgm2 * gdd;
    return {t, d, g, torque / o.motor_torque_per_amp_Nm_per_A};
  }
};

void Feed(SpringStiffnessEstimator* dut, const Synthetic& s, double t0, double t1, double dt) {
  for (double t = t0; t < t1 - 1e-12; t += dt) dut->Update(0, s.At(t));
}

// From a prior of 8 N*m/rad, the estimate converges to a true 5 N*m/rad on exact signals: the
// filtered regression is exact, so only the filters' start-up transient limits it.
TEST(SpringStiffnessTest, ConvergesOnExactSignals) {
  Synthetic s;
  SpringStiffnessEstimator dut(s.o);
  Feed(&dut, s, 0, 20, 1e-3);
  EXPECT_NEAR(dut.estimate(0).stiffness_Nm_per_rad, 5.0, 0.02);
  EXPECT_LT(dut.estimate(0).stiffness_sigma_Nm_per_rad, 0.5 * s.o.initial_stiffness_sigma_Nm_per_rad);
  // Held: the first second (filters settling), and the phases where inertia and damping are
  // more than 20 % of the motor torque or the deflection is small.
  EXPECT_EQ(dut.count(SpringStatus::kHeldSettling), 999u);
  EXPECT_GT(dut.count(SpringStatus::kOk), 3000u);
  EXPECT_GT(dut.count(SpringStatus::kHeldDynamic), 1000u);
  // The torque estimate of the last sample is k_hat (delta - delta_0).
  const SpringSample last = s.At(20 - 1e-3);
  EXPECT_NEAR(dut.estimate(0).torque_Nm, dut.estimate(0).stiffness_Nm_per_rad * last.deflection_rad, 1e-6);
}

// A deflection offset delta_0 is taken off before the regression.
TEST(SpringStiffnessTest, DeflectionOffset) {
  Synthetic s;
  s.deflection_bias = 0.1;  // true deflection = 0.05 + offset of 0.05 rad
  const double offset = 0.05;
  Synthetic truth = s;
  truth.deflection_bias = 0.05;
  // Current from the true (offset-free) deflection, deflection reported with the offset.
  SpringStiffnessEstimator dut(s.o);
  dut.set_deflection_offset(0, offset);
  for (double t = 0; t < 20; t += 1e-3) {
    SpringSample x = truth.At(t);
    x.deflection_rad += offset;
    dut.Update(0, x);
  }
  EXPECT_NEAR(dut.estimate(0).stiffness_Nm_per_rad, 5.0, 0.02);
}

// Softening by 50 % over 60 s (the emulator's fault; real springs take far longer) under the
// same torque profile, so the deflection grows as the spring softens: the estimate follows
// with a small lag and settles on the new value.
TEST(SpringStiffnessTest, TracksFiftyPercentSoftening) {
  const SpringStiffnessOptions o = OneModule();
  auto k = [](double t) { return 8.0 * (1.0 - 0.5 * std::clamp((t - 10.0) / 60.0, 0.0, 1.0)); };
  auto k_rate = [](double t) { return (t > 10 && t < 70) ? -4.0 / 60.0 : 0.0; };
  SpringStiffnessEstimator dut(o);
  double worst_during = 0;
  const double w = 2 * kPi * 0.5;
  for (int i = 0; i < 20000; ++i) {  // 100 s at 200 Hz
    const double t = i * 5e-3;
    // Spring torque 8 (0.05 + 0.2 sin wt); deflection = torque / k(t).
    const double tau = 8.0 * (0.05 + 0.2 * std::sin(w * t)), tau_rate = 8.0 * 0.2 * w * std::cos(w * t);
    const double d = tau / k(t), dd = tau_rate / k(t) - tau * k_rate(t) / (k(t) * k(t));
    const double g = 0.4 * std::sin(w * t + 0.3), gd = 0.4 * w * std::cos(w * t + 0.3);
    const double gdd = -0.4 * w * w * std::sin(w * t + 0.3);
    const double motor = tau + o.spring_damping_Nms_per_rad * dd + o.motor_damping_Nms_per_rad * gd +
                         o.reflected_inertia_kgm2 * gdd;
    dut.Update(0, {t, d, g, motor / o.motor_torque_per_amp_Nm_per_A});
    if (t > 5) worst_during = std::max(worst_during, std::abs(dut.estimate(0).stiffness_Nm_per_rad / k(t) - 1));
  }
  EXPECT_LT(worst_during, 0.03);
  EXPECT_NEAR(dut.estimate(0).stiffness_Nm_per_rad, 4.0, 0.02);
}

// Without excitation (deflection below min_deflection_rad, noisy current) the estimate does not
// move, the variance stays capped, and the held samples are counted.
TEST(SpringStiffnessTest, HoldsWithoutExcitation) {
  Synthetic s;
  SpringStiffnessEstimator dut(s.o);
  Feed(&dut, s, 0, 10, 1e-3);
  const double k = dut.estimate(0).stiffness_Nm_per_rad;
  const uint64_t updates = dut.estimate(0).updates;
  Rng rng(21);
  uint64_t held_before = 0;
  for (int i = 1; i <= 300000; ++i) {  // 300 s at rest with 5 mA current noise
    const double t = 10 + i * 1e-3;
    const SpringStatus st = dut.Update(0, {t, 0.01 + rng.Normal(0, 5e-4), 0.3, rng.Normal(0, 0.005)});
    // The step from motion to rest is a transient the filters take a second to forget; it must
    // not update k_s either (it is held as dynamic or not excited).
    ASSERT_NE(st, SpringStatus::kOk) << i;
    if (i < 1000) {
      held_before = dut.count(SpringStatus::kHeldNotExcited);
    } else {
      ASSERT_EQ(st, SpringStatus::kHeldNotExcited) << i;
    }
  }
  EXPECT_EQ(dut.estimate(0).stiffness_Nm_per_rad, k);
  EXPECT_EQ(dut.estimate(0).updates, updates);
  EXPECT_FALSE(dut.estimate(0).excited);
  EXPECT_EQ(dut.count(SpringStatus::kHeldNotExcited) - held_before, 300000u - 999u);
  EXPECT_NEAR(dut.estimate(0).stiffness_sigma_Nm_per_rad,
              s.o.max_sigma_factor * s.o.initial_stiffness_sigma_Nm_per_rad, 1e-9);
  // Excitation again: it updates, and from the held value.
  Feed(&dut, s, 311, 330, 1e-3);
  EXPECT_NEAR(dut.estimate(0).stiffness_Nm_per_rad, 5.0, 0.02);
}

// Fast motion where the estimator's inertia is 50 % low (the signals' J is 1.5 x nominal):
// after converging on slow motion, 30 s at 4 Hz, where the inertial torque is as large as the
// spring's. The gate holds nearly all of those samples and the estimate stays put; without the
// gate the inertia error drags it far off.
TEST(SpringStiffnessTest, DynamicMotionIsHeld) {
  Synthetic slow;
  slow.o.reflected_inertia_kgm2 *= 1.5;  // the signals' true inertia
  Synthetic fast = slow;
  fast.freq_hz = 4.0;
  SpringStiffnessOptions open = OneModule();
  open.max_dynamic_fraction = 1e9;
  SpringStiffnessEstimator gated(OneModule()), ungated(open);  // both believe the nominal J
  for (SpringStiffnessEstimator* dut : {&gated, &ungated}) Feed(dut, slow, 0, 30, 1e-3);
  const double k_gated = gated.estimate(0).stiffness_Nm_per_rad;
  const double k_ungated = ungated.estimate(0).stiffness_Nm_per_rad;
  EXPECT_NEAR(k_gated, 5.0, 0.25);
  const uint64_t dynamic_before = gated.count(SpringStatus::kHeldDynamic);
  for (SpringStiffnessEstimator* dut : {&gated, &ungated}) Feed(dut, fast, 30, 60, 1e-3);
  EXPECT_GT(gated.count(SpringStatus::kHeldDynamic) - dynamic_before, 27000u);  // of 30000
  EXPECT_EQ(ungated.count(SpringStatus::kHeldDynamic), 0u);
  EXPECT_LT(std::abs(gated.estimate(0).stiffness_Nm_per_rad - k_gated), 0.1 * 5.0);
  EXPECT_GT(std::abs(ungated.estimate(0).stiffness_Nm_per_rad - k_ungated), 0.3 * 5.0);
}

// The motor-still gate (stiction heuristic), when enabled, holds while the motor does not turn.
TEST(SpringStiffnessTest, MotorStillGate) {
  SpringStiffnessOptions o = OneModule();
  o.min_motor_rate_rad_s = 0.1;
  SpringStiffnessEstimator dut(o);
  for (int i = 0; i < 5000; ++i) dut.Update(0, {i * 1e-3, 0.2, 0.5, 8.0 * 0.2 / o.motor_torque_per_amp_Nm_per_A});
  EXPECT_EQ(dut.count(SpringStatus::kHeldMotorStill), 4000u);  // all but init and settling
  EXPECT_EQ(dut.count(SpringStatus::kOk), 0u);
}

// The tracking speed does not depend on the host's sample rate (1 kHz, 100 Hz, irregular).
TEST(SpringStiffnessTest, SampleRateIndependent) {
  Synthetic s;
  auto after = [&](int kind, double seconds) {
    SpringStiffnessEstimator dut(s.o);
    Rng rng(8);
    for (double t = 0; t < seconds;) {
      dut.Update(0, s.At(t));
      t += kind == 0 ? 1e-3 : kind == 1 ? 1e-2 : rng.Uniform(3e-3, 12e-3);
    }
    return dut.estimate(0).stiffness_Nm_per_rad;
  };
  const double fast = after(0, 2.0);
  ASSERT_GT(fast, 5.05);  // still converging after 2 s
  EXPECT_NEAR(after(1, 2.0), fast, 0.15 * (8.0 - fast));
  EXPECT_NEAR(after(2, 2.0), fast, 0.15 * (8.0 - fast));
}

TEST(SpringStiffnessTest, BadInputIsRejectedAndCounted) {
  SpringStiffnessOptions o = OneModule();
  o.num_modules = 2;
  SpringStiffnessEstimator dut(o);
  Synthetic s;
  EXPECT_EQ(dut.Update(0, s.At(0)), SpringStatus::kInitialized);
  for (int i = 1; i < 3000; ++i) dut.Update(0, s.At(i * 1e-3));
  const SpringEstimate before = dut.estimate(0);
  SpringSample bad = s.At(3.0);
  bad.motor_current_A = kNaN;
  EXPECT_EQ(dut.Update(0, bad), SpringStatus::kRejectedNaN);
  bad = s.At(3.0);
  bad.deflection_rad = INFINITY;
  EXPECT_EQ(dut.Update(0, bad), SpringStatus::kRejectedNaN);
  bad = s.At(3.0);
  bad.time_s = kNaN;
  EXPECT_EQ(dut.Update(0, bad), SpringStatus::kRejectedNaN);
  bad = s.At(3.0);
  bad.motor_angle_rad = -INFINITY;
  EXPECT_EQ(dut.Update(0, bad), SpringStatus::kRejectedNaN);
  EXPECT_EQ(dut.Update(0, s.At(2.999)), SpringStatus::kRejectedDuplicateTimestamp);
  EXPECT_EQ(dut.Update(0, s.At(2.5)), SpringStatus::kRejectedDt);
  EXPECT_EQ(dut.Update(7, s.At(3.0)), SpringStatus::kRejectedModule);
  const SpringSample one[1] = {s.At(3.0)};
  EXPECT_EQ(dut.Update(one), 0u);
  EXPECT_EQ(dut.estimate(0).stiffness_Nm_per_rad, before.stiffness_Nm_per_rad);
  EXPECT_EQ(dut.estimate(0).stiffness_sigma_Nm_per_rad, before.stiffness_sigma_Nm_per_rad);
  EXPECT_EQ(dut.count(SpringStatus::kRejectedNaN), 4u);
  EXPECT_EQ(dut.count(0, SpringStatus::kRejectedNaN), 4u);
  EXPECT_EQ(dut.count(SpringStatus::kRejectedDuplicateTimestamp), 1u);
  EXPECT_EQ(dut.count(SpringStatus::kRejectedDt), 1u);
  EXPECT_EQ(dut.count(SpringStatus::kRejectedModule), 1u);
  EXPECT_EQ(dut.count(SpringStatus::kRejectedSpanSize), 1u);
  EXPECT_EQ(dut.count(1, SpringStatus::kRejectedNaN), 0u);
  EXPECT_EQ(dut.last_status(0), SpringStatus::kRejectedDt);
  EXPECT_TRUE(Accepted(dut.Update(0, s.At(3.0))));
  EXPECT_EQ(ToString(SpringStatus::kHeldNotExcited), "held: not excited (deflection too small)");
}

// A gap restarts the filters (kRestarted, then settling) but keeps the stiffness.
TEST(SpringStiffnessTest, GapRestartsTheFiltersOnly) {
  Synthetic s;
  SpringStiffnessEstimator dut(s.o);
  Feed(&dut, s, 0, 10, 1e-3);
  const double k = dut.estimate(0).stiffness_Nm_per_rad;
  EXPECT_EQ(dut.Update(0, s.At(11.0)), SpringStatus::kRestarted);
  EXPECT_EQ(dut.estimate(0).stiffness_Nm_per_rad, k);
  EXPECT_EQ(dut.Update(0, s.At(11.001)), SpringStatus::kHeldSettling);
  EXPECT_EQ(dut.estimate(0).stiffness_Nm_per_rad, k);
  Feed(&dut, s, 11.002, 30, 1e-3);
  EXPECT_NEAR(dut.estimate(0).stiffness_Nm_per_rad, 5.0, 0.02);
  EXPECT_EQ(dut.count(SpringStatus::kRestarted), 1u);
}

TEST(SpringStiffnessTest, OptionsAreChecked) {
  SpringStiffnessOptions o;
  o.num_modules = 0;
  EXPECT_THROW(SpringStiffnessEstimator{o}, std::invalid_argument);
  o = {};
  o.initial_stiffness_Nm_per_rad = 50;
  EXPECT_THROW(SpringStiffnessEstimator{o}, std::invalid_argument);
  o = {};
  o.filter_cutoff_hz = 0;
  EXPECT_THROW(SpringStiffnessEstimator{o}, std::invalid_argument);
}

TEST(SpringStiffnessTest, UpdateDoesNotAllocate) {
  SpringStiffnessEstimator dut(SpringStiffnessOptions{});
  Synthetic s;
  std::vector<SpringSample> samples(16);
  {
    testing::LimitMalloc guard;
    for (int k = 0; k < 2000; ++k) {
      for (size_t i = 0; i < samples.size(); ++i) samples[i] = s.At(k * 1e-3);
      if (k == 1500) samples[2].motor_current_A = kNaN;
      if (k == 1600) samples[3].time_s -= 1;
      dut.Update(samples);
    }
    EXPECT_EQ(guard.allocations(), 0);
  }
  EXPECT_EQ(dut.count(SpringStatus::kRejectedNaN), 1u);
  EXPECT_EQ(dut.count(SpringStatus::kRejectedDt), 1u);
}

// Ground truth: one emulated module (vcan_sim: voltage-driven motor, firmware with its default
// gains and k_s = 8, 14-bit encoders with 0.5 mrad jitter, 5 mA current noise) pushing against
// a compliant environment (6 N*m/rad, 0.5 N*m*s/rad) on a 0.3 Hz position sine. The spring
// softens by 50 % from t = 20 s over 60 s (the emulator's fault), then the module rests for
// 40 s (position 0: no deflection) and moves again until 180 s. The estimator sees the
// reported deflection, motor angle and current every `period_ticks` ms.
struct SofteningRun {
  double worst_k = 0;                // max |k_hat / k - 1| from 15 s on, while moving
  double worst_window = 0;           // max over 10 s windows of RMS(tau_hat - tau) / RMS(tau)
  double worst_firmware_window = 0;  // the same for the firmware's fixed k_s = 8
  double final_k = 0;
  bool held_at_rest = true;          // k_hat did not change between 105 and 140 s
  uint64_t not_excited_at_rest = 0;  // samples counted not excited between 105 and 140 s
  uint64_t updates = 0;
};

SofteningRun RunSofteningModule(int period_ticks) {
  vcan_sim::ModuleConfig cfg;
  vcan_sim::ModuleIdentity id;
  id.serial = 0x77;
  vcan_sim::Module module(cfg, id, 19);
  vcan_sim::ModuleFaults faults;
  faults.softening_fraction = 0.5;
  faults.softening_start_s = 20;
  faults.softening_time_s = 60;
  module.SetFaults(faults);
  SpringStiffnessEstimator dut(OneModule());

  constexpr double kEnvStiffness = 6.0, kEnvDamping = 0.5, kDt = 1e-3;
  auto command_at = [](double t) { return (t > 100 && t < 140) ? 0.0 : 0.6 * std::sin(2 * kPi * 0.3 * t); };
  SofteningRun r;
  double now = 0;
  double window_err = 0, window_true = 0, window_firmware = 0;
  double held_k = 0;
  uint64_t not_excited_at_105 = 0;
  for (int tick = 0; tick < 180000; ++tick) {
    if (tick % 10 == 0) {
      vcan_sim::CommandUpdate u;
      u.has_position = true;
      u.position_rad = command_at(now);
      EXPECT_TRUE(module.SubmitCommand(u));
    }
    module.Tick(now, kDt, vcan_sim::ImuTruth{});
    if (tick % period_ticks == 0) {
      const vcan_sim::FeedbackSnapshot fb = module.snapshot();
      const SpringStatus st =
          dut.Update(0, {now, fb.status.deflection_rad, fb.status.motor_rad, fb.readings.current_A});
      EXPECT_TRUE(Accepted(st)) << ToString(st);
      // The plant's state at the sensors' sampling time (before this tick's physics).
      const double true_k = module.plant().params().spring_constant_Nm_rad;
      const double true_tau = module.plant().state().spring_torque_Nm;
      const SpringEstimate& e = dut.estimate(0);
      if (now >= 15 && (now < 100 || now > 145)) {
        r.worst_k = std::max(r.worst_k, std::abs(e.stiffness_Nm_per_rad / true_k - 1));
        window_err += std::pow(e.torque_Nm - true_tau, 2);
        window_firmware += std::pow(fb.status.torque_Nm - true_tau, 2);
        window_true += true_tau * true_tau;
      }
      if (tick % 10000 == 0 && window_true > 0) {  // every 10 s
        r.worst_window = std::max(r.worst_window, std::sqrt(window_err / window_true));
        r.worst_firmware_window = std::max(r.worst_firmware_window, std::sqrt(window_firmware / window_true));
        window_err = window_true = window_firmware = 0;
      }
      if (tick == 105000) {
        held_k = e.stiffness_Nm_per_rad;
        not_excited_at_105 = dut.count(SpringStatus::kHeldNotExcited);
      }
      if (tick > 105000 && tick < 140000 && e.stiffness_Nm_per_rad != held_k) r.held_at_rest = false;
      if (tick == 140000) r.not_excited_at_rest = dut.count(SpringStatus::kHeldNotExcited) - not_excited_at_105;
    }
    const vcan_sim::SeaState& s = module.plant().state();
    module.StepPhysics(-kEnvStiffness * s.output_rad - kEnvDamping * s.output_rate_rad_s, kDt, now);
    now += kDt;
  }
  EXPECT_NEAR(module.plant().params().spring_constant_Nm_rad, 4.0, 1e-9);
  r.final_k = dut.estimate(0).stiffness_Nm_per_rad;
  r.updates = dut.count(SpringStatus::kOk);
  std::printf("feedback every %d ms: stiffness error max %.2f %%, torque error max %.2f %% (RMS per 10 s; "
              "firmware's fixed k_s %.0f %%), final k %.3f (true 4), %llu updates\n",
              period_ticks, 100 * r.worst_k, 100 * r.worst_window, 100 * r.worst_firmware_window, r.final_k,
              static_cast<unsigned long long>(r.updates));
  return r;
}

// At 1 kHz feedback: the stiffness within 3 % through the whole softening, the torque within
// 10 % (the thesis's target) where the firmware's fixed k_s is off by more than 50 %, and at
// rest the estimate holds and the samples are counted not excited.
TEST(SpringStiffnessTest, TracksTheEmulatorsSofteningSpringAt1kHz) {
  const SofteningRun r = RunSofteningModule(1);
  EXPECT_LT(r.worst_k, 0.03);
  EXPECT_LT(r.worst_window, 0.10);
  EXPECT_GT(r.worst_firmware_window, 0.5);
  EXPECT_NEAR(r.final_k, 4.0, 0.04);
  EXPECT_TRUE(r.held_at_rest);
  EXPECT_GT(r.not_excited_at_rest, 34000u);  // of 35000 samples
}

// At the host's 200 Hz the stiffness error grows to a few per cent (at 1 kHz it is gone; most
// likely the firmware's fast torque-loop activity in current and angles, sampled without an
// anti-alias filter, folding into the estimator's band). The torque estimate still meets 10 %.
TEST(SpringStiffnessTest, TracksTheEmulatorsSofteningSpringAt200Hz) {
  const SofteningRun r = RunSofteningModule(5);
  EXPECT_LT(r.worst_k, 0.08);
  EXPECT_LT(r.worst_window, 0.10);
  EXPECT_GT(r.worst_firmware_window, 0.5);
  EXPECT_NEAR(r.final_k, 4.0, 0.25);
  EXPECT_TRUE(r.held_at_rest);
  EXPECT_GT(r.not_excited_at_rest, 6800u);  // of 7000 samples
}

}  // namespace
}  // namespace snake::estimators
