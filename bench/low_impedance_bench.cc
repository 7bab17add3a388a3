// The Ch. 9 low-impedance motions' per-tick cost for 16 and 32 joints: RollInShape::Update,
// Sliding::Update (square-root law with the head drive), EmpiricalGaitPlayer::Update (the
// interpolated playback), GaitRecorder::Record (one 100 Hz sample); and the offline smoothing of
// a recording (two cycles of a 4 s gait at 100 Hz: 800 samples per joint, omega and tau of every
// joint, as EmpiricalGaitPlayer's constructor does it) with circular and Matlab ends.
#include <cmath>
#include <cstddef>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/gaits/low_impedance.h"

namespace {

using namespace snake::gaits;

std::vector<double> Shape(int joints) {
  std::vector<double> q(static_cast<std::size_t>(joints));
  for (std::size_t i = 0; i < q.size(); ++i) q[i] = 0.5 * std::sin(0.7 * static_cast<double>(i));
  return q;
}

GaitRecording Recording(int joints, int samples) {
  GaitRecording r;
  r.joint_count = joints;
  r.samples = samples;
  const std::size_t n = static_cast<std::size_t>(joints * samples);
  r.angle_rad.resize(n);
  r.velocity_rad_s.resize(n);
  r.torque_Nm.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    const double x = 0.01 * static_cast<double>(k);
    r.angle_rad[k] = 0.6 * std::sin(x);
    r.velocity_rad_s[k] = 0.6 * std::cos(x);
    r.torque_Nm[k] = std::sin(3 * x);
  }
  return r;
}

void BM_RollInShapeUpdate(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  RollInShapeOptions o;
  o.joint_count = joints;
  const RollInShape dut(o);
  const std::vector<double> q = Shape(joints);
  std::vector<JointSetpoint> out(q.size());
  for (auto _ : state) {
    benchmark::DoNotOptimize(dut.Update(q, out));
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_RollInShapeUpdate)->Arg(16)->Arg(32);

void BM_SlidingUpdate(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  SlidingOptions o;
  o.joint_count = joints;
  const Sliding dut(o);
  const std::vector<double> q = Shape(joints);
  std::vector<JointSetpoint> out(q.size());
  double t = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(dut.Update(t, q, out));
    benchmark::ClobberMemory();
    t += 0.01;
  }
}
BENCHMARK(BM_SlidingUpdate)->Arg(16)->Arg(32);

void BM_EmpiricalPlayerUpdate(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  const EmpiricalGaitPlayer dut(Recording(joints, 800), {});
  std::vector<JointSetpoint> out(static_cast<std::size_t>(joints));
  double t = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(dut.Update(t, out));
    benchmark::ClobberMemory();
    t += 0.005;  // a 200 Hz host: every other tick between samples
  }
}
BENCHMARK(BM_EmpiricalPlayerUpdate)->Arg(16)->Arg(32);

void BM_GaitRecorderRecord(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  const std::vector<double> q = Shape(joints);
  GaitRecorder dut(GaitRecorderOptions{.joint_count = joints, .cycle_period_s = 600.0});  // never full
  for (auto _ : state) {
    benchmark::DoNotOptimize(dut.Record(q, q, q));
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_GaitRecorderRecord)->Arg(16)->Arg(32)->Iterations(50000);

// range(1): 0 = Matlab's shrinking ends, 1 = circular.
void BM_SmoothRecording(benchmark::State& state) {
  const int joints = static_cast<int>(state.range(0));
  const SmoothingOptions o{5, state.range(1) == 0 ? SmoothingEnds::kShrinking : SmoothingEnds::kCircular};
  const GaitRecording r = Recording(joints, 800);
  std::vector<double> y(800);
  for (auto _ : state) {
    for (int j = 0; j < joints; ++j) {
      const std::size_t at = static_cast<std::size_t>(j) * 800;
      SmoothZeroLag(std::span<const double>(r.velocity_rad_s.data() + at, 800), o, y);
      SmoothZeroLag(std::span<const double>(r.torque_Nm.data() + at, 800), o, y);
    }
    benchmark::ClobberMemory();
  }
  state.SetLabel(state.range(1) == 0 ? "shrinking" : "circular");
}
BENCHMARK(BM_SmoothRecording)->ArgsProduct({{16, 32}, {0, 1}});

}  // namespace
