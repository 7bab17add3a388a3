// The gait-parameter EKF (thesis 3.1.2; spec thesis_gaits_compliance.md section 3): the spec's
// numbered estimator cases E1-E9 with their values and bounds, closed-loop recovery of slowly
// changing parameters against the noise's least-squares limit, a step change, missing joints,
// bad input with counted reasons, the covariance reset, the malloc guard, and an end-to-end run
// against vcan_sim's emulated chain commanded with a helix gait.
#include "snake/estimators/gait_parameter_ekf.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "snake/common/random.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/chain.h"

namespace snake::estimators {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDt = 0.05;  // 20 Hz, the thesis's rate

GaitParameterEkfOptions Options(GaitModel model, int joints = 16) {
  GaitParameterEkfOptions o;
  o.gait.model = model;
  o.gait.joint_count = joints;
  return o;
}

/// Joint angles of a gait with optional N(0, sigma^2) noise.
std::vector<double> Measure(const GaitFunction& g, const std::vector<double>& params, Rng* rng = nullptr,
                            double sigma_rad = 0.0) {
  std::vector<double> z(static_cast<std::size_t>(g.joint_count()));
  g.Evaluate(params, z);
  if (rng != nullptr) {
    for (double& v : z) v += sigma_rad * rng->Normal();
  }
  return z;
}

double Wrap(double a) { return std::remainder(a, 2 * kPi); }

GaitMeasurement At(double t, std::span<const double> z, std::span<const bool> present = {}) {
  GaitMeasurement m;
  m.time_s = t;
  m.joint_angles_rad = z;
  m.joint_present = present;
  return m;
}
GaitCommand Rates(std::span<const double> r) {
  GaitCommand c;
  c.rates_per_s = r;
  return c;
}
GaitCommand Commanded(std::span<const double> params) {
  GaitCommand c;
  c.params = params;
  return c;
}

// E1: Q blocks for dt = 0.05 with the Table 5.2 psi; symmetric PSD, zero between parameters.
// P1 (configuration): the defaults are Table 5.2, lambda 0.5, R 1e-4.
TEST(GaitParameterEkfTest, ProcessNoiseE1AndTable52Defaults) {
  const GaitParameterEkf dut(Options(GaitModel::kPipeCrawlBend));
  const std::array<double, 7> table52 = {1e-3, 1e-2, 1e-4, 1e-2, 1e-5, 1e-3, 1e-4};
  for (int i = 0; i < 7; ++i) EXPECT_EQ(dut.Psi(i), table52[static_cast<std::size_t>(i)]) << i;
  EXPECT_EQ(dut.options().mixing_lambda, 0.5);
  EXPECT_EQ(dut.options().joint_variance_rad2, 1e-4);
  GaitStateMatrix Q;
  dut.ProcessNoise(kDt, &Q);
  ASSERT_EQ(Q.rows(), 14);
  struct Row {
    double psi, q11, q12, q22;
  };
  const std::array<Row, 4> e1 = {{{1e-2, 4.1667e-7, 1.25e-5, 5e-4},
                                  {1e-3, 4.1667e-8, 1.25e-6, 5e-5},
                                  {1e-4, 4.1667e-9, 1.25e-7, 5e-6},
                                  {1e-5, 4.1667e-10, 1.25e-8, 5e-7}}};
  for (int i = 0; i < 7; ++i) {
    const Row* row = nullptr;
    for (const Row& r : e1) {
      if (r.psi == dut.Psi(i)) row = &r;
    }
    ASSERT_NE(row, nullptr);
    EXPECT_NEAR(Q(i, i), row->q11, row->q11 * 1e-4) << i;
    EXPECT_NEAR(Q(i, 7 + i), row->q12, row->q12 * 1e-12) << i;
    EXPECT_NEAR(Q(7 + i, 7 + i), row->q22, row->q22 * 1e-12) << i;
    for (int j = 0; j < 7; ++j) {
      if (j == i) continue;
      EXPECT_EQ(Q(i, j), 0.0);
      EXPECT_EQ(Q(i, 7 + j), 0.0);
      EXPECT_EQ(Q(7 + i, 7 + j), 0.0);
    }
  }
  EXPECT_EQ((Q - Q.transpose()).norm(), 0.0);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(Eigen::MatrixXd(Q.topLeftCorner(14, 14)));
  EXPECT_GE(eig.eigenvalues().minCoeff(), -1e-18);
}

// E2: F of the thesis (3.9) and the exact option.
TEST(GaitParameterEkfTest, ProcessJacobianE2) {
  GaitParameterEkfOptions o = Options(GaitModel::kHelix);
  const GaitParameterEkf thesis(o);
  GaitStateMatrix F;
  thesis.ProcessJacobian(kDt, &F);
  Eigen::MatrixXd want = Eigen::MatrixXd::Identity(6, 6);
  want.topRightCorner(3, 3) = 0.05 * Eigen::MatrixXd::Identity(3, 3);
  EXPECT_EQ((Eigen::MatrixXd(F) - want).norm(), 0.0);
  o.process_jacobian = GaitProcessJacobian::kExact;
  const GaitParameterEkf exact(o);
  exact.ProcessJacobian(kDt, &F);
  want.bottomRightCorner(3, 3) = 0.5 * Eigen::MatrixXd::Identity(3, 3);
  EXPECT_EQ((Eigen::MatrixXd(F) - want).norm(), 0.0);
}

// E3: one parameter alpha = 1, alpha' = 0.4, lambda 0.5, dt 0.05.
TEST(GaitParameterEkfTest, ProcessStepE3) {
  const GaitParameterEkf dut(Options(GaitModel::kHelix));
  GaitStateVector x(6), out;
  x << 1.0, 0, 0, 0.4, 0, 0;
  const std::array<double, 3> no_cmd = {0, 0, 0};
  dut.PredictMean(x, no_cmd, kDt, &out);
  EXPECT_NEAR(out(0), 1.02, 1e-15);
  EXPECT_NEAR(out(3), 0.2, 1e-15);
  const std::array<double, 3> matching = {0.4, 0, 0};
  dut.PredictMean(x, matching, kDt, &out);
  EXPECT_NEAR(out(3), 0.4, 1e-15);
}

// The E4/E6 set-up: the 7-parameter modified gait.
struct E4Run {
  std::vector<std::array<double, 7>> errors;  // per step (index k = step k), alpha - truth
};
std::array<double, 7> E4Truth(double t) { return {0.3 * t, 5.6, 1.75, 8.0, 0.5, 0.3, 0.1}; }

E4Run RunE4(double noise_rad, uint64_t seed, int steps) {
  GaitParameterEkf dut(Options(GaitModel::kPipeCrawlBend));
  const std::vector<double> init = {0.02, 5.0, 1.75, 7.0, 0.4, 0.35, 0.1};
  const std::vector<double> rates = {0.3, 0, 0, 0, 0, 0, 0};
  const std::vector<double> p0 = {0.01, 1, 0.01, 1, 0.04, 0.01, 1e-4, 0.01, 0.1, 1e-3, 0.1, 1e-3, 1e-3, 1e-4};
  dut.Reset(0.0, init, rates, p0);
  Rng rng(seed);
  E4Run run;
  run.errors.push_back({});
  for (int k = 1; k <= steps; ++k) {
    const double t = k * kDt;
    const auto truth = E4Truth(t);
    const auto z = Measure(dut.gait(), {truth.begin(), truth.end()}, &rng, noise_rad);
    EXPECT_EQ(dut.Update(At(t, z), Rates(rates)), GaitEkfStatus::kOk);
    std::array<double, 7> e{};
    for (std::size_t i = 0; i < 7; ++i) e[i] = dut.params()[i] - truth[i];
    run.errors.push_back(e);
  }
  return run;
}

double MaxAbs(const std::array<double, 7>& e) {
  double m = 0;
  for (double v : e) m = std::max(m, std::abs(v));
  return m;
}

// E4: noise-free convergence of the 7-parameter filter.
TEST(GaitParameterEkfTest, NoiseFreeConvergenceE4) {
  const E4Run run = RunE4(0.0, 1, 100);
  EXPECT_LT(MaxAbs(run.errors[20]), 0.005);
  EXPECT_LT(MaxAbs(run.errors[40]), 1e-3);
  EXPECT_LT(MaxAbs(run.errors[100]), 1e-4);
}

// E6: E4 with N(0, 0.01^2) noise, 6 seeds, bounds for every step >= 40.
TEST(GaitParameterEkfTest, NoisyConvergenceE6) {
  const std::array<double, 7> bound = {0.03, 0.3, 0.03, 0.4, 0.03, 0.015, 0.01};
  std::array<double, 7> worst{};
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    const E4Run run = RunE4(0.01, 100 + seed, 200);
    for (int k = 40; k <= 200; ++k) {
      for (std::size_t i = 0; i < 7; ++i) {
        worst[i] = std::max(worst[i], std::abs(run.errors[static_cast<std::size_t>(k)][i]));
      }
    }
  }
  for (std::size_t i = 0; i < 7; ++i) EXPECT_LT(worst[i], bound[i]) << "parameter " << i;
  std::printf("E6 worst |error| steps 40-200, 6 seeds: gamma %.4f A %.4f nu %.4f A_k %.4f phi %.4f mu %.4f "
              "sigma %.4f\n",
              worst[0], worst[1], worst[2], worst[3], worst[4], worst[5], worst[6]);
}

// E5 set-up: Ch. 3 helix, gamma = 0.2 t, A = 1.2, nu = 0.015, noise 0.01 rad.
struct E5Step {
  double gamma_err, a_err, nu_err, gamma_rate_err, gamma_hat;
};
std::vector<E5Step> RunE5(uint64_t seed, int steps, GaitProcessJacobian f, std::span<const bool> present = {},
                          const std::vector<std::vector<bool>>* masks = nullptr,
                          MissingJoints missing = MissingJoints::kDropRows) {
  GaitParameterEkfOptions o = Options(GaitModel::kHelix);
  o.process_jacobian = f;
  o.missing_joints = missing;
  GaitParameterEkf dut(o);
  const std::vector<double> rates = {0.2, 0, 0};
  dut.Reset(0.0, std::vector<double>{0.05, 1.0, 0.015}, rates, std::vector<double>{0.01, 0.04, 1e-4, 0.01, 0.01, 1e-4});
  Rng rng(seed);
  std::vector<E5Step> out(1);
  std::array<bool, 16> mask{};
  for (int k = 1; k <= steps; ++k) {
    const double t = k * kDt;
    const std::vector<double> truth = {0.2 * t, 1.2, 0.015};
    const auto z = Measure(dut.gait(), truth, &rng, 0.01);
    std::span<const bool> pres = present;
    if (masks != nullptr) {
      const auto& mk = (*masks)[static_cast<std::size_t>(k)];
      std::copy(mk.begin(), mk.end(), mask.begin());
      pres = mask;
    }
    const GaitEkfStatus s = dut.Update(At(t, z, pres), Rates(rates));
    EXPECT_EQ(s, GaitEkfStatus::kOk) << ToString(s);
    out.push_back({dut.params()[0] - truth[0], dut.params()[1] - truth[1], dut.params()[2] - truth[2],
                   dut.rates_per_s()[0] - 0.2, dut.params()[0]});
  }
  return out;
}

void ExpectE5Bounds(const std::vector<E5Step>& r, const std::string& what) {
  EXPECT_LT(std::abs(r[5].a_err), 0.02) << what;
  EXPECT_LT(std::abs(r[5].gamma_err), 0.005) << what;
  EXPECT_LT(std::abs(r[20].a_err), 0.01) << what;
  EXPECT_LT(std::abs(r[20].gamma_err), 0.005) << what;
  EXPECT_LT(std::abs(r[20].nu_err), 5e-4) << what;
  for (std::size_t k = 100; k <= 200; ++k) {
    EXPECT_LT(std::abs(r[k].a_err), 0.02) << what << " step " << k;
    EXPECT_LT(std::abs(r[k].gamma_rate_err), 0.05) << what << " step " << k;
  }
}

// E5: noisy convergence of the Ch. 3 helix, 10 seeds, thesis and exact F.
TEST(GaitParameterEkfTest, NoisyHelixConvergenceE5) {
  for (auto f : {GaitProcessJacobian::kThesis, GaitProcessJacobian::kExact}) {
    for (uint64_t seed = 1; seed <= 10; ++seed) {
      ExpectE5Bounds(RunE5(seed, 200, f), "seed " + std::to_string(seed) + (f == GaitProcessJacobian::kExact ? " exact F" : ""));
    }
  }
}

// E9: gamma is an odometer: 400 steps (4 cycles), no jumps at cycle boundaries.
TEST(GaitParameterEkfTest, PhaseUnwrappedE9) {
  const auto r = RunE5(7, 400, GaitProcessJacobian::kThesis);
  EXPECT_NEAR(r[400].gamma_hat, 4.0, 0.005);
  for (std::size_t k = 1; k <= 400; ++k) EXPECT_LT(std::abs(r[k].gamma_hat - r[k - 1].gamma_hat), 0.05) << k;
}

// E8: missing joint by z_i = 0, R_ii = 1e6 against deleting row i: the same posterior mean.
TEST(GaitParameterEkfTest, MissingDataInflateEqualsDropE8) {
  for (GaitModel model : {GaitModel::kHelix, GaitModel::kPipeCrawlBend}) {
    GaitParameterEkfOptions drop_o = Options(model);
    GaitParameterEkfOptions inflate_o = drop_o;
    inflate_o.missing_joints = MissingJoints::kInflateVariance;
    GaitParameterEkf drop(drop_o), inflate(inflate_o);
    const std::vector<double> init = model == GaitModel::kHelix ? std::vector<double>{0.05, 1.0, 0.015}
                                                                : std::vector<double>{0.02, 5.0, 1.75, 7.0, 0.4, 0.35, 0.1};
    const std::vector<double> truth = model == GaitModel::kHelix ? std::vector<double>{0.01, 1.2, 0.015}
                                                                 : std::vector<double>{0.015, 5.6, 1.75, 8.0, 0.5, 0.3, 0.1};
    const std::vector<double> zero(init.size(), 0.0);
    drop.Reset(0, init, zero);
    inflate.Reset(0, init, zero);
    Rng rng(5);
    for (int k = 1; k <= 5; ++k) {
      const auto z = Measure(drop.gait(), truth, &rng, 0.01);
      std::array<bool, 16> present{};
      present.fill(true);
      present[static_cast<std::size_t>(2 + k)] = false;
      present[9] = false;
      ASSERT_EQ(drop.Update(At(k * kDt, z, present)), GaitEkfStatus::kOk);
      ASSERT_EQ(inflate.Update(At(k * kDt, z, present)), GaitEkfStatus::kOk);
      EXPECT_EQ(drop.used_joints(), 14);
      for (int i = 0; i < drop.state_size(); ++i) {
        EXPECT_NEAR(drop.state()(i), inflate.state()(i), 1e-6) << ToString(model) << " step " << k << " state " << i;
      }
    }
  }
}

/// Least-squares covariance of the parameters from one snapshot of noisy joints, (H^T H)^-1 s^2.
Eigen::MatrixXd SnapshotCovariance(const GaitFunction& g, const std::vector<double>& params, double sigma_rad) {
  GaitJacobian J;
  std::vector<double> z(static_cast<std::size_t>(g.joint_count()));
  g.Evaluate(params, z, &J);
  const Eigen::MatrixXd H = J;
  return (H.transpose() * H).inverse() * sigma_rad * sigma_rad;
}

// Closed loop: slowly changing helix parameters (A ramps, nu drifts, gamma speeds up) with
// encoder noise and no command. The errors must be consistent with the filter's covariance
// (NEES of the 3 parameters, averaged over steps 100-600, in [1.5, 6] around its expected 3), and
// smaller than one snapshot's least-squares sigma (the filter averages many snapshots).
TEST(GaitParameterEkfTest, RecoversSlowlyChangingHelixParameters) {
  GaitParameterEkf dut(Options(GaitModel::kHelix));
  auto truth_at = [](double t) {
    return std::vector<double>{0.2 * t + 0.005 * t * t, 1.0 + 0.01 * t, 0.015 + 0.0002 * t};
  };
  dut.Reset(0, std::vector<double>{0.03, 1.1, 0.02}, std::vector<double>{0.2, 0, 0});
  Rng rng(42);
  double nees_sum = 0;
  int nees_n = 0;
  std::array<double, 3> sq{};
  for (int k = 1; k <= 600; ++k) {
    const double t = k * kDt;
    const auto truth = truth_at(t);
    ASSERT_EQ(dut.Update(At(t, Measure(dut.gait(), truth, &rng, 0.01))), GaitEkfStatus::kOk);
    if (k < 100) continue;
    Eigen::Vector3d e;
    for (int i = 0; i < 3; ++i) e(i) = dut.params()[static_cast<std::size_t>(i)] - truth[static_cast<std::size_t>(i)];
    const Eigen::Matrix3d P = dut.covariance().topLeftCorner(3, 3);
    nees_sum += e.dot(P.ldlt().solve(e));
    ++nees_n;
    for (std::size_t i = 0; i < 3; ++i) sq[i] += e(static_cast<int>(i)) * e(static_cast<int>(i));
  }
  const double nees = nees_sum / nees_n;
  EXPECT_GT(nees, 1.5);
  EXPECT_LT(nees, 6.0);
  const Eigen::MatrixXd snap = SnapshotCovariance(dut.gait(), truth_at(20.0), 0.01);
  for (std::size_t i = 0; i < 3; ++i) {
    const double rms = std::sqrt(sq[i] / nees_n);
    EXPECT_LT(rms, std::sqrt(snap(static_cast<int>(i), static_cast<int>(i)))) << "parameter " << i;
  }
  EXPECT_NEAR(dut.rates_per_s()[0], 0.2 + 0.01 * 30.0, 0.05);
  std::printf("helix recovery: mean NEES %.2f (3 expected)\n", nees);
}

// Closed loop with the compound serpenoid (sidewinding, delta = pi/4) of eq. 2.1 with different
// lateral and dorsal temporal frequencies: the filter finds all eight parameters and the rates
// omega_lat and omega_dor - omega_lat.
TEST(GaitParameterEkfTest, RecoversSerpenoidSidewinding) {
  GaitParameterEkf dut(Options(GaitModel::kSerpenoid));
  const SerpenoidEquation21 eq{.beta_lat_rad = 0.1, .amplitude_lat_rad = 0.6, .omega_lat_rad_s = 2.0,
                              .nu_lat_rad_per_module = 0.4, .beta_dor_rad = -0.05, .amplitude_dor_rad = 0.3,
                              .omega_dor_rad_s = 2.1, .nu_dor_rad_per_module = 0.4, .delta_rad = kPi / 4};
  std::array<double, 8> truth{}, rate{};
  SerpenoidFromEquation21(eq, 0.0, truth, rate);
  std::array<double, 8> init = truth;
  init[kSerpGamma_rad] += 0.1;
  init[kSerpALat_rad] -= 0.1;
  init[kSerpADor_rad] += 0.05;
  init[kSerpNuLat_rad_per_module] += 0.02;
  init[kSerpBetaLat_rad] -= 0.05;
  dut.Reset(0, init, std::vector<double>{2.0, 0, 0, 0, 0, 0, 0, 0});
  Rng rng(8);
  for (int k = 1; k <= 400; ++k) {
    const double t = k * kDt;
    SerpenoidFromEquation21(eq, t, truth, rate);
    ASSERT_EQ(dut.Update(At(t, Measure(dut.gait(), {truth.begin(), truth.end()}, &rng, 0.01))), GaitEkfStatus::kOk);
  }
  for (int i = 0; i < 8; ++i) {
    const double e = i == kSerpDelta_rad ? Wrap(dut.params()[static_cast<std::size_t>(i)] - truth[static_cast<std::size_t>(i)])
                                         : dut.params()[static_cast<std::size_t>(i)] - truth[static_cast<std::size_t>(i)];
    EXPECT_LT(std::abs(e), 4 * dut.ParameterSigma(i) + 1e-3) << "parameter " << i;
    EXPECT_LT(std::abs(e), 0.02) << "parameter " << i;
  }
  EXPECT_NEAR(dut.rates_per_s()[kSerpGamma_rad], 2.0, 0.05);
  EXPECT_NEAR(dut.rates_per_s()[kSerpDelta_rad], 0.1, 0.05);
  EXPECT_GE(dut.params()[kSerpDelta_rad], -kPi);
  EXPECT_LT(dut.params()[kSerpDelta_rad], kPi);
}

// A step in the amplitude (the environment squeezing the helix, gait spec C2's 1.1 -> 1.5 at
// 10 s), commanded rate 0: within 0.02 before the step, within 0.05 of 1.5 one second after.
TEST(GaitParameterEkfTest, TracksAmplitudeStep) {
  GaitParameterEkf dut(Options(GaitModel::kHelix));
  const std::vector<double> rates = {0.2, 0, 0};
  dut.Reset(0, std::vector<double>{0.0, 1.1, 0.015}, rates);
  Rng rng(3);
  for (int k = 1; k <= 300; ++k) {
    const double t = k * kDt;
    const double a = t < 10.0 - 1e-9 ? 1.1 : 1.5;
    ASSERT_EQ(dut.Update(At(t, Measure(dut.gait(), {0.2 * t, a, 0.015}, &rng, 0.01)), Rates(rates)),
              GaitEkfStatus::kOk);
    if (t >= 3 && t < 10 - 1e-9) {
      EXPECT_NEAR(dut.params()[1], 1.1, 0.02) << t;
    }
    if (t >= 11 - 1e-9) {
      EXPECT_NEAR(dut.params()[1], 1.5, 0.05) << t;
    }
  }
}

// Missing joints: 5 % of the joints lost per step and three modules dropped out for 2.5 s
// (gait spec 3.6): E5's bounds still hold, every step is kOk with the used joints counted.
TEST(GaitParameterEkfTest, MissingJointsKeepE5Bounds) {
  Rng rng(11);
  std::vector<std::vector<bool>> masks(201, std::vector<bool>(16, true));
  for (int k = 1; k <= 200; ++k) {
    for (int i = 0; i < 16; ++i) {
      masks[static_cast<std::size_t>(k)][static_cast<std::size_t>(i)] = !rng.Bernoulli(0.05);
    }
    if (k >= 60 && k < 110) {
      for (int i = 5; i < 8; ++i) masks[static_cast<std::size_t>(k)][static_cast<std::size_t>(i)] = false;
    }
  }
  for (auto mode : {MissingJoints::kDropRows, MissingJoints::kInflateVariance}) {
    ExpectE5Bounds(RunE5(1, 200, GaitProcessJacobian::kThesis, {}, &masks, mode),
                   mode == MissingJoints::kDropRows ? "drop rows" : "inflate variance");
  }
}

// Every joint missing: predicted only, the covariance grows, the mean follows the model.
TEST(GaitParameterEkfTest, AllJointsMissingPredictsOnly) {
  GaitParameterEkf dut(Options(GaitModel::kHelix));
  dut.Reset(0, std::vector<double>{0.0, 1.2, 0.015}, std::vector<double>{0.2, 0, 0});
  const std::vector<double> z(16, kNaN);  // missing angles are not read
  std::array<bool, 16> none{};
  const double var0 = dut.covariance()(0, 0);
  EXPECT_EQ(dut.Update(At(0.05, z, none)), GaitEkfStatus::kNoJoints);
  EXPECT_EQ(dut.used_joints(), 0);
  EXPECT_NEAR(dut.params()[0], 0.01, 1e-15);
  EXPECT_GT(dut.covariance()(0, 0), var0);
  EXPECT_EQ(dut.count(GaitEkfStatus::kNoJoints), 1u);
  EXPECT_DOUBLE_EQ(dut.time_s(), 0.05);
}

// Bad input: rejected with counted reasons and no change of the state.
TEST(GaitParameterEkfTest, BadInputIsRejectedAndCounted) {
  GaitParameterEkf dut(Options(GaitModel::kHelix));
  std::vector<double> z = Measure(dut.gait(), {0.0, 1.2, 0.015});
  EXPECT_EQ(dut.Update(At(0.05, z)), GaitEkfStatus::kNotInitialized);
  dut.Reset(0, std::vector<double>{0.0, 1.2, 0.015}, std::vector<double>{0.2, 0, 0});
  ASSERT_EQ(dut.Update(At(0.05, z)), GaitEkfStatus::kOk);
  const GaitStateVector x = dut.state();
  const GaitStateMatrix P = dut.covariance();

  std::vector<double> bad = z;
  bad[3] = kNaN;
  EXPECT_EQ(dut.Update(At(0.10, bad)), GaitEkfStatus::kRejectedNonFinite);
  bad[3] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(dut.Update(At(0.10, bad)), GaitEkfStatus::kRejectedNonFinite);
  EXPECT_EQ(dut.Update(At(kNaN, z)), GaitEkfStatus::kRejectedNonFinite);
  const std::vector<double> nan_cmd = {kNaN, 0, 0};
  EXPECT_EQ(dut.Update(At(0.10, z), Rates(nan_cmd)), GaitEkfStatus::kRejectedNonFinite);
  EXPECT_EQ(dut.Update(At(0.05, z)), GaitEkfStatus::kRejectedDuplicateTimestamp);
  EXPECT_EQ(dut.Update(At(0.04, z)), GaitEkfStatus::kRejectedDt);
  EXPECT_EQ(dut.Update(At(0.10, std::vector<double>(15, 0.0))), GaitEkfStatus::kRejectedSize);
  const std::vector<double> short_cmd = {0.2, 0};
  EXPECT_EQ(dut.Update(At(0.10, z), Commanded(short_cmd)), GaitEkfStatus::kRejectedSize);
  std::array<bool, 15> short_mask{};
  EXPECT_EQ(dut.Update(At(0.10, z, short_mask)), GaitEkfStatus::kRejectedSize);

  EXPECT_EQ(dut.count(GaitEkfStatus::kRejectedNonFinite), 4u);
  EXPECT_EQ(dut.count(GaitEkfStatus::kRejectedDuplicateTimestamp), 1u);
  EXPECT_EQ(dut.count(GaitEkfStatus::kRejectedDt), 1u);
  EXPECT_EQ(dut.count(GaitEkfStatus::kRejectedSize), 3u);
  EXPECT_EQ(dut.count(GaitEkfStatus::kNotInitialized), 1u);
  EXPECT_EQ(dut.count(GaitEkfStatus::kOk), 1u);
  EXPECT_EQ(dut.last_status(), GaitEkfStatus::kRejectedSize);
  EXPECT_EQ((dut.state() - x).norm(), 0.0);
  EXPECT_EQ((dut.covariance() - P).norm(), 0.0);
  EXPECT_DOUBLE_EQ(dut.time_s(), 0.05);

  // A NaN in a joint marked missing is not read.
  bad = z;
  bad[3] = kNaN;
  std::array<bool, 16> mask{};
  mask.fill(true);
  mask[3] = false;
  EXPECT_EQ(dut.Update(At(0.10, bad, mask)), GaitEkfStatus::kOk);
  EXPECT_EQ(dut.used_joints(), 15);
}

// A step so long that Q overflows: the covariance is reset to P0 around the predicted mean.
TEST(GaitParameterEkfTest, OverflowResetsCovarianceToPrior) {
  GaitParameterEkf dut(Options(GaitModel::kHelix));
  dut.Reset(0, std::vector<double>{0.0, 1.2, 0.015}, std::vector<double>{0.2, 0, 0});
  const GaitStateMatrix P0 = dut.covariance();
  const double t = 1e120;  // dt^3 overflows
  EXPECT_EQ(dut.Update(At(t, Measure(dut.gait(), {0.0, 1.2, 0.015}))), GaitEkfStatus::kResetCovariance);
  EXPECT_EQ(dut.count(GaitEkfStatus::kResetCovariance), 1u);
  EXPECT_EQ((dut.covariance() - P0).norm(), 0.0);
  EXPECT_TRUE(dut.state().allFinite());
  EXPECT_NEAR(dut.params()[0], 0.2 * t, 1e-3 * 0.2 * t);
  EXPECT_TRUE(Accepted(dut.last_status()));
}

// Commanded parameters are differentiated for (3.7), with phi unwrapped across +-pi (gait spec
// 5.4, P3: no 2 pi / dt spike), and the phi estimate stays wrapped in [-pi, pi).
TEST(GaitParameterEkfTest, CommandedParametersDifferentiatedWithPhiUnwrapped) {
  GaitParameterEkf dut(Options(GaitModel::kPipeCrawlBend));
  const double phi_rate = 0.6;  // rad/s, sweeps through pi at t ~ 0.6 s
  auto truth_at = [&](double t) {
    return std::vector<double>{0.3 * t, 5.6, 1.75, 8.0, Wrap(2.8 + phi_rate * t), 0.3, 0.1};
  };
  dut.Reset(0, truth_at(0), std::vector<double>{0.3, 0, 0, 0, phi_rate, 0, 0});
  Rng rng(4);
  double max_phi_rate = 0, max_phi_err = 0;
  for (int k = 1; k <= 200; ++k) {
    const double t = k * kDt;
    const auto truth = truth_at(t);
    ASSERT_EQ(dut.Update(At(t, Measure(dut.gait(), truth, &rng, 0.01)), Commanded(truth)), GaitEkfStatus::kOk);
    max_phi_rate = std::max(max_phi_rate, std::abs(dut.rates_per_s()[kBendDirection_rad]));
    max_phi_err = std::max(max_phi_err, std::abs(Wrap(dut.params()[kBendDirection_rad] - truth[kBendDirection_rad])));
    EXPECT_GE(dut.params()[kBendDirection_rad], -kPi);
    EXPECT_LT(dut.params()[kBendDirection_rad], kPi);
  }
  EXPECT_LT(max_phi_rate, phi_rate + 0.2);
  EXPECT_LT(max_phi_err, 0.03);  // E6's phi bound
}

// Bounds: sigma clamped from below; the phase wrap option; mu never clamped.
TEST(GaitParameterEkfTest, ParameterBounds) {
  GaitParameterEkfOptions o = Options(GaitModel::kPipeCrawlBend);
  GaitParameterEkf dut(o);
  dut.Reset(0, std::vector<double>{3.7, 5.6, 1.75, 8.0, 4.0, 1.4, 0.001}, std::vector<double>(7, 0.0));
  EXPECT_EQ(dut.params()[kBendWidth_SL], o.min_bend_width_SL);
  EXPECT_NEAR(dut.params()[kBendDirection_rad], 4.0 - 2 * kPi, 1e-15);
  EXPECT_EQ(dut.params()[kBendLocation_SL], 1.4);
  EXPECT_EQ(dut.params()[kGamma_cycles], 3.7);  // odometer by default
  o.wrap_phase = true;
  GaitParameterEkf wrapped(o);
  wrapped.Reset(0, std::vector<double>{3.7, 5.6, 1.75, 8.0, 0.0, -0.3, 0.1}, std::vector<double>(7, 0.0));
  EXPECT_NEAR(wrapped.params()[kGamma_cycles], 0.7, 1e-12);
  EXPECT_EQ(wrapped.params()[kBendLocation_SL], -0.3);
}

// Update() allocates nothing: m = 64, every model, missing joints, commands, the reset path.
TEST(GaitParameterEkfTest, UpdateDoesNotAllocate) {
  for (GaitModel model : {GaitModel::kSerpenoid, GaitModel::kHelix, GaitModel::kPipeCrawl, GaitModel::kPipeCrawlBend}) {
    for (auto missing : {MissingJoints::kDropRows, MissingJoints::kInflateVariance}) {
      GaitParameterEkfOptions o = Options(model, 64);
      o.missing_joints = missing;
      o.process_jacobian = GaitProcessJacobian::kExact;
      GaitParameterEkf dut(o);
      const int p = ParameterCount(model);
      std::vector<double> params(static_cast<std::size_t>(p), 0.1), rates(static_cast<std::size_t>(p), 0.0);
      params[1] = model == GaitModel::kHelix ? 1.0 : 0.5;
      if (model == GaitModel::kPipeCrawlBend) params = {0.0, 5.6, 1.75, 8.0, 0.5, 0.3, 0.1};
      dut.Reset(0, params, rates);
      std::vector<double> z(64);
      dut.gait().Evaluate(params, z);
      std::array<bool, 64> mask{};
      mask.fill(true);
      mask[7] = false;
      std::array<bool, 64> none{};
      {
        testing::LimitMalloc guard;
        for (int k = 1; k <= 20; ++k) {
          const GaitEkfStatus s = k % 3 == 0 ? dut.Update(At(k * kDt, z, mask), Commanded(params))
                                             : dut.Update(At(k * kDt, z), Rates(rates));
          EXPECT_EQ(s, GaitEkfStatus::kOk);
        }
        EXPECT_EQ(dut.Update(At(1.5, z, none)), GaitEkfStatus::kNoJoints);
        EXPECT_EQ(dut.Update(At(1.5, z)), GaitEkfStatus::kRejectedDuplicateTimestamp);
        EXPECT_EQ(dut.Update(At(1e120, z)), GaitEkfStatus::kResetCovariance);
        EXPECT_EQ(guard.allocations(), 0) << ToString(model);
      }
    }
  }
}

TEST(GaitParameterEkfTest, BadOptionsThrowNamingTheOption) {
  auto expect_throw = [](const GaitParameterEkfOptions& o, const std::string& needle) {
    try {
      GaitParameterEkf dut(o);
      ADD_FAILURE() << "no throw for " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  GaitParameterEkfOptions o;
  o.mixing_lambda = 1.5;
  expect_throw(o, "mixing_lambda");
  o = {};
  o.joint_variance_rad2 = 0;
  expect_throw(o, "joint_variance_rad2");
  o = {};
  o.process_noise.bend_width_SL2_per_s3 = -1;
  expect_throw(o, "process_noise.bend_width_SL2_per_s3");
  o = {};
  o.gait.model = GaitModel::kSerpenoid;
  o.process_noise.serp_delta_rad2_per_s3 = kNaN;
  expect_throw(o, "serp_delta_rad2_per_s3");
  o = {};
  o.min_bend_width_SL = 0;
  expect_throw(o, "min_bend_width_SL");
  o = {};
  o.gait.joint_count = 65;
  expect_throw(o, "joint_count");
  o = {};
  o.default_initial_variance = -1;
  expect_throw(o, "default_initial_variance");

  GaitParameterEkf dut;
  const std::vector<double> two(2, 0.0), seven(7, 0.0);
  EXPECT_THROW(dut.Reset(0, two, seven), std::invalid_argument);
  EXPECT_THROW(dut.Reset(0, seven, seven, two), std::invalid_argument);
  EXPECT_THROW(dut.Reset(kNaN, seven, seven), std::invalid_argument);
  EXPECT_THROW(dut.Reset(0, seven, seven, std::vector<double>(14, 0.0)), std::invalid_argument);
}

// End to end: a helix gait commanded at 100 Hz to 16 emulated SEA Snake modules (low-gain
// position loops, so the shape lags the command), the EKF at 20 Hz on the reported joint angles
// (0.01 rad host-visible noise). The reference is the least-squares fit of the gait to the
// emulator's TRUE joint angles (Gauss-Newton): the EKF must agree with it to 4 snapshot sigmas
// of the 0.01 rad noise, and its fitted shape must match the true angles within the fit's own
// residual plus 0.01 rad.
TEST(GaitParameterEkfTest, EstimatesHelixCommandedToEmulatedChain) {
  vcan_sim::ChainConfig cfg;
  cfg.num_modules = 16;
  cfg.seed = 77;
  cfg.module.sensors.reported_position_noise_rad = 0.01;
  vcan_sim::Chain chain(cfg);
  GaitParameterEkf dut(Options(GaitModel::kHelix));
  const GaitFunction& g = dut.gait();
  const double omega = 0.1, amp = 0.5, nu = 0.015;
  auto command_at = [&](double t) { return std::vector<double>{omega * t, amp, nu}; };
  std::vector<double> cmd(16);
  bool started = false;
  double worst_sigmas = 0, worst_shape_excess = 0;
  int checked = 0;
  for (int tick = 0; tick <= 20000; ++tick) {
    const double t = chain.time_s();
    if (tick % 10 == 0) {
      g.Evaluate(command_at(t), cmd);
      for (int i = 0; i < 16; ++i) {
        vcan_sim::CommandUpdate u;
        u.has_position = true;
        u.position_rad = cmd[static_cast<std::size_t>(i)];
        ASSERT_TRUE(chain.module(i).SubmitCommand(u));
      }
    }
    if (tick % 50 == 0 && tick >= 2000) {  // from 2 s on, when the chain has reached the gait
      std::vector<double> z(16), truth(16);
      for (int i = 0; i < 16; ++i) {
        z[static_cast<std::size_t>(i)] = chain.module(i).snapshot().reported_position_rad;
        truth[static_cast<std::size_t>(i)] = chain.truth().modules[static_cast<std::size_t>(i)].joint_angle_rad;
      }
      const std::vector<double> rates = {omega, 0, 0};
      if (!started) {
        dut.Reset(t, command_at(t), rates);  // gait spec 3.7: start from the commands
        started = true;
        chain.Step();
        continue;
      }
      ASSERT_EQ(dut.Update(At(t, z), Commanded(command_at(t))), GaitEkfStatus::kOk);
      if (t < 5.0) {
        chain.Step();
        continue;
      }
      // Least-squares fit of the gait to the true angles, from the EKF's estimate.
      std::vector<double> fit(dut.params().begin(), dut.params().end());
      GaitJacobian J;
      std::vector<double> h(16);
      for (int it = 0; it < 10; ++it) {
        g.Evaluate(fit, h, &J);
        Eigen::VectorXd r(16);
        for (int i = 0; i < 16; ++i) r(i) = truth[static_cast<std::size_t>(i)] - h[static_cast<std::size_t>(i)];
        const Eigen::MatrixXd H = J;
        const Eigen::VectorXd step = (H.transpose() * H).ldlt().solve(H.transpose() * r);
        for (int j = 0; j < 3; ++j) fit[static_cast<std::size_t>(j)] += step(j);
      }
      g.Evaluate(fit, h);
      std::vector<double> est(16);
      g.Evaluate(dut.params(), est);
      double fit_rms = 0, est_rms = 0;
      for (std::size_t i = 0; i < 16; ++i) {
        fit_rms += std::pow(truth[i] - h[i], 2) / 16;
        est_rms += std::pow(truth[i] - est[i], 2) / 16;
      }
      worst_shape_excess = std::max(worst_shape_excess, std::sqrt(est_rms) - std::sqrt(fit_rms));
      const Eigen::MatrixXd snap = SnapshotCovariance(g, fit, 0.01);
      for (int j = 0; j < 3; ++j) {
        worst_sigmas = std::max(worst_sigmas, std::abs(dut.params()[static_cast<std::size_t>(j)] -
                                                       fit[static_cast<std::size_t>(j)]) /
                                                  std::sqrt(snap(j, j)));
      }
      ++checked;
    }
    chain.Step();
  }
  EXPECT_GT(checked, 250);
  EXPECT_LT(worst_sigmas, 4.0);
  EXPECT_LT(worst_shape_excess, 0.01);
  std::printf("emulated chain: worst |EKF - LS fit of truth| %.2f snapshot sigmas; worst shape excess %.4f rad; "
              "A estimate %.3f (commanded %.3f)\n",
              worst_sigmas, worst_shape_excess, dut.params()[1], amp);
}

}  // namespace
}  // namespace snake::estimators
