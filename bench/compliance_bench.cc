// Gait-based compliant control per 20 Hz cycle (gait spec 4.2), for 16 and 32 joints, with the
// Ch. 3 helix [gamma, A, nu] of the position-compliance profile (A and gamma compliant):
//   BM_GaitFunction     theta = g(alpha) alone (what the controller evaluates each tick);
//   BM_CompliantUpdate  CompliantController::Update (the laws, the slews, g, the joint limits);
//   BM_GaitEkfUpdate    GaitParameterEkf::Update on a moving helix, with the commanded rates;
//   BM_CompliantCycle   the whole cycle: the EKF on the feedback, then the controller.
// The feedback is the helix the controller commanded one cycle earlier (a lag of one tick), so
// the loop keeps moving like the closed-loop tests' and the EKF works on real innovations.
#include <cstdint>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/estimators/gait_parameter_ekf.h"
#include "snake/gaits/compliant_controller.h"

namespace {

using snake::estimators::GaitCommand;
using snake::estimators::GaitMeasurement;
using snake::estimators::GaitParameterEkf;
using snake::estimators::GaitParameterEkfOptions;
using snake::gaits::CompliantController;
using snake::gaits::CompliantControllerOptions;
using snake::gaits::PositionComplianceProfile;

constexpr double kDt = 0.05;

struct Cycle {
  explicit Cycle(int joints)
      : options(PositionComplianceProfile(joints, 1.1)),
        ctl(options),
        ekf(EkfOptions(options)),
        z(static_cast<std::size_t>(joints)),
        q(static_cast<std::size_t>(joints)) {
    ekf.Reset(0.0, ctl.command(), ctl.commanded_rates_per_s());
    z.assign(ctl.last_joint_command_rad().begin(), ctl.last_joint_command_rad().end());
    for (int k = 0; k < 100; ++k) Step();  // past the start-up slews
  }
  static GaitParameterEkfOptions EkfOptions(const CompliantControllerOptions& o) {
    GaitParameterEkfOptions e;
    e.gait = o.gait;
    return e;
  }
  void Ekf() {
    t += kDt;
    GaitMeasurement m;
    m.time_s = t;
    m.joint_angles_rad = z;
    GaitCommand c;
    c.rates_per_s = ctl.commanded_rates_per_s();
    benchmark::DoNotOptimize(ekf.Update(m, c));
  }
  void Controller() {
    benchmark::DoNotOptimize(ctl.Update({ekf.params(), {}, kDt}, q));
    z = q;  // next cycle's feedback (no allocation: same size)
  }
  void Step() {
    Ekf();
    Controller();
  }

  CompliantControllerOptions options;
  CompliantController ctl;
  GaitParameterEkf ekf;
  std::vector<double> z, q;
  double t = 0.0;
};

void BM_GaitFunction(benchmark::State& state) {
  Cycle c(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    c.ctl.gait().Evaluate(c.ctl.command(), c.q);
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_GaitFunction)->Arg(16)->Arg(32);

void BM_CompliantUpdate(benchmark::State& state) {
  Cycle c(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    c.Controller();
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_CompliantUpdate)->Arg(16)->Arg(32);

void BM_GaitEkfUpdate(benchmark::State& state) {
  Cycle c(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    c.Ekf();
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_GaitEkfUpdate)->Arg(16)->Arg(32);

void BM_CompliantCycle(benchmark::State& state) {
  Cycle c(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    c.Step();
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_CompliantCycle)->Arg(16)->Arg(32);

}  // namespace
