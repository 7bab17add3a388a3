#include "snake/vcan_sim/modified_pid.h"

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

// T16: Kp = 1, Ki = Kd = 0, DZ = 0.1, Punch = 0.2, Max = 1.0.
TEST(ModifiedPidTest, DeadzonePunchAndMaxMapT16) {
  PidGains g{1.0, 0, 0, 0.1, 0.2, 1.0, kNaN, true, false};
  const auto out = [&](double e) {
    PidState s;
    return PidStep(g, &s, e, 0.0, 1e-3);
  };
  EXPECT_DOUBLE_EQ(out(0.00), 0.0);
  EXPECT_DOUBLE_EQ(out(0.05), 0.0);
  EXPECT_DOUBLE_EQ(out(0.10), 0.0);  // boundary inclusive
  EXPECT_NEAR(out(0.1001), 0.3001, 1e-12);
  EXPECT_NEAR(out(0.15), 0.35, 1e-12);
  EXPECT_NEAR(out(-0.15), -0.35, 1e-12);
  EXPECT_NEAR(out(0.5), 0.70, 1e-12);
  EXPECT_NEAR(out(-0.5), -0.70, 1e-12);
  EXPECT_NEAR(out(0.8), 1.0, 1e-12);   // clamped from 1.0
  EXPECT_NEAR(out(0.9), 1.0, 1e-12);   // clamped from 1.1
  EXPECT_NEAR(out(-2.0), -1.0, 1e-12);
  g.punch = 0;
  EXPECT_NEAR(out(0.15), 0.15, 1e-12);
  g.punch = 0.2;
  g.shifted_deadzone = true;  // alternative (a)
  EXPECT_NEAR(out(0.15), 0.25, 1e-12);
}

// T17: Kp = 1, Ki = 10/s, Max = L = 1, dt = 1 ms.
TEST(ModifiedPidTest, AntiWindupT17) {
  const PidGains g{1.0, 10.0, 0, 0, 0, 1.0, 1.0, true, false};
  PidState s;
  const double dt = 1e-3;
  for (int i = 0; i < 1000; ++i) {  // phase 1: e = 2 for 1 s
    EXPECT_DOUBLE_EQ(PidStep(g, &s, 2.0, 0.0, dt), 1.0);
    EXPECT_DOUBLE_EQ(s.integral, 0.0);  // |u_PD| = 2 >= L: no headroom
  }
  int saturated_at = -1;
  for (int i = 0; i < 500; ++i) {  // phase 2: e = 0.5
    const double u = PidStep(g, &s, 0.5, 0.0, dt);
    if (saturated_at < 0 && s.integral >= 0.5 - 1e-12) saturated_at = i + 1;
    if (saturated_at > 0) {
      EXPECT_NEAR(u, 1.0, 1e-12);
    }
  }
  EXPECT_NEAR(saturated_at, 100, 1);  // ramps at Ki e = 5/s, saturates at 0.5 after 0.1 s
  EXPECT_NEAR(s.integral, 0.5, 1e-12);
  for (int i = 0; i < 100; ++i) {  // phase 3: e = 0
    EXPECT_NEAR(PidStep(g, &s, 0.0, 0.0, dt), 0.5, 1e-12);
  }
  EXPECT_NEAR(s.integral, 0.5, 1e-12);  // a naive integrator would hold 20 here
}

// T18: a target step with constant measurement gives no derivative spike on measurement, and
// Kd * de / dt with the D-on-error option.
TEST(ModifiedPidTest, DerivativeOnMeasurementT18) {
  PidGains g{0, 0, 0.5, 0, 0, 100.0, kNaN, true, false};
  PidState s;
  PidStep(g, &s, 0.0, 0.2, 1e-3);
  PidStep(g, &s, 1.0, 0.2, 1e-3);  // target steps 0 -> 1
  EXPECT_DOUBLE_EQ(s.d_term, 0.0);
  g.d_on_measurement = false;
  PidState e;
  PidStep(g, &e, 0.0, 0.2, 1e-3);
  PidStep(g, &e, 1.0, 0.2, 1e-3);
  EXPECT_NEAR(e.d_term, 0.5 * 1.0 / 1e-3, 1e-9);
}

TEST(ModifiedPidTest, FirstStepHasNoDerivativeAndResetForgets) {
  const PidGains g{1.0, 5.0, 1.0, 0, 0, 10.0, kNaN, true, false};
  PidState s;
  PidStep(g, &s, 1.0, 0.0, 1e-3);
  EXPECT_DOUBLE_EQ(s.d_term, 0.0);
  EXPECT_GT(s.integral, 0.0);
  PidReset(&s);
  EXPECT_TRUE(s.first);
  EXPECT_DOUBLE_EQ(s.integral, 0.0);
}

}  // namespace
}  // namespace snake::vcan_sim
