// The pose-and-shape filters (estimators/pose_filter.h): one update (Predict + Update) of the
// SSUKF, UKF and EKF for m = 8, 16, 32, 64, and outlier detection on its own, efficient (one
// inverse, 3x3 per sensor) against the naive re-factorisation per sensor.
#include <cmath>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/estimators/outlier_detector.h"
#include "snake/estimators/pose_filter.h"

namespace {

using snake::estimators::ModuleReading;
using snake::estimators::PoseFilter;
using snake::estimators::PoseFilterKind;
using snake::estimators::PoseFilterOptions;
using snake::estimators::PoseFilterStatus;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDt = 0.005;  // 200 Hz, the SEA Snake's feedback rate

// Readings of a static chain under a sidewinding-like shape (values only need to be plausible:
// the cost does not depend on them), with small deterministic noise.
std::vector<ModuleReading> Readings(int m, std::mt19937* rng) {
  std::normal_distribution<double> g(0, 1);
  std::vector<ModuleReading> r(static_cast<size_t>(m));
  for (int i = 0; i < m; ++i) {
    auto& x = r[static_cast<size_t>(i)];
    x.joint_rad = (i % 2 == 1 ? 0.6 : 0.2) * std::sin(kPi / 4 * i) + 0.01 * g(*rng);
    x.accel_m_s2 = Eigen::Vector3d(0.3 * g(*rng), 0.3 * g(*rng), 9.81);
    x.gyro_rad_s = Eigen::Vector3d(0.03 * g(*rng), 0.03 * g(*rng), 0.03 * g(*rng));
  }
  return r;
}

void BM_FilterStep(benchmark::State& state, PoseFilterKind kind, int iterations = 1, double ssukf_alpha = 1) {
  const int m = static_cast<int>(state.range(0));
  PoseFilterOptions o;
  o.kind = kind;
  o.ekf_iterations = o.sigma_iterations = iterations;
  o.ssukf_alpha = ssukf_alpha;
  o.model.kinematics.module_count = m;
  o.model.chassis.module_count = m;
  PoseFilter dut(o);
  std::mt19937 rng(1);
  const auto readings = Readings(m, &rng);
  if (dut.Initialize(0, readings) != PoseFilterStatus::kOk) state.SkipWithError("initialize");
  const std::vector<double> cmd(static_cast<size_t>(m), 0.1);
  double t = 0;
  for (auto _ : state) {
    t += kDt;
    const PoseFilterStatus s = dut.Step(t, readings, cmd);
    benchmark::DoNotOptimize(s);
    if (s != PoseFilterStatus::kOk) {
      state.SkipWithError("step failed");
      break;
    }
  }
  benchmark::DoNotOptimize(dut.state().data());
}

void BM_Ssukf(benchmark::State& state) { BM_FilterStep(state, PoseFilterKind::kSsukf); }
void BM_Ukf(benchmark::State& state) { BM_FilterStep(state, PoseFilterKind::kUkf); }
void BM_Ekf(benchmark::State& state) { BM_FilterStep(state, PoseFilterKind::kEkf); }
BENCHMARK(BM_Ssukf)->Arg(8)->Arg(16)->Arg(32)->Arg(64)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Ukf)->Arg(8)->Arg(16)->Arg(32)->Arg(64)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Ekf)->Arg(8)->Arg(16)->Arg(32)->Arg(64)->Unit(benchmark::kMicrosecond);
// The iterated updates of the NEES test's consistent configurations (pose_filter.h).
void BM_EkfIterated(benchmark::State& state) { BM_FilterStep(state, PoseFilterKind::kEkf, 2); }
void BM_SsukfScaledIterated(benchmark::State& state) { BM_FilterStep(state, PoseFilterKind::kSsukf, 2, 0.2); }
BENCHMARK(BM_EkfIterated)->Arg(16)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SsukfScaledIterated)->Arg(16)->Unit(benchmark::kMicrosecond);

// Leave-one-out distances of the 2m IMU sensors for an SPD S of size 7m.
void BM_Outlier(benchmark::State& state, bool efficient) {
  const int m = static_cast<int>(state.range(0));
  const int dim = 7 * m;
  std::vector<int> rows;
  for (int s = 0; s < 2 * m; ++s) rows.push_back(m + 3 * s);
  std::mt19937 rng(2);
  std::normal_distribution<double> g(0, 1);
  Eigen::MatrixXd a(dim, dim);
  for (int i = 0; i < dim; ++i) {
    for (int j = 0; j < dim; ++j) a(i, j) = g(rng);
  }
  const Eigen::MatrixXd s = a * a.transpose() / dim + 0.1 * Eigen::MatrixXd::Identity(dim, dim);
  Eigen::VectorXd r(dim);
  for (int i = 0; i < dim; ++i) r(i) = g(rng);
  snake::estimators::LeaveOneOutDistances dut(dim, rows);
  std::vector<double> d(rows.size());
  for (auto _ : state) {
    const bool ok = efficient ? dut.Efficient(s, r, d) : dut.Naive(s, r, d);
    benchmark::DoNotOptimize(ok);
    benchmark::DoNotOptimize(d.data());
  }
}
void BM_OutlierEfficient(benchmark::State& state) { BM_Outlier(state, true); }
void BM_OutlierNaive(benchmark::State& state) { BM_Outlier(state, false); }
BENCHMARK(BM_OutlierEfficient)->Arg(8)->Arg(16)->Arg(32)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OutlierNaive)->Arg(8)->Arg(16)->Arg(32)->Unit(benchmark::kMicrosecond);

}  // namespace
