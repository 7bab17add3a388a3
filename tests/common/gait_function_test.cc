// The gait function (the gaits' generator and the gait-parameter EKF's measurement model): the
// spec's numbered gait cases (thesis_gaits_compliance.md section 7, G1-G8, E7, P4, P5) with their
// values and tolerances, and the analytic Jacobian against central differences for random
// parameters.
#include "snake/common/gait_function.h"

#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "snake/testing/gait_spec_cases.h"

#include "snake/common/random.h"

namespace snake::common {
namespace {

using testing::ExpectAngles;

constexpr double kPi = std::numbers::pi;

GaitFunction Make(GaitModel model, int joints = 16) {
  GaitFunctionOptions o;
  o.model = model;
  o.joint_count = joints;
  return GaitFunction(o);
}

std::vector<double> Angles(const GaitFunction& g, const std::vector<double>& params) {
  std::vector<double> out(static_cast<std::size_t>(g.joint_count()));
  g.Evaluate(params, out);
  return out;
}

std::vector<double> SerpenoidAt(const SerpenoidEquation21& eq, double t) {
  std::array<double, 8> p{}, r{};
  SerpenoidFromEquation21(eq, t, p, r);
  return {p.begin(), p.end()};
}

// G1: compound serpenoid, eq. 2.1-2.2.
TEST(GaitFunctionTest, CompoundSerpenoidG1) {
  SerpenoidEquation21 eq{.beta_lat_rad = 0.1, .amplitude_lat_rad = 0.6, .omega_lat_rad_s = 2.0,
                         .nu_lat_rad_per_module = 0.4, .beta_dor_rad = -0.05, .amplitude_dor_rad = 0.3,
                         .omega_dor_rad_s = 2.0, .nu_dor_rad_per_module = 0.4, .delta_rad = kPi / 4};
  ExpectAngles(Angles(Make(GaitModel::kSerpenoid), SerpenoidAt(eq, 0.5)),
               testing::kG1Serpenoid,
               1e-6);
}

// Phase form against eq. 2.1 with different lateral and dorsal temporal frequencies.
TEST(GaitFunctionTest, SerpenoidPhaseFormCoversBothTemporalFrequencies) {
  SerpenoidEquation21 eq{.beta_lat_rad = 0.1, .amplitude_lat_rad = 0.6, .omega_lat_rad_s = 2.0,
                         .nu_lat_rad_per_module = 0.4, .beta_dor_rad = -0.05, .amplitude_dor_rad = 0.3,
                         .omega_dor_rad_s = 3.1, .nu_dor_rad_per_module = -0.7, .delta_rad = 0.3};
  const GaitFunction g = Make(GaitModel::kSerpenoid);
  for (double t : {0.0, 0.37, 2.5}) {
    const auto got = Angles(g, SerpenoidAt(eq, t));
    for (int n = 1; n <= 16; ++n) {
      const double want = n % 2 == 1
                              ? eq.beta_lat_rad + eq.amplitude_lat_rad *
                                                      std::sin(eq.omega_lat_rad_s * t + eq.nu_lat_rad_per_module * n)
                              : eq.beta_dor_rad + eq.amplitude_dor_rad *
                                                      std::sin(eq.omega_dor_rad_s * t + eq.nu_dor_rad_per_module * n +
                                                               eq.delta_rad);
      EXPECT_NEAR(got[static_cast<std::size_t>(n - 1)], want, 1e-12) << "t " << t << " n " << n;
    }
  }
}

// G2: rolling, nu = 0, delta = pi/2, A = 0.8, omega = 1 rad/s.
TEST(GaitFunctionTest, RollingG2) {
  SerpenoidEquation21 eq{.amplitude_lat_rad = 0.8, .omega_lat_rad_s = 1.0, .amplitude_dor_rad = 0.8,
                         .omega_dor_rad_s = 1.0, .delta_rad = kPi / 2};
  const GaitFunction g = Make(GaitModel::kSerpenoid);
  auto check = [&](double t, double lat, double dor, double tol) {
    const auto a = Angles(g, SerpenoidAt(eq, t));
    for (int i = 0; i < 16; ++i) {
      EXPECT_NEAR(a[static_cast<std::size_t>(i)], i % 2 == 0 ? lat : dor, tol) << "t " << t << " joint " << i;
    }
  };
  check(0.0, 0.0, 0.8, 1e-12);
  check(kPi / 2, 0.8, 0.0, 1e-12);
  check(1.0, 0.673177, 0.432242, 1e-6);
  for (double t = 0; t < 7; t += 0.31) {
    const auto a = Angles(g, SerpenoidAt(eq, t));
    for (int i = 0; i + 1 < 16; i += 2) {
      EXPECT_NEAR(a[static_cast<std::size_t>(i)] * a[static_cast<std::size_t>(i)] +
                      a[static_cast<std::size_t>(i + 1)] * a[static_cast<std::size_t>(i + 1)],
                  0.64, 1e-12);
    }
  }
}

// G3: Ch. 3 helix, 2 pi convention.
TEST(GaitFunctionTest, HelixG3) {
  const GaitFunction g = Make(GaitModel::kHelix);
  ExpectAngles(Angles(g, {0.0, 1.2, 0.015}),
               testing::kG3Helix,
               1e-6);
  const auto a = Angles(g, {0.25, 1.2, 0.015});
  ExpectAngles({a.begin(), a.begin() + 4}, testing::kG3HelixQuarterCycleFirst4, 1e-6);
}

// G4: period, travelling wave, nu = 0 is rolling with gamma = omega t / 2 pi.
TEST(GaitFunctionTest, HelixIdentitiesG4) {
  const GaitFunction g = Make(GaitModel::kHelix);
  const GaitFunction serp = Make(GaitModel::kSerpenoid);
  const double nu = 0.015;
  for (double gamma : {-0.7, 0.0, 0.13, 2.9}) {
    const auto a = Angles(g, {gamma, 1.2, nu});
    const auto b = Angles(g, {gamma + 1.0, 1.2, nu});
    const auto c = Angles(g, {gamma + 2.0 * nu, 1.2, nu});
    for (std::size_t i = 0; i < 16; ++i) {
      EXPECT_NEAR(a[i], b[i], 1e-12);
      if (i + 2 < 16) {
        EXPECT_NEAR(a[i + 2], c[i], 1e-12);
      }
    }
    const double t = gamma;  // omega = 2 pi rad/s, so omega t / 2 pi = gamma
    SerpenoidEquation21 eq{.amplitude_lat_rad = 1.2, .omega_lat_rad_s = 2 * kPi, .amplitude_dor_rad = 1.2,
                           .omega_dor_rad_s = 2 * kPi, .delta_rad = kPi / 2};
    ExpectAngles(Angles(g, {gamma, 1.2, 0.0}), Angles(serp, SerpenoidAt(eq, t)), 1e-12);
  }
}

// G5: Ch. 5 base pipe crawling, bending mode off.
TEST(GaitFunctionTest, PipeCrawlG5) {
  ExpectAngles(Angles(Make(GaitModel::kPipeCrawl), {0.0, 5.6, 1.75}),
               testing::kG5PipeCrawl,
               1e-6);
}

// G6: bend centred on lateral joint 5.
TEST(GaitFunctionTest, PipeBendG6) {
  const GaitFunction g = Make(GaitModel::kPipeCrawlBend);
  const double mu = 4.0 / 15.0;
  const auto left = Angles(g, {0.0, 5.6, 1.75, 8.0, 0.0, mu, 0.1});
  ExpectAngles(left,
               testing::kG6BendLeft,
               1e-6);
  EXPECT_NEAR(left[4], 0.5, 1e-15);  // d_l A_kappa exactly: A_l = 0 at the centre
  const auto right = Angles(g, {0.0, 5.6, 1.75, 8.0, kPi, mu, 0.1});
  ExpectAngles(right,
               testing::kG6BendRight,
               1e-6);
  const auto up = Angles(g, {0.0, 5.6, 1.75, 8.0, kPi / 2, mu, 0.1});
  EXPECT_NEAR(up[4], 0.0, 1e-15);
  EXPECT_NEAR(up[3], testing::kG6BendDorsalJoint3, 1e-6);
  EXPECT_NEAR(up[5], testing::kG6BendDorsalJoint5, 1e-6);
  for (std::size_t i = 12; i < 16; ++i) {
    EXPECT_NEAR(left[i], right[i], 1e-5);
    EXPECT_NEAR(left[i], up[i], 1e-5);
  }
}

// G7: the unit-peak Gaussian; A_l = 0 at l = mu.
TEST(GaitFunctionTest, GaussianG7) {
  EXPECT_DOUBLE_EQ(UnitGaussian(0.3, 0.3, 0.1), 1.0);
  EXPECT_NEAR(UnitGaussian(0.4, 0.3, 0.1), 0.606531, 1e-6);
  EXPECT_NEAR(UnitGaussian(0.2, 0.3, 0.1), 0.606531, 1e-6);
  EXPECT_NEAR(UnitGaussian(0.4, 0.3, 0.1, BendGaussian::kSigmaSquared), std::exp(-1.0), 1e-15);
  for (double l = -1; l <= 2; l += 0.01) EXPECT_GE(UnitGaussian(l, 0.3, 0.2), UnitGaussian(l, 0.3, 0.1));
  // Through the gait: helix only (A_kappa = 0), mu on lateral joint 5, which is then 0.
  const GaitFunction g = Make(GaitModel::kPipeCrawlBend);
  const auto a = Angles(g, {0.1, 5.6, 1.75, 0.0, 0.0, 4.0 / 15.0, 0.1});
  EXPECT_NEAR(a[4], 0.0, 1e-15);
}

// G8: the taper acts without a bend.
TEST(GaitFunctionTest, TaperActsWithoutBendG8) {
  const auto a = Angles(Make(GaitModel::kPipeCrawlBend), {0.0, 5.6, 1.75, 0.0, 0.0, 0.5, 0.1});
  EXPECT_NEAR(a[1], 0.235226, 1e-6);
  EXPECT_NEAR(a[7], 0.001964, 1e-6);
}

// P4: mu is never clamped and gives finite angles off the body; P5: a dorsal joint at mu is 0.
TEST(GaitFunctionTest, BendLocationOffBodyP4AndPlanarCentreP5) {
  const GaitFunction g = Make(GaitModel::kPipeCrawlBend);
  for (double mu : {-0.3, 1.4, 3.0}) {
    for (double v : Angles(g, {0.2, 5.6, 1.75, 8.0, 0.4, mu, 0.1})) EXPECT_TRUE(std::isfinite(v));
  }
  const double mu = g.NormalizedPosition_SL(5);  // joint n = 6, dorsal
  ASSERT_FALSE(g.IsLateral(5));
  EXPECT_NEAR(Angles(g, {0.17, 5.6, 1.75, 8.0, 0.0, mu, 0.1})[5], 0.0, 1e-15);
}

// E7: values and gradient at lateral joint 5 and dorsal joint 6.
TEST(GaitFunctionTest, JacobianE7) {
  const GaitFunction g = Make(GaitModel::kPipeCrawlBend);
  const std::vector<double> p = {0.1, 5.6, 1.75, 8.0, 0.3, 0.3, 0.1};
  std::array<double, 8> grad{};
  EXPECT_NEAR(g.AngleAndGradient(p, 4, grad), 0.449891, 1e-6);
  const std::array<double, 7> want5 = {-0.027710, -0.000351, -0.007389, 0.056482, -0.139775, -1.623178, 0.541059};
  for (std::size_t j = 0; j < 7; ++j) EXPECT_NEAR(grad[j], want5[j], 1e-6) << "parameter " << j;
  EXPECT_NEAR(g.AngleAndGradient(p, 5, grad), -0.141739, 1e-6);
  const std::array<double, 7> want6 = {0.027710, -0.000351, 0.009237, -0.017472, -0.451855, -0.348922, -0.116307};
  for (std::size_t j = 0; j < 7; ++j) EXPECT_NEAR(grad[j], want6[j], 1e-6) << "parameter " << j;
}

// The analytic Jacobian of every model (and option) against central differences, h = 1e-6.
TEST(GaitFunctionTest, AnalyticJacobianMatchesCentralDifferences) {
  Rng rng(20240605);
  struct Case {
    GaitFunctionOptions o;
    std::vector<std::pair<double, double>> ranges;
  };
  std::vector<Case> cases;
  auto add = [&](GaitModel model, std::vector<std::pair<double, double>> ranges, auto tweak) {
    GaitFunctionOptions o;
    o.model = model;
    o.joint_count = 16;
    tweak(&o);
    cases.push_back({o, std::move(ranges)});
  };
  const auto none = [](GaitFunctionOptions*) {};
  const std::vector<std::pair<double, double>> serp = {{-10, 10}, {-0.3, 0.3}, {0, 1}, {-1, 1},
                                                      {-0.3, 0.3}, {0, 1},   {-1, 1}, {-kPi, kPi}};
  const std::vector<std::pair<double, double>> helix = {{-5, 5}, {0.2, 1.6}, {0, 0.1}};
  const std::vector<std::pair<double, double>> pipe = {{-5, 5}, {2, 8}, {0.5, 2.5}, {0, 12}, {-kPi, kPi},
                                                      {-0.5, 1.5}, {0.05, 0.3}};
  add(GaitModel::kSerpenoid, serp, none);
  add(GaitModel::kSerpenoid, serp, [](GaitFunctionOptions* o) { o->head_joint_lateral = false; });
  add(GaitModel::kHelix, helix, none);
  add(GaitModel::kHelix, helix, [](GaitFunctionOptions* o) { o->helix_phase_in_cycles = false; });
  add(GaitModel::kPipeCrawl, {pipe.begin(), pipe.begin() + 3}, none);
  add(GaitModel::kPipeCrawlBend, pipe, none);
  add(GaitModel::kPipeCrawlBend, pipe, [](GaitFunctionOptions* o) {
    o->gaussian = BendGaussian::kSigmaSquared;
    o->discretization = PipeDiscretization::kMidpoints;
    o->joint_length_SL = 0.07;
  });
  const double h = 1e-6;
  for (const Case& c : cases) {
    const GaitFunction g(c.o);
    for (int trial = 0; trial < 50; ++trial) {
      std::vector<double> p;
      for (const auto& [lo, hi] : c.ranges) p.push_back(rng.Uniform(lo, hi));
      GaitJacobian J;
      std::vector<double> theta(16);
      g.Evaluate(p, theta, &J);
      ASSERT_EQ(J.rows(), 16);
      ASSERT_EQ(J.cols(), g.parameter_count());
      for (int j = 0; j < g.parameter_count(); ++j) {
        std::vector<double> hi = p, lo = p;
        hi[static_cast<std::size_t>(j)] += h;
        lo[static_cast<std::size_t>(j)] -= h;
        for (int i = 0; i < 16; ++i) {
          const double fd = (g.Angle(hi, i) - g.Angle(lo, i)) / (2 * h);
          EXPECT_NEAR(J(i, j), fd, 1e-6) << ToString(c.o.model) << " joint " << i << " parameter " << j;
        }
      }
    }
  }
}

TEST(GaitFunctionTest, ConventionsAndOptions) {
  GaitFunctionOptions o;
  o.model = GaitModel::kHelix;
  o.head_joint_lateral = false;
  const GaitFunction dorsal_first(o);
  EXPECT_FALSE(dorsal_first.IsLateral(0));
  EXPECT_TRUE(dorsal_first.IsLateral(1));
  EXPECT_NEAR(dorsal_first.Angle(std::vector<double>{0.0, 1.2, 0.015}, 0), 1.2 * std::cos(2 * kPi * 0.015), 1e-12);
  // (3.2) as printed: xi = gamma + nu n.
  o.head_joint_lateral = true;
  o.helix_phase_in_cycles = false;
  EXPECT_NEAR(GaitFunction(o).Angle(std::vector<double>{0.5, 1.2, 0.1}, 2), 1.2 * std::sin(0.5 + 0.3), 1e-12);
  // Discretisations (a) and (b).
  const GaitFunction a = Make(GaitModel::kPipeCrawl);
  EXPECT_DOUBLE_EQ(a.NormalizedPosition_SL(0), 0.0);
  EXPECT_DOUBLE_EQ(a.NormalizedPosition_SL(15), 1.0);
  EXPECT_DOUBLE_EQ(a.JointLength_SL(3), 1.0 / 16);
  o.model = GaitModel::kPipeCrawl;
  o.discretization = PipeDiscretization::kMidpoints;
  const GaitFunction b(o);
  EXPECT_DOUBLE_EQ(b.NormalizedPosition_SL(0), 0.5 / 16);
  EXPECT_DOUBLE_EQ(b.NormalizedPosition_SL(15), 15.5 / 16);
  EXPECT_EQ(ParameterCount(GaitModel::kSerpenoid), 8);
  EXPECT_EQ(ParameterCount(GaitModel::kHelix), 3);
  EXPECT_EQ(ParameterCount(GaitModel::kPipeCrawl), 3);
  EXPECT_EQ(ParameterCount(GaitModel::kPipeCrawlBend), 7);
}

TEST(GaitFunctionTest, BadOptionsThrowNamingTheOption) {
  auto expect_throw = [](const GaitFunctionOptions& o, const std::string& needle) {
    try {
      GaitFunction g(o);
      ADD_FAILURE() << "no throw for " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  GaitFunctionOptions o;
  o.joint_count = 65;
  expect_throw(o, "joint_count");
  o.joint_count = 1;  // the endpoint discretisation needs two joints
  expect_throw(o, "joint_count");
  o.joint_count = 16;
  o.joint_length_SL = std::nan("");
  expect_throw(o, "joint_length_SL");
  o = {};
  o.model = static_cast<GaitModel>(9);
  expect_throw(o, "model");
}

}  // namespace
}  // namespace snake::common
