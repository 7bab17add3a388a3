// The gait-parameter EKF of snake_estimators: one Update() (predict, the gait function with its
// analytic Jacobian, the update, the positive-definiteness check) for m = 8, 16, 32 and 64
// joints, on a pre-computed cycle of noisy joint angles of a moving gait so the filter does
// real work. Three models: the Ch. 5 modified pipe gait (7 parameters, 14 states), the Ch. 3
// helix (3, 6) and the compound serpenoid (8, 16).
#include <cmath>
#include <cstdint>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/common/random.h"
#include "snake/estimators/gait_parameter_ekf.h"

namespace {

using snake::estimators::GaitCommand;
using snake::estimators::GaitMeasurement;
using snake::estimators::GaitModel;
using snake::estimators::GaitParameterEkf;
using snake::estimators::GaitParameterEkfOptions;

constexpr double kDt = 0.005;  // 200 Hz, the SEA Snake's feedback rate
// 10 s of samples: every model's phase advances by whole cycles, so the repeated recording is
// seamless.
constexpr int kSamples = 2000;

std::vector<double> Params(GaitModel model, double t) {
  switch (model) {
    case GaitModel::kPipeCrawlBend: return {0.3 * t, 5.6, 1.75, 8.0, 0.5, 0.3, 0.1};
    case GaitModel::kHelix: return {0.2 * t, 1.2, 0.015};
    case GaitModel::kSerpenoid: return {2 * 3.14159265358979323846 * 0.2 * t, 0.1, 0.6, 0.4, -0.05, 0.3, 0.4, 0.785};
    case GaitModel::kPipeCrawl: return {0.3 * t, 5.6, 1.75};
  }
  return {};
}

void BM_GaitEkfUpdate(benchmark::State& state, GaitModel model) {
  const int m = static_cast<int>(state.range(0));
  GaitParameterEkfOptions o;
  o.gait.model = model;
  o.gait.joint_count = m;
  GaitParameterEkf dut(o);
  std::vector<double> rates(Params(model, 0).size(), 0.0);
  rates[0] = Params(model, 1.0)[0];
  dut.Reset(0.0, Params(model, 0.0), rates);
  snake::Rng rng(17);
  std::vector<double> z(static_cast<size_t>(m * kSamples));
  for (int k = 0; k < kSamples; ++k) {
    std::span<double> row(z.data() + k * m, static_cast<size_t>(m));
    dut.gait().Evaluate(Params(model, (k + 1) * kDt), row);
    for (double& v : row) v += 0.01 * rng.Normal();
  }
  GaitCommand cmd;
  cmd.rates_per_s = rates;
  int64_t step = 0;
  for (auto _ : state) {
    ++step;
    GaitMeasurement meas;
    meas.time_s = static_cast<double>(step) * kDt;
    const auto k = static_cast<size_t>((step - 1) % kSamples);
    meas.joint_angles_rad = std::span<const double>(z.data() + k * static_cast<size_t>(m), static_cast<size_t>(m));
    benchmark::DoNotOptimize(dut.Update(meas, cmd));
  }
  benchmark::DoNotOptimize(dut.params()[0]);
  // Every step must be a normal update (no covariance reset) for the timing to mean anything.
  state.counters["not_ok"] = static_cast<double>(step) - static_cast<double>(dut.count(snake::estimators::GaitEkfStatus::kOk));
}
BENCHMARK_CAPTURE(BM_GaitEkfUpdate, pipe_bend_7, GaitModel::kPipeCrawlBend)->Arg(8)->Arg(16)->Arg(32)->Arg(64);
BENCHMARK_CAPTURE(BM_GaitEkfUpdate, helix_3, GaitModel::kHelix)->Arg(8)->Arg(16)->Arg(32)->Arg(64);
BENCHMARK_CAPTURE(BM_GaitEkfUpdate, serpenoid_8, GaitModel::kSerpenoid)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

}  // namespace
