// Pipe navigation per 20 Hz cycle, for 16 and 32 joints: the navigator's Update() (the laws,
// the state machine, the bending gait, the limits), the 7-parameter gait EKF's Update() it
// relies on, and the whole cycle (EKF, then navigator). The joint angles are a pre-computed
// recording of the bending pipe gait with 0.01 rad noise, so the filter does real work; the
// bend stays on the body (mu = 0.4), so the navigator stays in its passing state.
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/common/random.h"
#include "snake/estimators/gait_parameter_ekf.h"
#include "snake/gaits/pipe_navigation.h"

namespace {

using snake::estimators::GaitParameterEkf;
using snake::estimators::GaitParameterEkfOptions;
using snake::gaits::BendDirection;
using snake::gaits::JunctionState;
using snake::gaits::PipeNavigator;
using snake::gaits::PipeNavigatorOptions;

constexpr double kDt = 0.05;  // 20 Hz (thesis 3.1.2)
// 20 s of samples: gamma advances by 6 whole cycles, so the repeated recording is seamless.
constexpr int kSamples = 400;

std::vector<double> Params(double t) { return {0.3 * t, 5.6, 1.75, 8.0, 0.5, 0.4, 0.1}; }

struct Fixture {
  explicit Fixture(int m) : joints(static_cast<size_t>(m)), q(static_cast<size_t>(m)) {
    GaitParameterEkfOptions eo;
    eo.gait.joint_count = m;
    ekf = std::make_unique<GaitParameterEkf>(eo);
    std::vector<double> rates(7, 0.0);
    rates[0] = 0.3;
    ekf->Reset(0.0, Params(0.0), rates);
    snake::Rng rng(23);
    z.resize(static_cast<size_t>(m * kSamples));
    for (int k = 0; k < kSamples; ++k) {
      std::span<double> row(z.data() + k * m, static_cast<size_t>(m));
      ekf->gait().Evaluate(Params((k + 1) * kDt), row);
      for (double& v : row) v += 0.01 * rng.Normal();
    }
    PipeNavigatorOptions no;
    no.gait.joint_count = m;
    nav = std::make_unique<PipeNavigator>(no);
    nav->RequestTurn(BendDirection::kRight);
    const std::vector<double> est = Params(0.0);
    for (int k = 0; k < 20 && nav->state() != JunctionState::kPassing; ++k) nav->Update(est, 0.0, kDt, q);
  }
  std::span<const double> Row(int64_t step) const {
    const auto m = joints.size();
    return {z.data() + static_cast<size_t>(step % kSamples) * m, m};
  }
  std::vector<double> joints, q, z;
  std::unique_ptr<GaitParameterEkf> ekf;
  std::unique_ptr<PipeNavigator> nav;
};

void BM_NavigatorUpdate(benchmark::State& state) {
  Fixture f(static_cast<int>(state.range(0)));
  std::vector<double> est = Params(0.0);
  double roll = 0;
  for (auto _ : state) {
    roll += 0.05;  // the body corkscrewing: phi moves every tick
    if (roll > 3.14) roll -= 6.28;
    est[0] += 0.015;
    benchmark::DoNotOptimize(f.nav->Update(est, roll, kDt, f.q));
    benchmark::DoNotOptimize(f.q.data());
  }
  if (f.nav->state() != JunctionState::kPassing) state.SkipWithError("navigator left the passing state");
}

void BM_PipeEkfUpdate(benchmark::State& state) {
  Fixture f(static_cast<int>(state.range(0)));
  int64_t step = 0;
  for (auto _ : state) {
    ++step;
    benchmark::DoNotOptimize(
        f.ekf->Update({static_cast<double>(step) * kDt, f.Row(step), {}}, {{}, f.nav->command_rates_per_s()}));
  }
}

void BM_PipeNavigationCycle(benchmark::State& state) {
  Fixture f(static_cast<int>(state.range(0)));
  int64_t step = 0;
  double roll = 0;
  for (auto _ : state) {
    ++step;
    roll += 0.05;
    if (roll > 3.14) roll -= 6.28;
    f.ekf->Update({static_cast<double>(step) * kDt, f.Row(step), {}}, {{}, f.nav->command_rates_per_s()});
    benchmark::DoNotOptimize(f.nav->Update(f.ekf->params(), roll, kDt, f.q));
    benchmark::DoNotOptimize(f.q.data());
  }
  if (f.nav->state() != JunctionState::kPassing) state.SkipWithError("navigator left the passing state");
}

BENCHMARK(BM_NavigatorUpdate)->Arg(16)->Arg(32);
BENCHMARK(BM_PipeEkfUpdate)->Arg(16)->Arg(32);
BENCHMARK(BM_PipeNavigationCycle)->Arg(16)->Arg(32);

}  // namespace
