#include "snake/vcan_sim/sea_plant.h"

#include <cmath>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

// T5: derived SEA quantities of Table 8.1 (+-0.1 %).
TEST(SeaPlantTest, DerivedQuantitiesT5) {
  const SeaPlantParams p = SeaPlantParams::ThesisModelA();
  const SeaPlant plant(p);
  const double J = plant.reflected_inertia_kgm2();
  EXPECT_NEAR(J, 0.0621185, 0.0621185e-3);
  const double fn = std::sqrt(p.spring_constant_Nm_rad / J) / (2 * kPi);
  EXPECT_NEAR(fn, 1.8062, 1.8062e-3);
  const double zeta = (p.motor_damping_Nms_rad + p.spring_damping_Nms_rad) /
                      (2 * std::sqrt(p.spring_constant_Nm_rad * J));
  EXPECT_NEAR(zeta, 0.3688, 0.3688e-3);
}

// Free, released actuator (PWM 0, no load): the passive motor-spring mode rings at the
// analytic frequency sqrt(k_s / J) with J = eta^2 I_m when the output is clamped.
TEST(SeaPlantTest, PassiveModeFrequencyMatchesTheModel) {
  SeaPlantParams p = SeaPlantParams::ThesisModelA();
  p.clamped_output = true;
  p.motor_damping_Nms_rad = 0;
  p.spring_damping_Nms_rad = 0;
  SeaPlant plant(p);
  plant.mutable_state()->motor_rad = 0.1;
  // Count zero crossings of the deflection over 5 s.
  int crossings = 0;
  double prev = 0.1;
  for (int i = 0; i < 5000; ++i) {
    plant.Step(0, 0, 1e-3);
    const double d = plant.state().motor_rad;
    if ((d > 0) != (prev > 0)) ++crossings;
    prev = d;
  }
  const double f = crossings / 2.0 / 5.0;
  EXPECT_NEAR(f, 1.8062, 0.1);  // counting resolution: one crossing in 5 s = 0.1 Hz
  // Semi-implicit Euler conserves energy: no artificial growth or decay over 5 s.
  const double w = std::sqrt(8.0 / plant.reflected_inertia_kgm2());
  EXPECT_NEAR(std::hypot(plant.state().motor_rad, plant.state().motor_rate_rad_s / w), 0.1, 1e-3);
}

// The voltage-drive motor (External constants, spec 1.4): stall torque 6.72 N*m, stall current
// 0.687 A at 48 V, no-load output speed 3.24 rad/s.
TEST(SeaPlantTest, VoltageDriveStallAndNoLoadT22) {
  SeaPlantParams p;
  p.clamped_output = true;  // stall: the output cannot move, the spring winds up
  p.spring_constant_Nm_rad = 1e4;  // stiff, so the motor is effectively stalled
  p.spring_damping_Nms_rad = 50;
  p.motor_damping_Nms_rad = 0;
  SeaPlant stall(p);
  for (int i = 0; i < 500; ++i) stall.Step(1.0, 0, 1e-3);
  EXPECT_NEAR(stall.state().winding_current_A, 48.0 / 69.9, 1e-3);  // 0.6867 A
  EXPECT_NEAR(stall.state().motor_torque_Nm, 6.72, 0.01);
  // T22: P = I^2 R at stall = 32.96 W.
  const double i_stall = stall.state().winding_current_A;
  EXPECT_NEAR(i_stall * i_stall * 69.9, 32.96, 0.05);

  SeaPlantParams q;
  q.motor_damping_Nms_rad = 0;
  q.load_inertia_kgm2 = 0.001;
  SeaPlant free(q);
  double mean_rate = 0;
  for (int i = 0; i < 400; ++i) {  // 0.4 s: before the joint stop; average the last 0.1 s
    free.Step(1.0, 0, 1e-3);       // (the light load rings on the spring around the mean)
    if (i >= 300) mean_rate += free.state().output_rate_rad_s / 100;
  }
  ASSERT_LT(free.state().output_rad, 1.5);
  EXPECT_NEAR(free.state().motor_rate_rad_s, 3.24, 0.01);  // 30.9 rpm, Table B.1's ~33 rpm
  EXPECT_NEAR(mean_rate, 3.24, 0.01);
  EXPECT_NEAR(free.state().winding_current_A, 0.0, 0.01);
}

TEST(SeaPlantTest, ModelATorqueClamp) {
  SeaPlantParams p = SeaPlantParams::ThesisModelA();
  p.clamped_output = true;
  SeaPlant plant(p);
  plant.Step(2.0, 0, 1e-3);  // PWM beyond 1 is clamped to 1: 7 N*m
  EXPECT_NEAR(plant.state().motor_torque_Nm, 7.0, 1e-12);
  plant.Step(-0.5, 0, 1e-3);
  EXPECT_NEAR(plant.state().motor_torque_Nm, -3.5, 1e-12);
}

TEST(SeaPlantTest, JointStopHoldsTheOutputNearNinetyDegrees) {
  SeaPlantParams p = SeaPlantParams::ThesisModelA();
  p.load_inertia_kgm2 = 0.01;
  SeaPlant plant(p);
  for (int i = 0; i < 3000; ++i) plant.Step(0.5, 0, 1e-3);  // 3.5 N*m pushing outward
  // Static balance at the stop: k_stop * overshoot = spring torque (3.5 N*m at equilibrium).
  EXPECT_TRUE(plant.state().at_joint_stop);
  EXPECT_NEAR(plant.state().output_rad, kPi / 2 + 3.5 / p.stop_stiffness_Nm_rad, 2e-3);
}

TEST(SeaPlantTest, CoulombFrictionHoldsAgainstSmallTorques) {
  SeaPlantParams p = SeaPlantParams::ThesisModelA();
  p.output_friction_Nm = 0.2;
  SeaPlant plant(p);
  for (int i = 0; i < 2000; ++i) plant.Step(0.0, 0.1, 1e-3);  // 0.1 N*m < 0.2 N*m of friction
  EXPECT_LT(std::abs(plant.state().output_rate_rad_s), 0.01);
}

}  // namespace
}  // namespace snake::vcan_sim
