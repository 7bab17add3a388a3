// The module firmware in closed loop with the thesis's SEA model: the numbered test cases of
// thesis_sea_control.md section 12 (T6-T15), the watchdog and the fault latch.
#include "snake/vcan_sim/firmware.h"

#include <cmath>
#include <complex>
#include <vector>

#include <gtest/gtest.h>

#include "sea_loop.h"
#include "snake/vcan_sim/module.h"

namespace snake::vcan_sim {
namespace {

using testing::DimensionlessTorqueLoop;
using testing::Figures;
using testing::KdCritical;
using testing::SeaLoop;

constexpr double kPi = 3.14159265358979323846;

SeaPlantParams ClampedModelA() {
  SeaPlantParams p = SeaPlantParams::ThesisModelA();
  p.clamped_output = true;
  return p;
}

CommandUpdate Torque(double tau) {
  CommandUpdate u;
  u.has_torque = true;
  u.torque_Nm = tau;
  return u;
}

TEST(FirmwareTest, KdCriticalMatchesTheSpecT5) {
  EXPECT_NEAR(KdCritical(5, SeaPlantParams::ThesisModelA()), 0.36669, 0.36669e-3);
}

// T6: critically damped torque step on the clamped-output SEA.
TEST(FirmwareTest, CriticallyDampedTorqueStepT6) {
  const SeaPlantParams p = ClampedModelA();
  SeaLoop loop(DimensionlessTorqueLoop(5, KdCritical(5, p), 1.0), p);
  loop.Command(Torque(1.0));
  loop.Run(2.0);
  const auto f = Figures(loop.torque, loop.dt, 1.0);
  EXPECT_NEAR(loop.torque.back(), 1.0, 0.005);
  EXPECT_LT(f.overshoot, 0.005);
  EXPECT_NEAR(f.rise_10_90_s, 0.121, 0.121 * 0.05);
  EXPECT_NEAR(f.settling_2pct_s, 0.210, 0.021);
}

// T7: without feed-forward the P/PD loop settles at Kp / (1 + Kp) = 0.8333.
TEST(FirmwareTest, SteadyStateErrorWithoutFeedForwardT7) {
  const SeaPlantParams p = ClampedModelA();
  SeaLoop loop(DimensionlessTorqueLoop(5, KdCritical(5, p), 0.0), p);
  loop.Command(Torque(1.0));
  loop.Run(3.0);
  EXPECT_NEAR(loop.torque.back(), 5.0 / 6.0, 0.8333 * 0.005);
}

// T8: high-gain undamped loop (linear: no saturation). The spec's 79.6 % overshoot (zeta =
// 0.0723) is the continuous-time figure: it holds for a fast controller. At 1 kHz the zero-order
// hold adds a negative damping of Kp k_s T / 2 = 0.1 N*m*s/rad (the spec's own T11 analysis),
// zeta falls to (0.52 - 0.1) / 7.189 = 0.058 and the overshoot is exp(-pi zeta / sqrt(1 -
// zeta^2)) = 83.3 %.
double HighGainOvershoot(double control_hz) {
  SeaPlantParams p = ClampedModelA();
  p.torque_limit_Nm = 1e9;
  p.stall_torque_Nm = testing::kTauStallLinear;
  p.substeps = static_cast<int>(std::lround(20000.0 / control_hz));
  SeaLoop loop(DimensionlessTorqueLoop(25, 0, 0.0, testing::kTauStallLinear), p);
  loop.dt = 1.0 / control_hz;
  loop.Command(Torque(1.0));
  loop.Run(1.0);
  double peak = 0;
  for (double v : loop.torque) peak = std::max(peak, v);
  return (peak - 25.0 / 26.0) / (25.0 / 26.0);
}

TEST(FirmwareTest, HighGainUndampedOvershootT8) {
  EXPECT_NEAR(HighGainOvershoot(20000), 0.796, 0.02);
  EXPECT_NEAR(HighGainOvershoot(1000), 0.833, 0.01);
}

// Amplitude of the fundamental at frequency f over the second half of a sinusoidal run.
double ForceRatio(double kp, double kd, double ff, double amplitude, double f, double limit_Nm) {
  SeaPlantParams p = ClampedModelA();
  p.torque_limit_Nm = limit_Nm;
  SeaLoop loop(DimensionlessTorqueLoop(kp, kd, ff), p);
  const int cycles = 12;
  const int ticks = static_cast<int>(std::lround(cycles / f / loop.dt));
  std::complex<double> acc = 0;
  int n = 0;
  for (int i = 0; i < ticks; ++i) {
    const double t = i * loop.dt;
    loop.Command(Torque(amplitude * std::sin(2 * kPi * f * t)));
    loop.Run(loop.dt);
    if (i >= ticks / 2) {
      acc += loop.torque.back() * std::exp(std::complex<double>(0, -2 * kPi * f * (t + loop.dt)));
      ++n;
    }
  }
  return 2.0 * std::abs(acc) / n / amplitude;
}

// T10: critically tuned bandwidth (Model A, Kp = 5, Kd crit, FF = 1), A = 1 N*m.
TEST(FirmwareTest, CriticallyTunedBandwidthT10) {
  const double kd = KdCritical(5, ClampedModelA());
  EXPECT_NEAR(ForceRatio(5, kd, 1, 1.0, 1.0, 7.0), 0.95, 0.03);
  EXPECT_NEAR(ForceRatio(5, kd, 1, 1.0, 2.0, 7.0), 0.83, 0.03);
  EXPECT_NEAR(ForceRatio(5, kd, 1, 1.0, 3.0, 7.0), 0.68, 0.03);
  EXPECT_NEAR(ForceRatio(5, kd, 1, 1.0, 5.0, 7.0), 0.44, 0.03);
}

// T9: saturation-limited bandwidth (Model A, Kp = 25, Kd = 0, FF = 0).
TEST(FirmwareTest, SaturationLimitedBandwidthT9) {
  EXPECT_NEAR(ForceRatio(25, 0, 0, 1.0, 4.0, 7.0), 1.18, 0.05);
  EXPECT_NEAR(ForceRatio(25, 0, 0, 1.0, 5.0, 7.0), 1.28, 0.05);
  EXPECT_NEAR(ForceRatio(25, 0, 0, 1.0, 6.0, 7.0), 0.86, 0.05);
  EXPECT_NEAR(ForceRatio(25, 0, 0, 1.0, 10.0, 7.0), 0.29, 0.05);
  EXPECT_NEAR(ForceRatio(25, 0, 0, 5.0, 2.0, 7.0), 1.01, 0.05);
  EXPECT_NEAR(ForceRatio(25, 0, 0, 5.0, 3.0, 7.0), 0.83, 0.05);
  EXPECT_NEAR(ForceRatio(25, 0, 0, 5.0, 4.0, 7.0), 0.42, 0.05);
}

// Growth rate (1/s) of the oscillation envelope of y around `final`, from the peaks of |y - final|
// between t0 and t1 (least squares on log peaks).
double EnvelopeGrowth(const std::vector<double>& y, double dt, double final, double t0, double t1) {
  std::vector<std::pair<double, double>> peaks;
  for (size_t i = 1; i + 1 < y.size(); ++i) {
    const double a = std::abs(y[i - 1] - final), b = std::abs(y[i] - final), c = std::abs(y[i + 1] - final);
    const double t = static_cast<double>(i) * dt;
    if (b > a && b >= c && t >= t0 && t <= t1 && b > 1e-12) peaks.emplace_back(t, std::log(b));
  }
  double st = 0, sl = 0, stt = 0, stl = 0;
  for (auto [t, l] : peaks) {
    st += t;
    sl += l;
    stt += t * t;
    stl += t * l;
  }
  const double n = static_cast<double>(peaks.size());
  return (n * stl - st * sl) / (n * stt - st * st);
}

// T11: sampled-data damping threshold (Kp = 25, Kd = 0, FF = 0, linear, unit step, 30 s).
TEST(FirmwareTest, SampledDataDampingThresholdT11) {
  const auto run = [](double bm, double control_hz) {
    SeaPlantParams p = ClampedModelA();
    p.torque_limit_Nm = 1e9;
    p.stall_torque_Nm = testing::kTauStallLinear;
    p.motor_damping_Nms_rad = bm;
    p.substeps = static_cast<int>(std::lround(20000.0 / control_hz));  // plant stays at 20 kHz
    SeaLoop loop(DimensionlessTorqueLoop(25, 0, 0.0, testing::kTauStallLinear), p);
    loop.dt = 1.0 / control_hz;
    loop.Command(Torque(1.0));
    loop.Run(30.0);
    return loop;
  };
  for (double bm : {0.5, 0.15}) {
    const SeaLoop loop = run(bm, 1000);
    EXPECT_NEAR(loop.torque.back(), 25.0 / 26.0, 0.005) << "b_m " << bm;
  }
  const double g0 = EnvelopeGrowth(run(0.0, 1000).torque, 1e-3, 25.0 / 26.0, 5, 20);
  const double g05 = EnvelopeGrowth(run(0.05, 1000).torque, 1e-3, 25.0 / 26.0, 5, 20);
  EXPECT_NEAR(g0, 0.60, 0.60 * 0.15);
  EXPECT_NEAR(g05, 0.20, 0.20 * 0.15);
  // A 10 kHz controller with b_m = 0 stays bounded.
  const SeaLoop fast = run(0.0, 10000);
  double worst = 0;
  for (size_t i = fast.torque.size() / 2; i < fast.torque.size(); ++i) {
    worst = std::max(worst, std::abs(fast.torque[i] - 25.0 / 26.0));
  }
  EXPECT_LT(worst, 1.0);
}

FirmwareConfig CascadeConfig(double k_theta, double k_v, double ff) {
  const SeaPlantParams p = SeaPlantParams::ThesisModelA();
  FirmwareConfig c = DimensionlessTorqueLoop(5, KdCritical(5, p), ff);
  c.position = PidGains{k_theta, 0, 0, 0, 0, 100.0, kNaN, false, false};
  c.velocity = PidGains{k_v, 0, 0, 0, 0, 100.0, kNaN, false, false};
  c.position_limit_rad = 10;
  return c;
}

SeaPlantParams FreeModelA(double load_inertia) {
  SeaPlantParams p = SeaPlantParams::ThesisModelA();
  p.load_inertia_kgm2 = load_inertia;
  return p;
}

CommandUpdate Hold(double position) {
  CommandUpdate u;
  u.has_position = true;
  u.position_rad = position;
  u.has_velocity = true;
  u.velocity_rad_s = 0;
  u.has_torque = true;
  u.torque_Nm = 0;
  return u;
}

// T12: static compliance of the cascade ("low gains").
TEST(FirmwareTest, StaticComplianceT12) {
  SeaLoop with_ff(CascadeConfig(5, 0.5, 1.0), FreeModelA(0.01));
  with_ff.Command(Hold(0));
  with_ff.Run(6.0, -1.0);  // 1 N*m pulling the output negative
  EXPECT_NEAR(with_ff.position.back(), -0.2, 0.2 * 0.005);
  EXPECT_NEAR(with_ff.torque.back(), 1.0, 0.005);
  SeaLoop without(CascadeConfig(5, 0.5, 0.0), FreeModelA(0.01));
  without.Command(Hold(0));
  without.Run(6.0, -1.0);
  EXPECT_NEAR(without.position.back(), -0.24, 0.24 * 0.005);
}

// T13: position step 0 -> 0.2 rad of the cascade on a free load (reference simulation, +-15 %).
TEST(FirmwareTest, PositionStepT13) {
  struct Case {
    double inertia, k_v, overshoot, rise, settling;
  };
  for (const Case& c : {Case{0.01, 0.5, 0.063, 0.091, 0.73}, Case{0.1, 1.0, 0.084, -1, 0.86}}) {
    SeaLoop loop(CascadeConfig(5, c.k_v, 1.0), FreeModelA(c.inertia));
    loop.Command(Hold(0.2));
    loop.Run(4.0);
    const auto f = Figures(loop.position, loop.dt, 0.2);
    EXPECT_NEAR(loop.position.back(), 0.2, 0.001) << c.inertia;
    EXPECT_NEAR(f.overshoot, c.overshoot, c.overshoot * 0.15) << c.inertia;
    if (c.rise > 0) {
      EXPECT_NEAR(f.rise_10_90_s, c.rise, c.rise * 0.15) << c.inertia;
    }
    EXPECT_NEAR(f.settling_2pct_s, c.settling, c.settling * 0.15) << c.inertia;
  }
  // Light load: no overshoot, rise 0.21 s, settling 0.39 s.
  SeaLoop light(CascadeConfig(5, 0.5, 1.0), FreeModelA(0.001));
  light.Command(Hold(0.2));
  light.Run(4.0);
  const auto f = Figures(light.position, light.dt, 0.2);
  EXPECT_LT(f.overshoot, 0.01);
  EXPECT_NEAR(f.rise_10_90_s, 0.21, 0.21 * 0.15);
  EXPECT_NEAR(f.settling_2pct_s, 0.39, 0.39 * 0.15);
  // Without velocity damping the step does not settle within 4 s.
  SeaLoop undamped(CascadeConfig(5, 0.0, 1.0), FreeModelA(0.01));
  undamped.Command(Hold(0.2));
  undamped.Run(4.0);
  EXPECT_GT(Figures(undamped.position, undamped.dt, 0.2).settling_2pct_s, 3.9);
}

// T14: feed-forward torque only: the outer loops are disabled by their absent setpoints.
TEST(FirmwareTest, FeedForwardOnlyT14) {
  const SeaPlantParams p = ClampedModelA();
  SeaLoop loop(DimensionlessTorqueLoop(5, KdCritical(5, p), 1.0), p);
  loop.firmware.mutable_config()->position.kp = 100;  // would dominate if it ran
  loop.Command(Torque(2.0));
  loop.Run(2.0);
  EXPECT_NEAR(loop.torque.back(), 2.0, 0.01);
  EXPECT_TRUE(std::isnan(loop.firmware.status().position_command_rad));
}

// T15: setpoints at 100 Hz are each used for exactly 10 control ticks (zero-order hold).
TEST(FirmwareTest, ZeroOrderHoldOfSetpointsT15) {
  const SeaPlantParams p = ClampedModelA();
  SeaLoop loop(DimensionlessTorqueLoop(5, KdCritical(5, p), 1.0), p);
  std::vector<double> used;
  for (int k = 0; k < 20; ++k) {
    for (int tick = 0; tick < 10; ++tick) {
      if (tick == 0) loop.Command(Torque(0.01 * k));
      loop.Run(loop.dt);
      used.push_back(loop.firmware.status().torque_command_Nm);
    }
  }
  for (int k = 0; k < 20; ++k) {
    for (int tick = 0; tick < 10; ++tick) EXPECT_DOUBLE_EQ(used[static_cast<size_t>(10 * k + tick)], 0.01 * k);
  }
}

// ---- watchdog and faults ----

SensorReadings Still(double position = 0.1) {
  SensorReadings r;
  r.output_rad = position;
  r.motor_rad = position;
  return r;
}

TEST(FirmwareTest, LifetimeExpiryFollowsThePolicy) {
  for (LifetimePolicy policy : {LifetimePolicy::kZeroTorque, LifetimePolicy::kHoldPosition,
                                LifetimePolicy::kDamp}) {
    FirmwareConfig c;
    c.command_lifetime_ms = 100;
    c.lifetime_policy = policy;
    Firmware fw(c);
    CommandUpdate u;
    u.has_position = true;
    u.position_rad = 0.5;
    ASSERT_TRUE(fw.ApplyCommand(u, 0.0));
    double t = 0;
    for (; t < 0.099; t += 1e-3) fw.Tick(Still(), t, 1e-3);
    EXPECT_FALSE(fw.status().command_expired);
    for (; t < 0.2; t += 1e-3) fw.Tick(Still(), t, 1e-3);
    const FirmwareStatus& s = fw.status();
    EXPECT_TRUE(s.command_expired);
    EXPECT_NE(s.fault_mask & protocol::FaultMaskBit(protocol::FaultCode::kCommandExpired), 0u);
    switch (policy) {
      case LifetimePolicy::kZeroTorque:
        EXPECT_TRUE(std::isnan(s.position_command_rad));
        EXPECT_EQ(s.pwm, 0.0);
        break;
      case LifetimePolicy::kHoldPosition:
        EXPECT_DOUBLE_EQ(s.position_command_rad, 0.1);  // where the joint was, not 0.5
        break;
      case LifetimePolicy::kDamp:
        EXPECT_TRUE(std::isnan(s.position_command_rad));
        EXPECT_DOUBLE_EQ(s.velocity_command_rad_s, 0.0);
        break;
    }
    // Latched: new motion is refused until the fault is cleared.
    EXPECT_FALSE(fw.ApplyCommand(u, t));
    EXPECT_EQ(fw.ClearFaults(), 0u);
    EXPECT_TRUE(fw.ApplyCommand(u, t));
  }
}

TEST(FirmwareTest, ZeroLifetimeDisablesTheWatchdog) {
  FirmwareConfig c;
  c.command_lifetime_ms = 0;
  Firmware fw(c);
  fw.ApplyCommand(Torque(0.1), 0.0);
  for (double t = 0; t < 5; t += 1e-3) fw.Tick(Still(), t, 1e-3);
  EXPECT_FALSE(fw.status().command_expired);
}

TEST(FirmwareTest, OverTemperatureDeratesThenFaultsAndStaysLatchedWhileHot) {
  FirmwareConfig c;
  c.command_lifetime_ms = 0;
  Firmware fw(c);
  fw.ApplyCommand(Torque(5.0), 0.0);
  SensorReadings r = Still();
  r.current_A = 0.7;  // stall current: 34 W into the winding
  r.board_C = 30;
  bool derated = false;
  double t = 0;
  for (; t < 60 && !(fw.status().fault_mask & protocol::FaultMaskBit(protocol::FaultCode::kOverTemperature)); t += 1e-3) {
    fw.Tick(r, t, 1e-3);
    if (fw.status().pwm_limit < 1 && fw.status().pwm_limit > 0) {
      derated = true;
      EXPECT_NE(fw.status().limit_mask & protocol::FaultMaskBit(protocol::FaultCode::kLimitThermalDerate), 0u);
      EXPECT_LE(std::abs(fw.status().pwm), fw.status().pwm_limit + 1e-12);
    }
  }
  EXPECT_TRUE(derated);
  ASSERT_NE(fw.status().fault_mask & protocol::FaultMaskBit(protocol::FaultCode::kOverTemperature), 0u);
  fw.Tick(r, t, 1e-3);
  EXPECT_EQ(fw.status().pwm, 0.0);
  EXPECT_NE(fw.ClearFaults(), 0u);  // still hot: the fault stays
  r.current_A = 0;
  for (int i = 0; i < 120000; ++i, t += 1e-3) fw.Tick(r, t, 1e-3);  // cool for 2 minutes
  EXPECT_EQ(fw.ClearFaults(), 0u);
}

TEST(FirmwareTest, SpringDeflectionLimitThenFault) {
  Firmware fw(FirmwareConfig{});
  SensorReadings r;
  r.output_rad = 0;
  r.motor_rad = 0.7;  // beyond the 0.6 rad linear range
  fw.Tick(r, 0, 1e-3);
  EXPECT_NE(fw.status().limit_mask & protocol::FaultMaskBit(protocol::FaultCode::kLimitSpringDeflection), 0u);
  EXPECT_EQ(fw.status().fault_mask, 0u);
  r.motor_rad = 1.2;  // beyond 60 degrees: the spring's ultimate strength
  fw.Tick(r, 1e-3, 1e-3);
  EXPECT_NE(fw.status().fault_mask & protocol::FaultMaskBit(protocol::FaultCode::kSpringOverDeflection), 0u);
}

TEST(FirmwareTest, NothingCommandedReleasesTheMotor) {
  Firmware fw(FirmwareConfig{});
  SensorReadings r = Still();
  r.motor_rad = 0.2;  // a deflected spring
  EXPECT_EQ(fw.Tick(r, 0, 1e-3), 0.0);
  fw.ApplyCommand(Torque(0.0), 0);
  EXPECT_NE(fw.Tick(r, 1e-3, 1e-3), 0.0);  // zero torque commanded: the loop acts
}

TEST(FirmwareTest, PositionTargetsAreClampedAndReported) {
  Firmware fw(FirmwareConfig{});
  CommandUpdate u;
  u.has_position = true;
  u.position_rad = 2.0;
  fw.ApplyCommand(u, 0);
  fw.Tick(Still(), 0, 1e-3);
  EXPECT_NE(fw.status().limit_mask & protocol::FaultMaskBit(protocol::FaultCode::kLimitPositionTarget), 0u);
}

}  // namespace
}  // namespace snake::vcan_sim

namespace snake::vcan_sim {
namespace {

// With the default sensors (0.5 mrad encoder jitter) a module holding its position must stay
// cool: the torque filter keeps the D term from turning jitter into winding current.
TEST(FirmwareTest, HoldingStillDoesNotHeatTheWinding) {
  ModuleConfig c;
  Module m(c, ModuleIdentity{}, 3);
  CommandUpdate u;
  u.has_position = true;
  u.position_rad = 0.0;
  u.has_velocity = true;
  u.velocity_rad_s = 0.0;
  double t = 0;
  double p_sum = 0;
  int n = 0;
  for (int i = 0; i < 10000; ++i, t += 1e-3) {
    if (i % 10 == 0) m.SubmitCommand(u);
    m.Tick(t, 1e-3, ImuTruth{});
    m.StepPhysics(0, 1e-3, t);
    if (i >= 5000) {
      const double cur = m.plant().state().winding_current_A;
      p_sum += cur * cur * 69.9;
      ++n;
    }
  }
  EXPECT_LT(p_sum / n, 0.3);  // watts; unfiltered this was several watts
  EXPECT_LT(m.thermal_plant().winding_C() - c.thermal.ambient_C, 1.5);
}

}  // namespace
}  // namespace snake::vcan_sim
