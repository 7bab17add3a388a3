// The hierarchical attitude estimator: one 200 Hz step of m modules (complementary filters,
// forward kinematics of the measured joints, chordal-mean fusion, consensus).
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include "snake/estimators/hierarchical_attitude.h"

namespace {

using namespace snake::estimators;

void BM_HierarchicalAttitudeUpdate(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  HierarchicalAttitudeOptions o;
  o.kinematics.module_count = m;
  HierarchicalAttitude dut(o);
  std::vector<ModuleReading> r(static_cast<size_t>(m));
  for (int i = 0; i < m; ++i) {
    r[static_cast<size_t>(i)].joint_rad = 0.3 * std::sin(0.7 * i);
    r[static_cast<size_t>(i)].accel_m_s2 = {0.5, 0.2, 9.7};
    r[static_cast<size_t>(i)].gyro_rad_s = {0.01, -0.02, 0.03};
  }
  dut.Initialize(0, r);
  double t = 0;
  for (auto _ : state) {
    t += 0.005;
    benchmark::DoNotOptimize(dut.Update(t, r));
  }
}
BENCHMARK(BM_HierarchicalAttitudeUpdate)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

}  // namespace
