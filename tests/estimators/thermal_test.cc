// The host's winding-temperature estimator: the spec's numbered thermal cases (T19-T21, T23,
// thesis_sea_control.md 12.5) with the placeholder parameters, the Kalman filter's behaviour
// with a noisy sensor, bad input with counted reasons, no allocation, and a closed-loop run
// against the emulator's three-node "true" plant (vcan_sim) as ground truth.
#include "snake/estimators/thermal.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "snake/common/random.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/chain.h"

namespace snake::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Spec 12.5: R_w 69.9, R_wh 4, C_w 2, R_hs 6, C_h 20, T_s = 30 degC constant, alpha = 0.
ThermalOptions SpecOptions(double alpha = 0) {
  ThermalOptions o;
  o.num_modules = 1;
  o.copper_coefficient_per_K = alpha;
  return o;
}

/// Runs `seconds` at 1 kHz with a constant current and sensor reading; returns the winding.
double Heat(ThermalEstimator* dut, double* t, double current_A, double seconds, double sensor_C = 30.0) {
  const int n = static_cast<int>(std::lround(seconds / 1e-3));
  for (int i = 0; i < n; ++i) {
    *t += 1e-3;
    EXPECT_EQ(dut->Update(0, {*t, current_A, sensor_C}), ThermalStatus::kOk);
  }
  return dut->estimate(0).winding_C;
}

ThermalEstimator Started(const ThermalOptions& o, double* t) {
  ThermalEstimator dut(o);
  *t = 0;
  EXPECT_EQ(dut.Update(0, {0.0, 0.0, 30.0}), ThermalStatus::kInitialized);
  return dut;
}

// T19: steady states T_s + P (R_wh + R_hs) and T_s + P R_hs, and the 600 s simulation. The
// sensor node is a filter state here, but a constant reading equal to it leaves it unchanged,
// so the spec's numbers apply exactly.
TEST(ThermalEstimatorTest, SteadyStateT19) {
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(), &t);
  Heat(&dut, &t, 0.3, 600);
  EXPECT_NEAR(dut.estimate(0).power_W, 6.2910, 1e-4);
  EXPECT_NEAR(dut.estimate(0).winding_C, 92.45, 0.05);
  EXPECT_NEAR(dut.estimate(0).housing_C, 67.31, 0.05);
  Heat(&dut, &t, 0.3, 5000);
  EXPECT_NEAR(dut.estimate(0).winding_C, 92.910, 0.005);
  EXPECT_NEAR(dut.estimate(0).housing_C, 67.746, 0.005);
  EXPECT_NEAR(dut.estimate(0).sensor_C, 30.0, 1e-9);

  ThermalEstimator low = Started(SpecOptions(), &t);
  Heat(&low, &t, 0.2, 5600);
  EXPECT_NEAR(low.estimate(0).power_W, 2.7960, 1e-4);
  EXPECT_NEAR(low.estimate(0).winding_C, 57.960, 0.005);
  EXPECT_NEAR(low.estimate(0).housing_C, 46.776, 0.005);
}

// T20: the 0.3 A step from equilibrium and the initial slope P / C_w.
TEST(ThermalEstimatorTest, StepResponseT20) {
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(), &t);
  Heat(&dut, &t, 0.3, 1e-3);
  EXPECT_NEAR((dut.estimate(0).winding_C - 30.0) / 1e-3, 3.1455, 1e-3);
  dut = Started(SpecOptions(), &t);
  EXPECT_NEAR(Heat(&dut, &t, 0.3, 1), 32.96, 0.05);
  EXPECT_NEAR(Heat(&dut, &t, 0.3, 9), 48.39, 0.05);
  EXPECT_NEAR(Heat(&dut, &t, 0.3, 50), 65.87, 0.05);
}

// T20's time constants, from the response: after the fast mode (7.23 s) has gone, the distance
// to the steady state decays as exp(-t / 132.77 s).
TEST(ThermalEstimatorTest, SlowTimeConstantT20) {
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(), &t);
  const double a = Heat(&dut, &t, 0.3, 100) - 92.910;
  const double b = Heat(&dut, &t, 0.3, 100) - 92.910;
  EXPECT_NEAR(100.0 / std::log(a / b), 132.77, 0.5);
}

// T21: the copper coefficient raises the 0.3 A steady state to 116.86 degC (P = 8.686 W).
TEST(ThermalEstimatorTest, CopperCoefficientT21) {
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(0.00393), &t);
  Heat(&dut, &t, 0.3, 8000);
  EXPECT_NEAR(dut.estimate(0).winding_C, 116.86, 0.05);
  EXPECT_NEAR(dut.estimate(0).power_W, 8.686, 0.005);
  EXPECT_DOUBLE_EQ(ThermalOptions{}.copper_coefficient_per_K, 0.00393);  // the default
}

// T23: PWM/current limit 1.0 at 80, 0.5 at 92.5, 0 at 101 degC.
TEST(ThermalEstimatorTest, DeratingT23) {
  EXPECT_DOUBLE_EQ(ThermalEstimator::Derating(80, 85, 100), 1.0);
  EXPECT_DOUBLE_EQ(ThermalEstimator::Derating(92.5, 85, 100), 0.5);
  EXPECT_DOUBLE_EQ(ThermalEstimator::Derating(101, 85, 100), 0.0);
}

// Levels and derating through a heat-up and cool-down: warning from 85, over-temperature at
// 100 (derating 0), held until the winding is below clear_C = 80 (hysteresis).
TEST(ThermalEstimatorTest, LevelsWithHysteresis) {
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(0.00393), &t);
  EXPECT_EQ(dut.estimate(0).level, ThermalLevel::kNormal);
  EXPECT_DOUBLE_EQ(dut.estimate(0).derating, 1.0);
  bool saw_warning = false;
  double warning_derating_checked = 0;
  while (dut.estimate(0).level != ThermalLevel::kOverTemperature && t < 600) {
    Heat(&dut, &t, 0.45, 0.01);
    const ThermalEstimate& e = dut.estimate(0);
    if (e.winding_C < 85) {
      EXPECT_EQ(e.level, ThermalLevel::kNormal);
      EXPECT_DOUBLE_EQ(e.derating, 1.0);
    } else if (e.winding_C < 100) {
      EXPECT_EQ(e.level, ThermalLevel::kWarning);
      EXPECT_NEAR(e.derating, (100 - e.winding_C) / 15, 1e-12);
      saw_warning = true;
      ++warning_derating_checked;
    }
  }
  ASSERT_TRUE(saw_warning);
  EXPECT_GT(warning_derating_checked, 10);
  ASSERT_EQ(dut.estimate(0).level, ThermalLevel::kOverTemperature);
  EXPECT_DOUBLE_EQ(dut.estimate(0).derating, 0.0);
  EXPECT_EQ(dut.MaxLevel(), ThermalLevel::kOverTemperature);
  EXPECT_DOUBLE_EQ(dut.MinDerating(), 0.0);
  // Cooling: still over-temperature (derating 0) between 100 and 80, normal below 80.
  bool checked_latch = false;
  while (dut.estimate(0).winding_C >= 80 && t < 2000) {
    Heat(&dut, &t, 0.0, 0.01);
    if (dut.estimate(0).winding_C >= 80 && dut.estimate(0).winding_C < 90) {
      EXPECT_EQ(dut.estimate(0).level, ThermalLevel::kOverTemperature);
      EXPECT_DOUBLE_EQ(dut.estimate(0).derating, 0.0);
      checked_latch = true;
    }
  }
  EXPECT_TRUE(checked_latch);
  EXPECT_EQ(dut.estimate(0).level, ThermalLevel::kNormal);
  EXPECT_DOUBLE_EQ(dut.estimate(0).derating, 1.0);
}

// The derating margin derates on T_w + 2 sigma: earlier than on the estimate alone.
TEST(ThermalEstimatorTest, SigmaMarginDeratesEarlier) {
  ThermalOptions o = SpecOptions(0.00393);
  ThermalOptions m = o;
  m.derate_sigma_margin = 2.0;
  double t = 0, tm = 0;
  ThermalEstimator plain = Started(o, &t);
  ThermalEstimator margin = Started(m, &tm);
  Heat(&plain, &t, 0.4, 30);
  Heat(&margin, &tm, 0.4, 30);
  const ThermalEstimate& e = margin.estimate(0);
  ASSERT_GT(e.winding_C + 2 * e.winding_sigma_K, 85);
  ASSERT_LT(e.winding_C + 2 * e.winding_sigma_K, 100);
  EXPECT_NEAR(plain.estimate(0).winding_C, e.winding_C, 1e-12);
  EXPECT_NEAR(e.derating, (100 - e.winding_C - 2 * e.winding_sigma_K) / 15, 1e-12);
  EXPECT_LT(e.derating, plain.estimate(0).derating);
}

// A noisy, quantised sensor (the emulator's 0.1 K noise, 0.0625 K steps): the filtered sensor
// node is quieter than the reading, the steady state is still T19's, and the winding sigma is
// larger while heating than at rest.
TEST(ThermalEstimatorTest, NoisySensorIsFiltered) {
  Rng rng(11);
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(), &t);
  for (int i = 0; i < 1000000; ++i) {  // 1000 s at rest: the sigma settles
    t += 1e-3;
    dut.Update(0, {t, 0.0, std::round((30 + rng.Normal(0, 0.1)) / 0.0625) * 0.0625});
  }
  const double rest_sigma = dut.estimate(0).winding_sigma_K;
  EXPECT_LT(rest_sigma, 0.5);
  double sum_sq_node = 0, sum_sq_raw = 0;
  int n = 0;
  for (int i = 0; i < 6000000; ++i) {  // 6000 s
    t += 1e-3;
    const double raw = std::round((30 + rng.Normal(0, 0.1)) / 0.0625) * 0.0625;
    ASSERT_EQ(dut.Update(0, {t, 0.3, raw}), ThermalStatus::kOk);
    if (i >= 5900000) {
      sum_sq_node += std::pow(dut.estimate(0).sensor_C - 30, 2);
      sum_sq_raw += std::pow(raw - 30, 2);
      ++n;
    }
  }
  EXPECT_LT(std::sqrt(sum_sq_node / n), 0.5 * std::sqrt(sum_sq_raw / n));
  EXPECT_NEAR(dut.estimate(0).winding_C, 92.910, 0.3);
  EXPECT_GT(dut.estimate(0).winding_sigma_K, 2 * rest_sigma);
  EXPECT_LT(dut.estimate(0).winding_sigma_K, 5.0);
}

// The same heating sampled at 1 kHz, 100 Hz and at irregular host times (5-25 ms; steps above
// max_substep_s are split) ends at the same temperature.
TEST(ThermalEstimatorTest, SampleRateIndependent) {
  auto run = [](int kind) {
    ThermalEstimator dut(SpecOptions());
    Rng rng(3);
    double t = 0;
    dut.Update(0, {t, 0.0, 30.0});
    while (t < 60.0) {
      t += kind == 0 ? 1e-3 : kind == 1 ? 1e-2 : rng.Uniform(5e-3, 25e-3);
      EXPECT_EQ(dut.Update(0, {t, 0.3, 30.0}), ThermalStatus::kOk);
    }
    // Bring every run to the same end time with one long step (split into substeps).
    dut.Update(0, {61.0, 0.3, 30.0});
    return dut.estimate(0).winding_C;
  };
  const double fast = run(0);
  EXPECT_NEAR(fast, 66.07, 0.1);  // between T20's 65.87 at 60 s and the next second
  EXPECT_NEAR(run(1), fast, 0.05);
  EXPECT_NEAR(run(2), fast, 0.1);
}

// Bad input: NaN or infinite values, a duplicated timestamp, time going backwards, a bad module
// index and a wrongly sized span are rejected with their counted reason and change nothing.
TEST(ThermalEstimatorTest, BadInputIsRejectedAndCounted) {
  ThermalOptions o = SpecOptions();
  o.num_modules = 2;
  ThermalEstimator dut(o);
  EXPECT_EQ(dut.Update(0, {kNaN, 0.1, 30}), ThermalStatus::kRejectedNaN);  // before the first
  EXPECT_FALSE(dut.estimate(0).initialized);
  EXPECT_EQ(dut.estimate(0).level, ThermalLevel::kUnknown);
  EXPECT_EQ(dut.Update(0, {1.0, 0.1, 30}), ThermalStatus::kInitialized);
  EXPECT_EQ(dut.Update(0, {1.01, 0.3, 30}), ThermalStatus::kOk);
  const ThermalEstimate before = dut.estimate(0);
  EXPECT_EQ(dut.Update(0, {1.02, kNaN, 30}), ThermalStatus::kRejectedNaN);
  EXPECT_EQ(dut.Update(0, {1.02, 0.3, INFINITY}), ThermalStatus::kRejectedNaN);
  EXPECT_EQ(dut.Update(0, {-INFINITY, 0.3, 30}), ThermalStatus::kRejectedNaN);
  EXPECT_EQ(dut.Update(0, {1.01, 0.3, 30}), ThermalStatus::kRejectedDuplicateTimestamp);
  EXPECT_EQ(dut.Update(0, {1.00, 0.3, 30}), ThermalStatus::kRejectedDt);
  EXPECT_EQ(dut.Update(2, {1.03, 0.3, 30}), ThermalStatus::kRejectedModule);
  const ThermalSample one[1] = {{1.03, 0.3, 30}};
  EXPECT_EQ(dut.Update(one), 0u);
  EXPECT_EQ(dut.estimate(0).winding_C, before.winding_C);
  EXPECT_EQ(dut.estimate(0).winding_sigma_K, before.winding_sigma_K);
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedNaN), 4u);
  EXPECT_EQ(dut.count(0, ThermalStatus::kRejectedNaN), 4u);
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedDuplicateTimestamp), 1u);
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedDt), 1u);
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedModule), 1u);
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedSpanSize), 1u);
  EXPECT_EQ(dut.count(ThermalStatus::kOk), 1u);
  EXPECT_EQ(dut.count(1, ThermalStatus::kRejectedNaN), 0u);
  EXPECT_EQ(dut.last_status(0), ThermalStatus::kRejectedDt);
  // The next good sample continues from the last accepted one.
  EXPECT_EQ(dut.Update(0, {1.02, 0.3, 30}), ThermalStatus::kOk);
  EXPECT_GT(dut.estimate(0).winding_C, before.winding_C);
  // A whole-chain update counts per module.
  const ThermalSample both[2] = {{1.03, 0.3, 30}, {1.03, kNaN, 30}};
  EXPECT_EQ(dut.Update(both), 1u);
  EXPECT_EQ(dut.last_status(1), ThermalStatus::kRejectedNaN);
  EXPECT_EQ(ToString(ThermalStatus::kRejectedDuplicateTimestamp), "rejected: duplicated timestamp");
}

// A gap longer than max_gap_s restarts from the sensor; a shorter one is integrated.
TEST(ThermalEstimatorTest, GapRestartsFromTheSensor) {
  double t = 0;
  ThermalEstimator dut = Started(SpecOptions(), &t);
  Heat(&dut, &t, 0.3, 20);
  const double hot = dut.estimate(0).winding_C;
  ASSERT_GT(hot, 50);
  EXPECT_EQ(dut.Update(0, {t + 10, 0.3, 30}), ThermalStatus::kOk);  // 10 s: integrated
  EXPECT_GT(dut.estimate(0).winding_C, hot);
  t += 10;
  EXPECT_EQ(dut.Update(0, {t + 31, 0.0, 35}), ThermalStatus::kRestarted);
  EXPECT_DOUBLE_EQ(dut.estimate(0).winding_C, 35);
  EXPECT_DOUBLE_EQ(dut.estimate(0).winding_sigma_K, ThermalOptions{}.initial_winding_sigma_K);
  EXPECT_EQ(dut.count(ThermalStatus::kRestarted), 1u);
}

TEST(ThermalEstimatorTest, ResetToKnownTemperatures) {
  ThermalEstimator dut(SpecOptions());
  dut.Reset(0, 5.0, 70.0, 50.0, 40.0);
  EXPECT_TRUE(dut.estimate(0).initialized);
  EXPECT_DOUBLE_EQ(dut.estimate(0).winding_C, 70.0);
  EXPECT_EQ(dut.Update(0, {5.001, 0.0, 40.0}), ThermalStatus::kOk);
  EXPECT_LT(dut.estimate(0).winding_C, 70.0);  // cooling into the housing
  dut.Reset(0);
  EXPECT_FALSE(dut.estimate(0).initialized);
  EXPECT_EQ(dut.Update(0, {6.0, 0.0, 40.0}), ThermalStatus::kInitialized);
}

TEST(ThermalEstimatorTest, OptionsAreChecked) {
  ThermalOptions o;
  o.num_modules = 0;
  EXPECT_THROW(ThermalEstimator{o}, std::invalid_argument);
  o = {};
  o.winding_capacitance_J_per_K = 0;
  EXPECT_THROW(ThermalEstimator{o}, std::invalid_argument);
  o = {};
  o.warn_C = 100;
  EXPECT_THROW(ThermalEstimator{o}, std::invalid_argument);
  o = {};
  o.sensor_sigma_K = 0;
  EXPECT_THROW(ThermalEstimator{o}, std::invalid_argument);
}

// Update() of 16 modules allocates nothing, also through rejections and restarts.
TEST(ThermalEstimatorTest, UpdateDoesNotAllocate) {
  ThermalEstimator dut(ThermalOptions{});
  std::vector<ThermalSample> samples(16);
  double t = 0;
  {
    testing::LimitMalloc guard;
    for (int k = 0; k < 1000; ++k) {
      t += 1e-3;
      for (size_t i = 0; i < samples.size(); ++i) samples[i] = {t, 0.02 * static_cast<double>(i), 30.0};
      if (k == 500) samples[3].current_A = kNaN;
      if (k == 600) samples[4].time_s = t - 1;
      if (k >= 700) samples[5].time_s = t + 100;  // a clock jump: one restart
      dut.Update(samples);
    }
    EXPECT_EQ(guard.allocations(), 0);
  }
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedNaN), 1u);
  EXPECT_EQ(dut.count(ThermalStatus::kRejectedDt), 1u);
  EXPECT_EQ(dut.count(ThermalStatus::kRestarted), 1u);
}

// Ground truth: a 4-module emulated chain (vcan_sim), each module's motor driven by its own PWM
// profile into the joint stop (stall bursts like Fig. B.10, a steady load, idle, fast
// reversals). The estimator sees only what the modules report: the measured winding current
// and the board sensor (0.1 K noise, 0.0625 K steps, on the three-node plant's body node),
// every `period_ticks` ms. Its winding estimate is compared with the plant's true winding.
struct GroundTruthRun {
  std::vector<double> max_err, rms_err, mean_err, max_truth, max_firmware_err, within_3_sigma;
  std::vector<bool> warned, over;
};

GroundTruthRun RunAgainstEmulator(int period_ticks, int seconds) {
  constexpr int kModules = 4;
  vcan_sim::ChainConfig cfg;
  cfg.num_modules = kModules;
  cfg.seed = 5;
  vcan_sim::Chain chain(cfg);
  ThermalOptions o;
  o.num_modules = kModules;
  ThermalEstimator dut(o);
  auto pwm_at = [](int module, double t) {
    switch (module) {
      case 0: return std::fmod(t, 40.0) < 12.0 ? 0.9 : 0.0;  // stall bursts
      case 1: return 0.45;                                    // steady load
      case 2: return 0.0;                                     // idle
      default: return std::fmod(t, 2.0) < 1.0 ? 0.8 : -0.8;  // fast reversals
    }
  };
  GroundTruthRun r;
  for (auto* v : {&r.max_err, &r.rms_err, &r.mean_err, &r.max_truth, &r.max_firmware_err, &r.within_3_sigma}) {
    v->assign(kModules, 0.0);
  }
  r.warned.assign(kModules, false);
  r.over.assign(kModules, false);
  std::vector<ThermalSample> samples(kModules);
  int compared = 0;
  for (int tick = 0; tick < seconds * 1000; ++tick) {
    const double t = chain.time_s();
    if (tick % 50 == 0) {  // commands at 20 Hz, within the 250 ms command lifetime
      for (int i = 0; i < kModules; ++i) {
        vcan_sim::CommandUpdate u;
        u.has_pwm = true;
        u.pwm = pwm_at(i, t);
        chain.module(i).SubmitCommand(u);
      }
    }
    chain.Step();
    if (tick % period_ticks != 0) continue;
    for (int i = 0; i < kModules; ++i) {
      const vcan_sim::FeedbackSnapshot fb = chain.module(i).snapshot();
      samples[static_cast<size_t>(i)] = {chain.time_s(), fb.readings.current_A, fb.readings.board_C};
    }
    EXPECT_EQ(dut.Update(samples), static_cast<size_t>(kModules));
    if (chain.time_s() < 1.0) continue;
    ++compared;
    for (size_t i = 0; i < kModules; ++i) {
      const int m = static_cast<int>(i);
      const double truth = chain.truth().modules[i].winding_C;  // at the sensors' sampling time
      const ThermalEstimate& e = dut.estimate(i);
      const double err = e.winding_C - truth;
      r.max_err[i] = std::max(r.max_err[i], std::abs(err));
      r.rms_err[i] += err * err;
      r.mean_err[i] += err;
      r.max_truth[i] = std::max(r.max_truth[i], truth);
      if (std::abs(err) <= 3 * e.winding_sigma_K) ++r.within_3_sigma[i];
      const double firmware = chain.module(m).snapshot().status.winding_C;
      r.max_firmware_err[i] = std::max(r.max_firmware_err[i], std::abs(firmware - truth));
      if (e.level >= ThermalLevel::kWarning) r.warned[i] = true;
      if (e.level == ThermalLevel::kOverTemperature) r.over[i] = true;
    }
  }
  for (size_t i = 0; i < kModules; ++i) {
    r.rms_err[i] = std::sqrt(r.rms_err[i] / compared);
    r.mean_err[i] /= compared;
    r.within_3_sigma[i] /= compared;
    std::printf("feedback every %d ms, module %zu: winding error max %.3f K, rms %.3f K, mean %+.3f K; "
                "within 3 sigma %.3f; true max %.1f degC; firmware (alpha = 0) error max %.1f K\n",
                period_ticks, i, r.max_err[i], r.rms_err[i], r.mean_err[i], r.within_3_sigma[i],
                r.max_truth[i], r.max_firmware_err[i]);
  }
  return r;
}

// At 1 kHz feedback (the module's own rate) every profile is tracked within a few tenths of a
// kelvin, inside the filter's 3 sigma; the levels follow the truth. The hot profiles heat the
// true winding past 100 degC, where the firmware's constant-resistance estimate (alpha = 0,
// the spec's optional reading) lags the truth by more than 10 K.
TEST(ThermalEstimatorTest, TracksTheEmulatorsTrueWindingAt1kHz) {
  const GroundTruthRun r = RunAgainstEmulator(1, 200);
  for (size_t i = 0; i < 4; ++i) {
    SCOPED_TRACE(i);
    EXPECT_LT(r.max_err[i], 0.3);
    EXPECT_LT(r.rms_err[i], 0.15);
    EXPECT_GT(r.within_3_sigma[i], 0.95);
    EXPECT_EQ(r.warned[i], r.max_truth[i] > 85.0);
    EXPECT_EQ(r.over[i], r.max_truth[i] > 100.0);
  }
  EXPECT_GT(r.max_truth[0], 100.0);
  EXPECT_GT(r.max_truth[1], 100.0);
  EXPECT_LT(r.max_truth[2], 35.0);
  EXPECT_GT(r.max_firmware_err[0], 10.0);
  EXPECT_GT(r.max_firmware_err[1], 10.0);
}

// At the host's 200 Hz the slowly varying profiles are tracked as well. Fast reversals are not:
// commanded in step with the sampling, the current's spike after each reversal falls between
// samples, so the heat is under-counted (a limit of sampling the current on the host, not of
// the model; the error stays within the filter's 3 sigma and under 2 K).
TEST(ThermalEstimatorTest, TracksTheEmulatorsTrueWindingAt200Hz) {
  const GroundTruthRun r = RunAgainstEmulator(5, 200);
  for (size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE(i);
    EXPECT_LT(r.max_err[i], 0.3);
    EXPECT_LT(r.rms_err[i], 0.15);
    EXPECT_GT(r.within_3_sigma[i], 0.95);
  }
  EXPECT_LT(r.max_err[3], 2.0);
  EXPECT_GT(r.within_3_sigma[3], 0.95);
}

}  // namespace
}  // namespace snake::estimators
