#include "snake/vcan_sim/thermal.h"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

// Placeholder parameters of spec 12.5: R_w 69.9 ohm, R_wh 4, C_w 2, R_hs 6, C_h 20, T_s = 30.
ThermalEstimator Estimator(double alpha = 0) {
  ThermalEstimatorParams p;
  p.copper_coefficient_per_K = alpha;
  ThermalEstimator e(p);
  e.Reset(30.0);
  return e;
}

double Heat(ThermalEstimator* e, double current, double seconds) {
  const int n = static_cast<int>(std::lround(seconds / 1e-3));
  for (int i = 0; i < n; ++i) e->Step(current, 30.0, 1e-3);
  return e->winding_C();
}

// T19: steady states T_s + P (R_wh + R_hs) and T_s + P R_hs, and the 600 s simulation.
TEST(ThermalTest, SteadyStateT19) {
  ThermalEstimator e = Estimator();
  Heat(&e, 0.3, 600);
  EXPECT_NEAR(e.power_W(), 6.2910, 1e-4);
  EXPECT_NEAR(e.winding_C(), 92.45, 0.05);
  EXPECT_NEAR(e.housing_C(), 67.31, 0.05);
  Heat(&e, 0.3, 5000);  // long after: the analytic steady state
  EXPECT_NEAR(e.winding_C(), 92.910, 0.005);
  EXPECT_NEAR(e.housing_C(), 67.746, 0.005);
  ThermalEstimator f = Estimator();
  Heat(&f, 0.2, 5600);
  EXPECT_NEAR(f.power_W(), 2.7960, 1e-4);
  EXPECT_NEAR(f.winding_C(), 57.960, 0.005);
  EXPECT_NEAR(f.housing_C(), 46.776, 0.005);
}

// T20: eigen time constants 7.23 s and 132.77 s; the 0.3 A step from equilibrium.
TEST(ThermalTest, DynamicsT20) {
  const ThermalEstimatorParams p;
  Eigen::Matrix2d A;
  A << -1 / (p.winding_to_housing_K_W * p.winding_capacity_J_K),
      1 / (p.winding_to_housing_K_W * p.winding_capacity_J_K),
      1 / (p.winding_to_housing_K_W * p.housing_capacity_J_K),
      -(1 / p.winding_to_housing_K_W + 1 / p.housing_to_sensor_K_W) / p.housing_capacity_J_K;
  Eigen::Vector2d taus = (-1.0 / A.eigenvalues().real().array()).matrix();
  if (taus(0) > taus(1)) std::swap(taus(0), taus(1));
  EXPECT_NEAR(taus(0), 7.23, 7.23e-3);
  EXPECT_NEAR(taus(1), 132.77, 132.77e-3);

  ThermalEstimator e = Estimator();
  e.Step(0.3, 30.0, 1e-3);
  EXPECT_NEAR((e.winding_C() - 30.0) / 1e-3, 3.1455, 1e-3);  // initial slope P / C_w
  e = Estimator();
  EXPECT_NEAR(Heat(&e, 0.3, 1), 32.96, 0.05);
  EXPECT_NEAR(Heat(&e, 0.3, 9), 48.39, 0.05);
  EXPECT_NEAR(Heat(&e, 0.3, 50), 65.87, 0.05);
}

// T21: with the copper coefficient the steady state rises to 116.86 degC (P = 8.686 W); the
// runaway threshold is I* = 1 / sqrt(R_tot R_w alpha) = 0.6033 A.
TEST(ThermalTest, CopperCoefficientT21) {
  ThermalEstimator e = Estimator(0.00393);
  Heat(&e, 0.3, 8000);
  EXPECT_NEAR(e.winding_C(), 116.86, 0.05);
  EXPECT_NEAR(e.power_W(), 8.686, 0.005);
  const double i_star = 1.0 / std::sqrt(10.0 * 69.9 * 0.00393);
  EXPECT_NEAR(i_star, 0.6033, 1e-4);
  ThermalEstimator runaway = Estimator(0.00393);
  Heat(&runaway, 0.65, 3000);
  EXPECT_GT(runaway.winding_C(), 300.0);  // no steady state above I*
}

// T23: derating.
TEST(ThermalTest, DeratingT23) {
  EXPECT_DOUBLE_EQ(ThermalDerating(80, 85, 100), 1.0);
  EXPECT_DOUBLE_EQ(ThermalDerating(92.5, 85, 100), 0.5);
  EXPECT_DOUBLE_EQ(ThermalDerating(101, 85, 100), 0.0);
}

// The emulator's three-node plant: at rest the module body settles at ambient + the
// electronics' own heat through R_ba; at stall power the winding heats by tens of kelvin in a
// few seconds (the shape of Fig. B.10).
TEST(ThermalTest, PlantRestAndStall) {
  ThermalPlantParams p;
  ThermalPlant rest(p);
  for (int i = 0; i < 3000000; ++i) rest.Step(0, 1e-3);  // 3000 s
  EXPECT_NEAR(rest.body_C(), p.ambient_C + p.electronics_power_W * p.body_to_ambient_K_W, 0.5);
  ThermalPlant stall(p);
  for (int i = 0; i < 4000; ++i) stall.Step(0.687, 1e-3);
  EXPECT_GT(stall.winding_C() - p.ambient_C, 40.0);
  EXPECT_LT(stall.body_C() - p.ambient_C, 2.0);
}

}  // namespace
}  // namespace snake::vcan_sim
