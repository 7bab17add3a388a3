// Kinematics and body frames of snake_estimators: forward kinematics, its Jacobian, the SVD
// virtual chassis and the Wahba shape-matching chassis for m = 8, 16, 32, 64 modules, on a
// sidewinding gait advancing every iteration (so the chassis do real sign-continuity work).
#include <cmath>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/estimators/body_frames.h"
#include "snake/estimators/helix_centreline.h"
#include "snake/estimators/kinematics.h"
#include "snake/estimators/virtual_chassis.h"

namespace {

using snake::estimators::BodyFrameEstimate;
using snake::estimators::ChainKinematics;
using snake::estimators::HelixCentreline;
using snake::estimators::HelixCentrelineEstimate;
using snake::estimators::HelixCentrelineOptions;
using snake::estimators::KinematicsOptions;
using snake::estimators::ModuleJacobian;
using snake::estimators::ShapeMatchingChassis;
using snake::estimators::VirtualChassis;
using snake::estimators::VirtualChassisOptions;

constexpr double kPi = 3.14159265358979323846;

// Sidewinding (A = 0.6, nu = pi/4, delta = pi/4) at gait phase wt.
void Sidewinding(double wt, std::vector<double>* q) {
  for (size_t i = 0; i < q->size(); ++i) {
    const double phase = wt + kPi / 4 * static_cast<double>(i);
    (*q)[i] = 0.6 * std::sin(i % 2 == 0 ? phase + kPi / 4 : phase);
  }
}

ChainKinematics Kinematics(int m) {
  KinematicsOptions o;
  o.module_count = m;
  return ChainKinematics(o);
}

VirtualChassisOptions Chassis(int m) {
  VirtualChassisOptions o;
  o.module_count = m;
  return o;
}

void BM_ForwardKinematics(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const ChainKinematics fk = Kinematics(m);
  std::vector<double> q(static_cast<size_t>(m));
  std::vector<Eigen::Isometry3d> poses(q.size());
  Sidewinding(0.3, &q);
  for (auto _ : state) {
    fk.ForwardKinematics(q, poses);
    benchmark::DoNotOptimize(poses.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_ForwardKinematics)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

// One module's Jacobian (the last module: every joint contributes).
void BM_JacobianOfTheTail(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const ChainKinematics fk = Kinematics(m);
  std::vector<double> q(static_cast<size_t>(m));
  std::vector<Eigen::Isometry3d> poses(q.size());
  Sidewinding(0.3, &q);
  fk.ForwardKinematics(q, poses);
  ModuleJacobian j;
  for (auto _ : state) {
    fk.Jacobian(poses, m - 1, &j);
    benchmark::DoNotOptimize(j.data());
  }
}
BENCHMARK(BM_JacobianOfTheTail)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

// The SVD virtual chassis alone, on precomputed poses of 64 gait phases.
void BM_VirtualChassis(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const ChainKinematics fk = Kinematics(m);
  std::vector<double> q(static_cast<size_t>(m));
  std::vector<std::vector<Eigen::Isometry3d>> shapes(64, std::vector<Eigen::Isometry3d>(q.size()));
  for (size_t k = 0; k < shapes.size(); ++k) {
    Sidewinding(0.05 * static_cast<double>(k), &q);
    fk.ForwardKinematics(q, shapes[k]);
  }
  VirtualChassis vc(Chassis(m));
  BodyFrameEstimate e;
  size_t k = 0;
  for (auto _ : state) {
    vc.Compute(shapes[k++ % shapes.size()], &e);
    benchmark::DoNotOptimize(e.body_in_base.data());
  }
}
BENCHMARK(BM_VirtualChassis)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

// The Wahba shape-matching chassis alone.
void BM_ShapeMatchingChassis(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const ChainKinematics fk = Kinematics(m);
  std::vector<double> q(static_cast<size_t>(m));
  std::vector<std::vector<Eigen::Isometry3d>> shapes(64, std::vector<Eigen::Isometry3d>(q.size()));
  for (size_t k = 0; k < shapes.size(); ++k) {
    Sidewinding(0.05 * static_cast<double>(k), &q);
    fk.ForwardKinematics(q, shapes[k]);
  }
  ShapeMatchingChassis vc(Chassis(m));
  BodyFrameEstimate e;
  size_t k = 0;
  for (auto _ : state) {
    vc.Compute(shapes[k++ % shapes.size()], &e);
    benchmark::DoNotOptimize(e.body_in_base.data());
  }
}
BENCHMARK(BM_ShapeMatchingChassis)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

// What the measurement model (spec 4.5) does per shape: joint angles -> module poses -> the
// virtual chassis against a fixed reference -> the module poses in the chassis.
void BM_ShapeEvaluation(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const ChainKinematics fk = Kinematics(m);
  std::vector<double> q(static_cast<size_t>(m));
  std::vector<Eigen::Isometry3d> poses(q.size()), in_body(q.size());
  Sidewinding(0.3, &q);
  fk.ForwardKinematics(q, poses);
  const VirtualChassis vc(Chassis(m));
  BodyFrameEstimate reference;
  vc.ComputeRelativeTo(poses, nullptr, &reference);
  const Eigen::Matrix3d r = reference.body_in_base.linear();
  BodyFrameEstimate e;
  for (auto _ : state) {
    fk.ForwardKinematics(q, poses);
    vc.ComputeRelativeTo(poses, &r, &e);
    snake::estimators::ExpressInBody(e.body_in_base, poses, in_body);
    benchmark::DoNotOptimize(in_body.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_ShapeEvaluation)->Arg(8)->Arg(16)->Arg(32)->Arg(64);

// The helix centreline refinement (A.3.3) of a pipe-crawling helix (A = 0.5, 1.5 waves per
// body, delta = pi/2), with the default 3 x 9 starts: not a control-cycle computation (the
// thesis replaces it with lookup tables in real time), measured to say how far from it it is.
void BM_HelixCentreline(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const ChainKinematics fk = Kinematics(m);
  std::vector<double> q(static_cast<size_t>(m));
  for (size_t i = 0; i < q.size(); ++i) {
    const double phase = 2 * kPi * 1.5 / m * static_cast<double>(i);
    q[i] = 0.5 * std::sin(i % 2 == 0 ? phase + kPi / 2 : phase);
  }
  std::vector<Eigen::Isometry3d> poses(q.size());
  fk.ForwardKinematics(q, poses);
  HelixCentrelineOptions o;
  o.module_count = m;
  const HelixCentreline dut(o);
  HelixCentrelineEstimate e;
  for (auto _ : state) {
    dut.Compute(poses, nullptr, &e);
    benchmark::DoNotOptimize(e.body_in_base.data());
  }
  state.counters["evaluations"] = static_cast<double>(e.evaluations);
}
BENCHMARK(BM_HelixCentreline)->Arg(16)->Arg(32)->Unit(benchmark::kMicrosecond);

}  // namespace
