// Thermal and spring-stiffness estimators of snake_estimators: one Update() of a 16-module chain
// (one sample per module), with signals that change every iteration so the filters do real
// work: a heating current on every module, a sine motion with deflection on every spring.
#include <cmath>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/estimators/spring_stiffness.h"
#include "snake/estimators/thermal.h"

namespace {

using snake::estimators::SpringSample;
using snake::estimators::SpringStiffnessEstimator;
using snake::estimators::SpringStiffnessOptions;
using snake::estimators::ThermalEstimator;
using snake::estimators::ThermalOptions;
using snake::estimators::ThermalSample;

constexpr int kModules = 16;
constexpr double kDt = 1e-3;  // the modules' 1 kHz

void BM_ThermalUpdate16(benchmark::State& state) {
  ThermalOptions o;
  o.num_modules = kModules;
  ThermalEstimator dut(o);
  std::vector<ThermalSample> samples(kModules);
  double t = 0;
  for (auto _ : state) {
    t += kDt;
    for (int i = 0; i < kModules; ++i) {
      samples[static_cast<size_t>(i)] = {t, 0.3 + 0.01 * i, 30.0 + 0.001 * i};
    }
    benchmark::DoNotOptimize(dut.Update(samples));
  }
  benchmark::DoNotOptimize(dut.estimate(0).winding_C);
}
BENCHMARK(BM_ThermalUpdate16);

void BM_SpringStiffnessUpdate16(benchmark::State& state) {
  SpringStiffnessOptions o;
  o.num_modules = kModules;
  SpringStiffnessEstimator dut(o);
  std::vector<SpringSample> samples(kModules);
  const double w = 2 * 3.14159265358979323846 * 0.5;
  const double torque_per_amp = o.motor_torque_per_amp_Nm_per_A;
  double t = 0;
  for (auto _ : state) {
    t += kDt;
    const double s = std::sin(w * t), c = std::cos(w * t);
    for (int i = 0; i < kModules; ++i) {
      const double d = 0.05 + 0.2 * s;
      samples[static_cast<size_t>(i)] = {t, d, 0.4 * c, 5.0 * d / torque_per_amp};
    }
    benchmark::DoNotOptimize(dut.Update(samples));
  }
  benchmark::DoNotOptimize(dut.estimate(0).stiffness_Nm_per_rad);
}
BENCHMARK(BM_SpringStiffnessUpdate16);

}  // namespace
