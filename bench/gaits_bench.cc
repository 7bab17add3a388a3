// The gait library's per-tick cost: GaitGenerator::Evaluate() (parameter low-pass, phase, the
// gait function, limits) of each gait at its defaults for 16 and 32 joints, past the start-up
// blend; the modified pipe gait both with its bending mode off and on. BM_GaitEvaluateBlending
// is a tick during a gait-switch blend, BM_AllGaits one tick of every gait in turn.
#include <cstdint>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/gaits/gait_generator.h"

namespace {

using snake::gaits::DefaultParameters;
using snake::gaits::GaitGenerator;
using snake::gaits::GaitGeneratorOptions;
using snake::gaits::GaitKind;
using snake::gaits::GaitParameters;
using snake::gaits::kGaitKindCount;
using snake::gaits::PipeCrawlBendParameters;

constexpr double kDt = 0.01;
// Gait index kGaitKindCount: the modified pipe gait with the bend on, mid-body.
constexpr int kBendOn = kGaitKindCount;

GaitParameters Gait(int index) {
  if (index == kBendOn) return PipeCrawlBendParameters{.bending_mode_on = true, .bend_location_SL = 0.4};
  return DefaultParameters(static_cast<GaitKind>(index));
}

std::string Label(int index) {
  return index == kBendOn ? "pipe_crawl_bend_on" : std::string(ToString(static_cast<GaitKind>(index)));
}

GaitGeneratorOptions Options(int joints) {
  GaitGeneratorOptions o;
  o.joint_count = joints;
  return o;
}

void BM_GaitEvaluate(benchmark::State& state) {
  const int index = static_cast<int>(state.range(0));
  const int joints = static_cast<int>(state.range(1));
  GaitGenerator gen(Options(joints), Gait(index));
  std::vector<double> q(static_cast<std::size_t>(joints));
  for (int k = 0; k < 200; ++k) gen.Evaluate(kDt, q);  // past the start-up blend
  for (auto _ : state) {
    benchmark::DoNotOptimize(gen.Evaluate(kDt, q));
    benchmark::ClobberMemory();
  }
  state.SetLabel(Label(index));
}
BENCHMARK(BM_GaitEvaluate)->ArgsProduct({benchmark::CreateDenseRange(0, kBendOn, 1), {16, 32}});

void BM_GaitEvaluateBlending(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  GaitGeneratorOptions o = Options(joints);
  o.blend_time_s = 60.0;  // the longest blend: every timed tick is inside it
  GaitGenerator gen(o, Gait(2));
  std::vector<double> q(static_cast<std::size_t>(joints));
  gen.Evaluate(kDt, q);
  gen.SetGait(Gait(kBendOn));
  for (auto _ : state) {
    benchmark::DoNotOptimize(gen.Evaluate(kDt, q));
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_GaitEvaluateBlending)->Arg(16)->Arg(32);

void BM_AllGaits(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  std::vector<GaitGenerator> gens;
  for (int i = 0; i <= kBendOn; ++i) gens.emplace_back(Options(joints), Gait(i));
  std::vector<double> q(static_cast<std::size_t>(joints));
  for (auto& g : gens) {
    for (int k = 0; k < 200; ++k) g.Evaluate(kDt, q);
  }
  for (auto _ : state) {
    for (auto& g : gens) benchmark::DoNotOptimize(g.Evaluate(kDt, q));
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_AllGaits)->Arg(16)->Arg(32);

}  // namespace
