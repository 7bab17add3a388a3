// snaked's control cycle (feedback -> estimator -> gait or compliant controller -> supervisor
// -> commands): motion only while armed, the e-stop in the very next cycle, set ramps, the
// compliance refusals, lifetimes, and no allocation per cycle (a malloc guard around Apply()
// and Step() with the SSUKF pose filter running). The closed loop against vcan_sim's chain
// checks that the commanded gait is what the modules do.
#include "snake/daemon/control_cycle.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <numbers>
#include <string>
#include <thread>
#include <vector>

#include "snake/estimators/kinematics.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/chain.h"

namespace snake::daemon {
namespace {

constexpr int kModules = 16;
constexpr double kRate = 500;
constexpr int64_t kPeriodNs = 2'000'000;

ControlCycleOptions Options(bool estimator) {
  ControlCycleOptions o;
  o.module_count = kModules;
  o.rate_hz = kRate;
  o.estimator_enabled = estimator;
  return o;
}

ControlCommand Gait(const gaits::GaitParameters& g, uint64_t seq) {
  ControlCommand c;
  c.kind = ControlCommand::Kind::kGait;
  c.gait = g;
  c.sequence = seq;
  return c;
}

// Feedback of a chain that tracks its commands exactly, lying flat (gravity along each
// module's z), still.
class Harness {
 public:
  explicit Harness(bool estimator = false) : Harness(Options(estimator)) {}
  explicit Harness(const ControlCycleOptions& options) : dut_(options), fb_(kModules), cmd_(kModules) {
    for (auto& f : fb_) {
      f.fresh = true;
      f.rx_ns = 1;
      f.position_rad = 0;
      f.velocity_rad_s = 0;
      f.torque_Nm = 0;
      f.accel_m_s2 = {0.0f, 0.0f, 9.81f};
      f.gyro_rad_s = {0.0f, 0.0f, 0.0f};
    }
    dut_.supervisor().ConfigureDone();
    dut_.supervisor().DiscoveryDone();
  }
  ControlCycleStatus Step() {
    CycleInputs in;
    in.deadline_ns = deadline_ns_;
    const ControlCycleStatus s = dut_.Step(static_cast<double>(deadline_ns_) * 1e-9, fb_, cmd_, in);
    deadline_ns_ += kPeriodNs;
    for (int i = 0; i < kModules; ++i) {
      const auto& c = cmd_[static_cast<std::size_t>(i)];
      if (c.expires_ns != 0 && std::isfinite(c.position_rad)) fb_[static_cast<std::size_t>(i)].position_rad = c.position_rad;
    }
    return s;
  }
  void Arm() {
    ArmConditions a;
    ASSERT_EQ(dut_.supervisor().RequestArm(a), "");
    Step();
    ASSERT_EQ(dut_.supervisor().state(), LifecycleState::kArmed);
  }
  ControlCycle& dut() { return dut_; }
  std::vector<drivers::JointCommand>& cmd() { return cmd_; }
  std::vector<drivers::JointFeedback>& fb() { return fb_; }
  int64_t deadline_ns() const { return deadline_ns_; }

 private:
  ControlCycle dut_;
  std::vector<drivers::JointFeedback> fb_;
  std::vector<drivers::JointCommand> cmd_;
  int64_t deadline_ns_ = 1'000'000'000;
};

TEST(ControlCycleTest, NothingIsWrittenUntilArmedAndAGaitMovesOnlyWhenArmed) {
  Harness h;
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 1)));
  for (int k = 0; k < 50; ++k) h.Step();
  for (const auto& c : h.cmd()) EXPECT_EQ(c.expires_ns, 0) << "written while ready";
  // The gait command given while disarmed was dropped, not kept for later: no implicit start.
  EXPECT_EQ(h.dut().mode(), MotionMode::kIdle);
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 2)));
  double largest = 0;
  for (int k = 0; k < 1000; ++k) {
    h.Step();
    for (const auto& c : h.cmd()) largest = std::max(largest, std::abs(static_cast<double>(c.position_rad)));
  }
  EXPECT_EQ(h.dut().mode(), MotionMode::kGait);
  // Slithering's default amplitude 0.6 rad, reached after the 1 s blend.
  EXPECT_NEAR(largest, 0.6, 0.01);
  for (const auto& c : h.cmd()) EXPECT_EQ(c.expires_ns, h.deadline_ns() - kPeriodNs + 250'000'000);
}

// The host thermal model in the loop: module 3 draws 0.5 A with its board at 40 degC and
// reports no winding temperature. Analysis (thermal.h's network, its default values): P =
// I^2 R = 17.5 W into C_w = 2 J/K through R_wh = 4 K/W, so T_w ~ 40 + 70 (1 - e^(-t/8 s)) (the
// slow housing node and copper's coefficient add a little): 48 degC at 1 s, 55.5 at 2 s. With
// safety.temperature warn 50 and max 60, the supervisor warns between 1 and 2 s, on module 3
// only, and derates its torque by (60 - T_w) / 10 (about 0.45 at 2 s). Without the model the
// supervisor sees no winding temperature and stays quiet.
TEST(ControlCycleTest, TheThermalModelWarnsAndDeratesAModuleThatReportsNoWindingTemperature) {
  for (const bool enabled : {true, false}) {
    SCOPED_TRACE(enabled ? "thermal model on" : "thermal model off");
    ControlCycleOptions o = Options(false);
    o.thermal_enabled = enabled;
    o.safety.warn_temperature_C = 50;
    o.safety.max_temperature_C = 60;
    Harness h(o);
    for (int i = 0; i < kModules; ++i) {
      auto& f = h.fb()[static_cast<std::size_t>(i)];
      f.motor_current_A = i == 3 ? 0.5f : 0.0f;
      f.board_temperature_C = 40.0f;
      f.winding_temperature_C = drivers::kNotCommanded;
    }
    h.Arm();
    for (int k = 0; k < 500; ++k) h.Step();  // 1 s
    EXPECT_EQ(h.dut().supervisor().status().temperature_warnings, 0);
    if (enabled) {
      ASSERT_NE(h.dut().thermal(), nullptr);
      EXPECT_NEAR(h.dut().thermal()->estimate(3).winding_C, 48.5, 2.5);
      EXPECT_NEAR(h.dut().thermal()->estimate(2).winding_C, 40.0, 0.5);
    } else {
      EXPECT_EQ(h.dut().thermal(), nullptr);
    }
    for (int k = 0; k < 500; ++k) h.Step();  // 2 s
    const SupervisorStatus st = h.dut().supervisor().status();
    if (enabled) {
      EXPECT_EQ(st.temperature_warnings, 1);
      EXPECT_NE(h.dut().supervisor().module_flags(3) & kModuleTemperatureWarning, 0);
      EXPECT_NEAR(h.dut().thermal()->estimate(3).winding_C, 56.0, 3.0);
      EXPECT_NEAR(h.dut().supervisor().torque_limit_scale(3), 0.45, 0.3);
      EXPECT_FLOAT_EQ(h.dut().supervisor().torque_limit_scale(2), 1.0f);
      TelemetrySnapshot snap;
      h.dut().FillSnapshot(h.fb(), &snap);
      EXPECT_NEAR(snap.modules[3].winding_estimate_degC, h.dut().thermal()->estimate(3).winding_C, 1e-9);
      EXPECT_LT(snap.modules[3].derating, 1.0);
    } else {
      EXPECT_EQ(st.temperature_warnings, 0);
      EXPECT_FLOAT_EQ(h.dut().supervisor().torque_limit_scale(3), 1.0f);
    }
    EXPECT_EQ(h.dut().supervisor().state(), LifecycleState::kArmed);  // below max: no trip yet
  }
}

TEST(ControlCycleTest, TheEStopActsInTheNextCycleOnEveryModule) {
  Harness h;
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 1)));
  for (int k = 0; k < 600; ++k) h.Step();
  std::vector<float> before(kModules);
  for (int i = 0; i < kModules; ++i) before[static_cast<std::size_t>(i)] = h.fb()[static_cast<std::size_t>(i)].position_rad;
  h.dut().supervisor().RequestEStop();
  const ControlCycleStatus s = h.Step();
  EXPECT_TRUE(s.supervisor.estopped);
  // ESTOP_HOLD: every module holds where it was measured in that cycle.
  for (int i = 0; i < kModules; ++i) {
    const auto& c = h.cmd()[static_cast<std::size_t>(i)];
    EXPECT_NE(c.expires_ns, 0) << i;
    EXPECT_FLOAT_EQ(c.position_rad, before[static_cast<std::size_t>(i)]) << i;
  }
  // From the next cycle the gait is over (no resume after a clear), and the hold stays.
  h.Step();
  EXPECT_EQ(h.dut().mode(), MotionMode::kIdle);
  for (int i = 0; i < kModules; ++i) {
    EXPECT_FLOAT_EQ(h.cmd()[static_cast<std::size_t>(i)].position_rad, before[static_cast<std::size_t>(i)]) << i;
  }
}

TEST(ControlCycleTest, SetRampsLinearlyOverItsTime) {
  Harness h;
  h.Arm();
  gaits::SlitheringParameters p;
  p.amplitude_rad = 0.3;
  ASSERT_TRUE(h.dut().Apply(Gait(p, 1)));
  h.Step();
  ControlCommand set;
  set.kind = ControlCommand::Kind::kSet;
  p.amplitude_rad = 0.6;
  set.gait = p;
  set.over_s = 1.0;
  ASSERT_TRUE(h.dut().Apply(set));
  for (int k = 0; k < 250; ++k) h.Step();  // 0.5 s
  EXPECT_NEAR(std::get<gaits::SlitheringParameters>(h.dut().gait()).amplitude_rad, 0.45, 1e-9);
  for (int k = 0; k < 300; ++k) h.Step();
  EXPECT_DOUBLE_EQ(std::get<gaits::SlitheringParameters>(h.dut().gait()).amplitude_rad, 0.6);
}

TEST(ControlCycleTest, ComplianceNeedsAGaitWithACompliantModel) {
  Harness h;
  h.Arm();
  ControlCommand on;
  on.kind = ControlCommand::Kind::kComplianceOn;
  EXPECT_FALSE(h.dut().Apply(on));  // no gait
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 1)));
  EXPECT_FALSE(h.dut().Apply(on));
  EXPECT_EQ(h.dut().reason(), "compliance has no model for the gait slithering");
  EXPECT_FALSE(HasCompliantModel(gaits::GaitKind::kSlithering));
  EXPECT_TRUE(HasCompliantModel(gaits::GaitKind::kPoleClimbing));
  EXPECT_TRUE(HasCompliantModel(gaits::GaitKind::kPipeCrawl));
}

TEST(ControlCycleTest, CompliantPoleClimbingCommandsTheEstimatePlusRho) {
  // The chain follows its commands exactly (the harness), so the EKF's A_hat follows the
  // command and the commanded A grows by rho per loop: the C1 law alpha_cmd = alpha_hat + rho
  // with no pole to stop it. Checked: the law's offset.
  Harness h;
  h.Arm();
  gaits::PoleClimbingParameters p;
  p.amplitude_rad = 0.8;
  ASSERT_TRUE(h.dut().Apply(Gait(p, 1)));
  for (int k = 0; k < 1000; ++k) h.Step();
  ControlCommand on;
  on.kind = ControlCommand::Kind::kComplianceOn;
  std::snprintf(on.names[0].text, sizeof on.names[0].text, "%s", "amplitude_rad");
  on.values[0] = 0.1;
  on.value_count = 1;
  ASSERT_TRUE(h.dut().Apply(on)) << h.dut().reason();
  for (int k = 0; k < 1500; ++k) h.Step();  // 3 s: the rho slew (0.5 rad/s) is long done
  ASSERT_EQ(h.dut().mode(), MotionMode::kCompliant);
  const double a_cmd = h.dut().compliant()->command()[1];
  const double a_hat = h.dut().gait_ekf()->params()[1];
  EXPECT_NEAR(a_cmd - a_hat, 0.1, 1e-9);
  ControlCommand off;
  off.kind = ControlCommand::Kind::kComplianceOff;
  ASSERT_TRUE(h.dut().Apply(off));
  EXPECT_EQ(h.dut().mode(), MotionMode::kGait);
  EXPECT_NEAR(std::get<gaits::PoleClimbingParameters>(h.dut().gait()).amplitude_rad, std::min(a_cmd, 1.5707963267948966),
              1e-12);
}

TEST(ControlCycleTest, StopHoldsTheLastCommandAndReleaseGoesLimp) {
  Harness h;
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 1)));
  for (int k = 0; k < 700; ++k) h.Step();
  std::vector<float> last(kModules);
  for (int i = 0; i < kModules; ++i) last[static_cast<std::size_t>(i)] = h.cmd()[static_cast<std::size_t>(i)].position_rad;
  ControlCommand stop;
  stop.kind = ControlCommand::Kind::kStop;
  ASSERT_TRUE(h.dut().Apply(stop));
  for (int k = 0; k < 100; ++k) h.Step();
  for (int i = 0; i < kModules; ++i) EXPECT_FLOAT_EQ(h.cmd()[static_cast<std::size_t>(i)].position_rad, last[static_cast<std::size_t>(i)]);
  ControlCommand release;
  release.kind = ControlCommand::Kind::kRelease;
  ASSERT_TRUE(h.dut().Apply(release));
  h.Step();
  for (const auto& c : h.cmd()) {
    EXPECT_TRUE(std::isnan(c.position_rad));
    EXPECT_EQ(c.torque_Nm, 0.0f);
  }
}

TEST(ControlCycleTest, LifetimeChangesTheExpiryOfTheNextCommands) {
  Harness h;
  h.Arm();
  ControlCommand l;
  l.kind = ControlCommand::Kind::kLifetime;
  l.value = 0.1;
  ASSERT_TRUE(h.dut().Apply(l));
  h.Step();
  const int64_t deadline = h.deadline_ns() - kPeriodNs;
  for (const auto& c : h.cmd()) EXPECT_EQ(c.expires_ns, deadline + 100'000'000);
}

ControlCommand Gains(std::initializer_list<std::pair<const char*, double>> values) {
  ControlCommand g;
  g.kind = ControlCommand::Kind::kGains;
  for (const auto& [name, value] : values) {
    std::snprintf(g.names[static_cast<std::size_t>(g.value_count)].text, sizeof g.names[0].text, "%s", name);
    g.values[static_cast<std::size_t>(g.value_count++)] = value;
  }
  return g;
}

TEST(ControlCycleTest, GainsAreHandedToTheGroupOnceAndUnknownOnesRefused) {
  Harness h;
  drivers::GainsRequest g;
  // From the start: the configured position gaits' gains (the firmware defaults 5, 0, 0.5).
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 5.0f);
  EXPECT_FLOAT_EQ(g.position_kd_Nms_rad, 0.0f);
  EXPECT_FLOAT_EQ(g.velocity_kp_Nms_rad, 0.5f);
  EXPECT_FALSE(h.dut().TakeGains(&g)) << "taken once";
  ASSERT_TRUE(h.dut().Apply(Gains({{"kp", 20.0}, {"kd", 0.5}})));
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 20.0f);
  EXPECT_FLOAT_EQ(g.position_kd_Nms_rad, 0.5f);
  EXPECT_FLOAT_EQ(g.velocity_kp_Nms_rad, 0.5f);
  EXPECT_FALSE(h.dut().TakeGains(&g)) << "taken once";
  // Only kp: the whole set goes, kd as snaked last set it.
  ASSERT_TRUE(h.dut().Apply(Gains({{"kp", 8.0}})));
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 8.0f);
  EXPECT_FLOAT_EQ(g.position_kd_Nms_rad, 0.5f);
  EXPECT_FALSE(h.dut().Apply(Gains({{"ki", 1.0}})));
  EXPECT_EQ(h.dut().reason(), "no module gain is called ki");
  EXPECT_FALSE(h.dut().Apply(Gains({})));
  EXPECT_EQ(h.dut().reason(), "gains: none given");
  EXPECT_FALSE(h.dut().TakeGains(&g));
}

ControlCommand Motion(const char* name, std::initializer_list<std::pair<const char*, double>> args) {
  ControlCommand m = Gains(args);
  m.kind = ControlCommand::Kind::kMotion;
  std::snprintf(m.motion, sizeof m.motion, "%s", name);
  return m;
}

// Roll-in-shape (9.1): tau_x = -nu theta_y, tau_y = +nu theta_x, the missing orthogonal angle
// the mean of the two neighbours (one at the ends), the two end joints weighted 2/3. With every
// lateral (even) joint at a and every dorsal (odd) one at b, an interior lateral joint gets
// -nu b and an interior dorsal one +nu a.
TEST(ControlCycleTest, RollInShapeCommandsTorquesFromTheMeasuredShapeAndStopRestoresTheGains) {
  Harness h;
  h.Arm();
  constexpr double a = 0.4, b = -0.1, nu = 2.0;
  for (int i = 0; i < kModules; ++i) h.fb()[static_cast<std::size_t>(i)].position_rad = static_cast<float>(i % 2 == 0 ? a : b);
  ASSERT_TRUE(h.dut().Apply(Motion("roll_in_shape", {{"nu", nu}, {"max_torque", 5.0}}))) << h.dut().reason();
  EXPECT_EQ(h.dut().mode(), MotionMode::kTorque);
  EXPECT_EQ(h.dut().torque_motion(), "roll_in_shape");
  drivers::GainsRequest g;
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 0.0f);   // no position loop (9.1.2)
  EXPECT_FLOAT_EQ(g.velocity_kp_Nms_rad, 0.1f);  // a small velocity gain: damping
  const ControlCycleStatus st = h.Step();
  EXPECT_EQ(st.mode, MotionMode::kTorque);
  EXPECT_EQ(st.torque_motion, gaits::LowImpedanceStatus::kOk);
  for (int i = 0; i < kModules; ++i) {
    const auto& c = h.cmd()[static_cast<std::size_t>(i)];
    EXPECT_TRUE(std::isnan(c.position_rad)) << i;
    EXPECT_EQ(c.velocity_rad_s, 0.0f) << i;
    double expected = i % 2 == 0 ? -nu * b : nu * a;
    if (i == 0 || i == kModules - 1) expected *= 2.0 / 3.0;
    EXPECT_NEAR(c.torque_Nm, expected, 1e-5) << i;
    EXPECT_NE(c.expires_ns, 0) << i;
  }
  // Gains while it runs would undo its own: refused.
  EXPECT_FALSE(h.dut().Apply(Gains({{"kp", 9.0}})));
  EXPECT_EQ(h.dut().reason(), "gains during a torque motion, which set its own: stop it first");
  ControlCommand stop;
  stop.kind = ControlCommand::Kind::kStop;
  ASSERT_TRUE(h.dut().Apply(stop));
  EXPECT_EQ(h.dut().mode(), MotionMode::kIdle);
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 5.0f);  // the position gaits' gains again
  EXPECT_FLOAT_EQ(g.position_kd_Nms_rad, 0.0f);
  EXPECT_FLOAT_EQ(g.velocity_kp_Nms_rad, 0.5f);
  h.Step();
  for (int i = 0; i < kModules; ++i) {  // it holds where the motion left it
    EXPECT_FLOAT_EQ(h.cmd()[static_cast<std::size_t>(i)].position_rad, static_cast<float>(i % 2 == 0 ? a : b)) << i;
  }
}

// A stop and a kd-only gains in the same cycle: the restore that ends the torque motion is not
// cut down to kd (the modules would keep the motion's kp = 0 under the position gaits).
TEST(ControlCycleTest, GainsAfterATorqueMotionEndsInTheSameCycleKeepTheWholeRestore) {
  Harness h;
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Motion("roll_in_shape", {{"nu", 1.0}})));
  h.Step();
  drivers::GainsRequest g;
  h.dut().TakeGains(&g);
  ControlCommand stop;
  stop.kind = ControlCommand::Kind::kStop;
  ASSERT_TRUE(h.dut().Apply(stop));
  ASSERT_TRUE(h.dut().Apply(Gains({{"kd", 0.2}})));
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 5.0f);
  EXPECT_FLOAT_EQ(g.position_kd_Nms_rad, 0.2f);
  EXPECT_FLOAT_EQ(g.velocity_kp_Nms_rad, 0.5f);
}

// An e-stop while a torque motion runs: the very cycle that engages it writes the hold and
// ends the motion, so the position gains go out with the hold, not a cycle later.
TEST(ControlCycleTest, AnEStopDuringATorqueMotionRestoresThePositionGainsInThatCycle) {
  Harness h;
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Motion("roll_in_shape", {{"nu", 1.0}})));
  h.Step();
  drivers::GainsRequest g;
  h.dut().TakeGains(&g);
  h.dut().supervisor().RequestEStop();
  const ControlCycleStatus st = h.Step();
  EXPECT_TRUE(st.supervisor.estopped);
  EXPECT_EQ(h.dut().mode(), MotionMode::kIdle);
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 5.0f);
  for (const auto& c : h.cmd()) EXPECT_TRUE(std::isfinite(c.position_rad)) << "the e-stop holds position";
}

TEST(ControlCycleTest, SlidingDrivesTheHeadAndBadMotionsAreRefusedWithTheReason) {
  Harness h;
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Motion("sliding", {{"lambda", -1.0}, {"head_amplitude", 1.5}, {"head_frequency", 3.0}})))
      << h.dut().reason();
  h.Step();  // t = 0 of the motion: the head's A sin(omega t) is 0
  EXPECT_NEAR(h.cmd()[0].torque_Nm, 0.0, 1e-6);
  for (int k = 0; k < 50; ++k) h.Step();  // 0.1 s later
  EXPECT_NEAR(h.cmd()[0].torque_Nm, 1.5 * std::sin(3.0 * 0.1), 1e-4);
  // A straight chain has no curvature to propagate: the other joints get no torque.
  for (int i = 1; i < kModules; ++i) EXPECT_NEAR(h.cmd()[static_cast<std::size_t>(i)].torque_Nm, 0.0, 1e-6) << i;
  EXPECT_EQ(h.dut().torque_motion(), "sliding");
  // A gait ends the motion (and the gains go back).
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 2)));
  EXPECT_EQ(h.dut().mode(), MotionMode::kGait);
  drivers::GainsRequest g;
  ASSERT_TRUE(h.dut().TakeGains(&g));
  EXPECT_FLOAT_EQ(g.position_kp_Nm_rad, 5.0f);

  EXPECT_FALSE(h.dut().Apply(Motion("moonwalk", {})));
  EXPECT_EQ(h.dut().reason(), "no torque motion is called moonwalk");
  EXPECT_FALSE(h.dut().Apply(Motion("roll_in_shape", {{"lambda", 1.0}})));
  EXPECT_EQ(h.dut().reason(), "roll_in_shape has no argument lambda");
  EXPECT_FALSE(h.dut().Apply(Motion("roll_in_shape", {{"nu", 0.0}})));
  EXPECT_NE(h.dut().reason().find("nu_Nm_rad"), std::string_view::npos) << h.dut().reason();
  EXPECT_EQ(h.dut().mode(), MotionMode::kGait) << "a refused motion changes nothing";
}

// The emulated modules' firmware state as this cycle's feedback (what the group I/O delivers).
void ReadFeedback(vcan_sim::Chain& chain, int64_t rx_ns, std::vector<drivers::JointFeedback>& fb) {
  for (int i = 0; i < kModules; ++i) {
    const vcan_sim::FirmwareStatus s = chain.module(i).firmware_status();
    drivers::JointFeedback& f = fb[static_cast<std::size_t>(i)];
    f.fresh = true;
    f.rx_ns = rx_ns;
    f.position_rad = static_cast<float>(s.position_rad);
    f.velocity_rad_s = static_cast<float>(s.velocity_rad_s);
    f.torque_Nm = static_cast<float>(s.torque_Nm);
    f.winding_temperature_C = static_cast<float>(s.winding_C);
    f.fault_flags = s.fault_mask;
  }
}

// Closed loop against vcan_sim's chain: from an arc in the lateral joints (phi = 0), roll-in-
// shape turns the clocking angle phi = atan2(kappa_y, kappa_x) with the sign of nu (9.1;
// gaits/low_impedance.h), the dorsal joints moved by the torques alone.
double ClockingAfterRollInShape(double nu) {
  vcan_sim::ChainConfig cc;
  cc.num_modules = kModules;
  cc.seed = 5;
  vcan_sim::Chain chain(cc);
  std::vector<drivers::JointFeedback> fb(kModules);
  std::vector<drivers::JointCommand> cmd(kModules);
  // 1 s on the modules' own position loops into the arc: lateral joints 0.4 rad, dorsal 0.
  for (int k = 0; k < 1000; ++k) {
    for (int i = 0; i < kModules; ++i) {
      vcan_sim::CommandUpdate u;
      u.has_position = true;
      u.position_rad = i % 2 == 0 ? 0.4 : 0.0;
      chain.module(i).SubmitCommand(u);
    }
    chain.Step();
  }
  ControlCycle dut(Options(false));
  dut.supervisor().ConfigureDone();
  dut.supervisor().DiscoveryDone();
  ArmConditions a;
  EXPECT_EQ(dut.supervisor().RequestArm(a), "");
  int64_t deadline = 1'000'000'000;
  for (int k = 0; k < 150; ++k) {  // 0.3 s at 500 Hz
    ReadFeedback(chain, deadline, fb);
    if (k == 1) {
      EXPECT_TRUE(dut.Apply(Motion("roll_in_shape", {{"nu", nu}}))) << dut.reason();
    }
    CycleInputs in;
    in.deadline_ns = deadline;
    dut.Step(static_cast<double>(deadline) * 1e-9, fb, cmd, in);
    drivers::GainsRequest g;
    if (dut.TakeGains(&g)) {  // what the group I/O would send
      for (int i = 0; i < kModules; ++i) {
        chain.module(i).WithConfig([&](vcan_sim::FirmwareConfig* c) {
          if (!std::isnan(g.position_kp_Nm_rad)) c->position.kp = g.position_kp_Nm_rad;
          if (!std::isnan(g.velocity_kp_Nms_rad)) c->velocity.kp = g.velocity_kp_Nms_rad;
        });
      }
    }
    for (int i = 0; i < kModules; ++i) {
      const auto& c = cmd[static_cast<std::size_t>(i)];
      if (c.expires_ns == 0) continue;
      vcan_sim::CommandUpdate u;  // every setpoint, NaN included, as MetaGroup sends them
      u.has_position = u.has_velocity = u.has_torque = true;
      u.position_rad = static_cast<double>(c.position_rad);
      u.velocity_rad_s = static_cast<double>(c.velocity_rad_s);
      u.torque_Nm = static_cast<double>(c.torque_Nm);
      chain.module(i).SubmitCommand(u);
    }
    chain.Step();
    chain.Step();
    deadline += kPeriodNs;
  }
  EXPECT_EQ(dut.mode(), MotionMode::kTorque);
  double kx = 0, ky = 0;
  for (int i = 0; i < kModules; ++i) (i % 2 == 0 ? kx : ky) += chain.module(i).firmware_status().position_rad;
  return std::atan2(ky, kx);
}

TEST(ControlCycleTest, RollInShapeTurnsTheClockingAngleWithTheSignOfNuOnTheEmulatedChain) {
  const double positive = ClockingAfterRollInShape(1.0);
  const double negative = ClockingAfterRollInShape(-1.0);
  EXPECT_GT(positive, 0.1);
  EXPECT_LT(negative, -0.1);
  // Mirror images: the same turn either way (the chain and its arc are symmetric in phi).
  EXPECT_NEAR(positive, -negative, 0.1);
}

TEST(ControlCycleTest, TheEstimatorStartsFromTheImusAndIsHealthy) {
  Harness h(true);
  EXPECT_FALSE(h.dut().estimator_healthy());
  for (int k = 0; k < 10; ++k) h.Step();
  EXPECT_TRUE(h.dut().estimate().valid);
  EXPECT_TRUE(h.dut().estimator_healthy()) << h.dut().estimator_reason();
  TelemetrySnapshot s;
  h.dut().FillSnapshot(h.fb(), &s);
  EXPECT_TRUE(s.estimate_valid);
  // Flat and still: roll and pitch near 0.
  EXPECT_NEAR(s.roll_rad, 0.0, 0.05);
  EXPECT_NEAR(s.pitch_rad, 0.0, 0.05);
}

constexpr double kPi = std::numbers::pi;

// Still, bent, and each module's accelerometer reading gravity as a chain in the world
// orientation `world_from_base` would (the head's input face; estimators::ChainKinematics).
void StillChainUnderGravity(const Eigen::Matrix3d& world_from_base, std::vector<drivers::JointFeedback>* fb,
                            double accel_scale = 1) {
  estimators::KinematicsOptions ko;
  ko.module_count = kModules;
  const estimators::ChainKinematics kin(ko);
  std::vector<double> joints(kModules);
  for (int j = 0; j < kModules; ++j) joints[static_cast<std::size_t>(j)] = 0.4 * std::sin(0.9 * j);
  std::vector<Eigen::Isometry3d> poses(kModules);
  ASSERT_EQ(kin.ForwardKinematics(joints, poses), estimators::ChainStatus::kOk);
  for (std::size_t i = 0; i < fb->size(); ++i) {
    auto& f = (*fb)[i];
    f.position_rad = static_cast<float>(joints[i]);
    const Eigen::Vector3d a =
        accel_scale * (world_from_base * poses[i].linear()).transpose() * Eigen::Vector3d(0, 0, 9.81);
    f.accel_m_s2 = {static_cast<float>(a(0)), static_cast<float>(a(1)), static_cast<float>(a(2))};
    f.gyro_rad_s = {0.0f, 0.0f, 0.0f};
  }
}

// The accelerometers of modules 3, 6, 7 and 12 turn upside down (OD-3's fault) with outlier
// detection off: no state explains them, the innovations stay far outside S (NIS per row
// 110-175), the statistical divergence check restarts the filter from the readings, and the
// estimate says why it is unhealthy, with the reset's reason for the log's fault event.
// Measured: the first restart 1.00 s after the fault; without the check none in 3 s. (Faults
// the model can explain do not count: a chain turned over in an instant, or every accelerometer
// reading three times gravity, which the 500 Hz filter puts into its world acceleration, give
// NIS per row 186 on the first update and 0.6 from then on.)
TEST(ControlCycleTest, AnInconsistentEstimatorIsRestartedAndReportedUnhealthy) {
  for (const bool checked : {true, false}) {
    ControlCycleOptions o = Options(true);
    o.pose.divergence_nis_per_row = checked ? 10 : 0;
    o.pose.divergence_after_s = 1;
    o.pose.outlier_detection = false;
    Harness h(o);
    // Level (the SEA Snake's up, -x of the head, along world z), for 1 s.
    const Eigen::Matrix3d level = Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();
    StillChainUnderGravity(level, &h.fb());
    for (int k = 0; k < 500; ++k) h.Step();
    ASSERT_TRUE(h.dut().estimator_healthy()) << h.dut().estimator_reason();
    ASSERT_EQ(h.dut().estimate().resets, 0);
    StillChainUnderGravity(level, &h.fb());
    for (int i : {3, 6, 7, 12}) {
      auto& a = h.fb()[static_cast<std::size_t>(i)].accel_m_s2;
      for (auto& c : a) c = -c;
    }
    double restart_after_s = -1;
    for (int k = 0; k < 1500 && restart_after_s < 0; ++k) {
      h.Step();
      if (h.dut().estimate().resets > 0) restart_after_s = (k + 1) / static_cast<double>(kRate);
    }
    if (!checked) {
      EXPECT_LT(restart_after_s, 0) << "a restart without the check";
      continue;
    }
    ASSERT_GT(restart_after_s, 0) << "no restart within 3 s of the fault";
    EXPECT_GE(restart_after_s, 1.0);
    EXPECT_LE(restart_after_s, 1.3);
    const EstimateView v = h.dut().estimate();
    EXPECT_EQ(v.last_reset, estimators::PoseFilterStatus::kResetInconsistent);
    EXPECT_FALSE(h.dut().estimator_healthy());
    EXPECT_EQ(std::string(h.dut().estimator_reason()), "the pose filter diverged and was reset");
    std::printf("restarted %.2f s after the fault\n", restart_after_s);
  }
}

TEST(ControlCycleTest, TheEstimatorThreadFeedsTheCycleWithoutAllocatingOnIt) {
  ControlCycleOptions o = Options(true);
  o.estimator_thread = true;
  o.estimator_divider = 5;
  ControlCycle dut(o);
  dut.supervisor().ConfigureDone();
  dut.supervisor().DiscoveryDone();
  dut.StartEstimatorThread();
  std::vector<drivers::JointFeedback> fb(kModules);
  std::vector<drivers::JointCommand> cmd(kModules);
  for (auto& f : fb) {
    f.fresh = true;
    f.rx_ns = 1;
    f.position_rad = 0;
    f.accel_m_s2 = {0.0f, 0.0f, 9.81f};
    f.gyro_rad_s = {0.0f, 0.0f, 0.0f};
  }
  long allocations = 0;
  double t = 1.0;
  {
    snake::testing::LimitMalloc guard;  // this thread's: the control side of the queue
    for (int k = 0; k < 200; ++k) {
      CycleInputs in;
      in.deadline_ns = static_cast<int64_t>(t * 1e9);
      dut.Step(t, fb, cmd, in);
      t += 0.002;
      {
        snake::testing::UncountedScope pace;  // the loop's real time, 2 ms a cycle
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    }
    allocations = guard.allocations();
  }
  EXPECT_EQ(allocations, 0);
  // Every 5th of 200 cycles handed over, 10 ms apart: the thread takes each one (a step is
  // 0.35 ms here, a few ms under the sanitizers).
  EstimateView v = dut.estimate();
  for (int i = 0; i < 200 && v.steps + v.inputs_dropped < 40; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    v = dut.estimate();
  }
  EXPECT_TRUE(v.valid);
  EXPECT_EQ(v.steps, 40u);
  EXPECT_EQ(v.inputs_dropped, 0u);
  EXPECT_TRUE(dut.estimator_healthy()) << dut.estimator_reason();
  EXPECT_NEAR(v.roll_rad, 0.0, 0.05);
  dut.StopEstimatorThread();
}

TEST(ControlCycleTest, ApplyAndStepDoNotAllocate) {
  Harness h(true);
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 1)));
  for (int k = 0; k < 20; ++k) h.Step();  // the filter's first steps outside the guard
  gaits::PoleClimbingParameters pole;
  ControlCommand on;
  on.kind = ControlCommand::Kind::kComplianceOn;
  std::snprintf(on.names[0].text, sizeof on.names[0].text, "%s", "amplitude_rad");
  on.values[0] = 0.1;
  on.value_count = 1;
  ControlCommand set;
  set.kind = ControlCommand::Kind::kSet;
  set.gait = pole;
  set.over_s = 0.2;
  ControlCommand stop, off, release;
  stop.kind = ControlCommand::Kind::kStop;
  off.kind = ControlCommand::Kind::kComplianceOff;
  release.kind = ControlCommand::Kind::kRelease;
  const ControlCommand gains = Gains({{"kp", 20.0}, {"kd", 0.5}});
  const ControlCommand roll = Motion("roll_in_shape", {{"nu", 1.0}});
  const ControlCommand sliding = Motion("sliding", {{"lambda", -1.0}});
  TelemetrySnapshot snap;
  LiveSettings live;
  live.limits = LimitsOf(h.dut().supervisor().options());
  live.limits.max_torque_Nm = 5;
  live.estimator_divider = 2;
  live.gait_max_joint_velocity_rad_s = 2;
  long allocations = 0;
  {
    snake::testing::LimitMalloc guard;
    h.dut().Apply(Gait(pole, 2));
    for (int k = 0; k < 200; ++k) h.Step();
    h.dut().Apply(on);
    for (int k = 0; k < 200; ++k) h.Step();
    h.dut().Apply(set);
    for (int k = 0; k < 200; ++k) h.Step();
    h.dut().Apply(off);
    h.dut().Apply(stop);
    for (int k = 0; k < 50; ++k) h.Step();
    h.dut().Apply(release);
    for (int k = 0; k < 50; ++k) h.Step();
    drivers::GainsRequest g;
    h.dut().Apply(gains);
    h.dut().TakeGains(&g);
    h.dut().Apply(roll);
    for (int k = 0; k < 50; ++k) h.Step();
    h.dut().Apply(sliding);
    for (int k = 0; k < 50; ++k) h.Step();
    h.dut().Apply(stop);
    h.dut().TakeGains(&g);
    h.dut().RequestLiveSettings(live);  // a reload's limits, taken by the next Step
    for (int k = 0; k < 5; ++k) h.Step();
    h.dut().supervisor().RequestEStop();
    for (int k = 0; k < 10; ++k) h.Step();
    h.dut().FillSnapshot(h.fb(), &snap);
    allocations = guard.allocations();
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_EQ(h.dut().live_settings_applied(), 1u);
}

// A reload's live settings: the next Step applies them all (the joint limit clamps the gait
// from that cycle on, the thermal levels and the divider change), or none when out of range.
TEST(ControlCycleTest, LiveSettingsApplyAtTheNextStepOrNotAtAll) {
  ControlCycleOptions o = Options(false);
  o.thermal_enabled = true;
  Harness h(o);
  h.Arm();
  ASSERT_TRUE(h.dut().Apply(Gait(gaits::SlitheringParameters{}, 1)));
  double widest = 0;
  for (int k = 0; k < 1000; ++k) {
    h.Step();
    for (const auto& c : h.cmd()) widest = std::max(widest, std::abs(static_cast<double>(c.position_rad)));
  }
  ASSERT_NEAR(widest, 0.6, 0.01);  // slithering's amplitude, inside the default +-pi/2

  LiveSettings live;
  live.limits = LimitsOf(h.dut().supervisor().options());
  live.limits.min_position_rad = -0.25;
  live.limits.max_position_rad = 0.25;
  live.limits.warn_temperature_C = 60;
  live.limits.max_temperature_C = 70;
  live.estimator_divider = 3;
  live.gait_max_joint_velocity_rad_s = 1.5;
  const uint64_t g = h.dut().RequestLiveSettings(live);
  EXPECT_EQ(g, 1u);
  EXPECT_EQ(h.dut().live_settings_applied(), 0u);  // not before the control thread's next step
  h.Step();
  EXPECT_EQ(h.dut().live_settings_applied(), 1u);
  EXPECT_DOUBLE_EQ(h.dut().supervisor().options().max_position_rad, 0.25);
  EXPECT_EQ(h.dut().options().estimator_divider, 3);
  ASSERT_NE(h.dut().thermal(), nullptr);
  EXPECT_DOUBLE_EQ(h.dut().thermal()->options().warn_C, 60);
  EXPECT_DOUBLE_EQ(h.dut().thermal()->options().max_C, 70);
  widest = 0;
  for (int k = 0; k < 500; ++k) {
    h.Step();
    for (const auto& c : h.cmd()) widest = std::max(widest, std::abs(static_cast<double>(c.position_rad)));
  }
  EXPECT_LE(widest, 0.25 + 1e-6);
  EXPECT_GT(widest, 0.24);  // the gait still runs, clamped

  // Out of range (warn above max): refused as a whole, nothing changes.
  LiveSettings bad = live;
  bad.limits.max_torque_Nm = 3;
  bad.limits.warn_temperature_C = 80;
  h.dut().RequestLiveSettings(bad);
  h.Step();
  EXPECT_EQ(h.dut().live_settings_applied(), 1u);
  EXPECT_EQ(h.dut().live_settings_refused(), 1u);
  EXPECT_DOUBLE_EQ(h.dut().supervisor().options().max_torque_Nm, live.limits.max_torque_Nm);
  EXPECT_DOUBLE_EQ(h.dut().thermal()->options().warn_C, 60);
}

// With a HOLD position strategy a tightened range must not trip the gait later: the gait
// generator takes the new range too and keeps inside it, so the supervisor's limit stays the
// second line after a reload as it is at start. Slithering at 0.2 rad is inside the new
// +-0.25 rad when it comes; the amplitude then raised to 0.6 rad stays clamped at 0.25 by the
// generator (without the reload reaching it, the commands would reach 0.6 and HOLD would trip).
TEST(ControlCycleTest, ATightenedRangeReachesTheGaitSoAHoldStrategyDoesNotTrip) {
  ControlCycleOptions o = Options(false);
  o.safety.position_strategy = LimitStrategy::kHold;
  Harness h(o);
  h.Arm();
  gaits::SlitheringParameters small;
  small.amplitude_rad = 0.2;
  ASSERT_TRUE(h.dut().Apply(Gait(small, 1)));
  for (int k = 0; k < 1000; ++k) h.Step();
  LiveSettings live;
  live.limits = LimitsOf(h.dut().supervisor().options());
  live.limits.min_position_rad = -0.25;
  live.limits.max_position_rad = 0.25;
  live.estimator_divider = h.dut().options().estimator_divider;
  live.gait_max_joint_velocity_rad_s = 3;
  h.dut().RequestLiveSettings(live);
  h.Step();
  ASSERT_EQ(h.dut().live_settings_applied(), 1u);
  gaits::SlitheringParameters wide;
  wide.amplitude_rad = 0.6;
  ControlCommand set;
  set.kind = ControlCommand::Kind::kSet;
  set.gait = wide;
  set.over_s = 0.5;
  set.sequence = 2;
  ASSERT_TRUE(h.dut().Apply(set));
  double widest = 0;
  ControlCycleStatus st;
  for (int k = 0; k < 1500; ++k) {
    st = h.Step();
    for (const auto& c : h.cmd()) widest = std::max(widest, std::abs(static_cast<double>(c.position_rad)));
  }
  EXPECT_EQ(st.supervisor.held_mask, 0u) << "a module's HOLD tripped";
  EXPECT_EQ(st.supervisor.latched_faults, 0);
  EXPECT_EQ(h.dut().mode(), MotionMode::kGait);
  EXPECT_LE(widest, 0.25 + 1e-6);
  EXPECT_GT(widest, 0.24);  // the wider gait runs, clamped by the generator
}

// The closed loop: the cycle's commands drive vcan_sim's emulated SEA modules (two 1 ms
// emulator ticks per 500 Hz cycle), the feedback comes back from their firmware.
TEST(ControlCycleTest, TheEmulatedChainFollowsTheCommandedGait) {
  vcan_sim::ChainConfig cc;
  cc.num_modules = kModules;
  cc.seed = 3;
  vcan_sim::Chain chain(cc);
  ControlCycle dut(Options(false));
  dut.supervisor().ConfigureDone();
  dut.supervisor().DiscoveryDone();
  std::vector<drivers::JointFeedback> fb(kModules);
  std::vector<drivers::JointCommand> cmd(kModules);
  ArmConditions a;
  ASSERT_EQ(dut.supervisor().RequestArm(a), "");
  gaits::SlitheringParameters p;
  p.amplitude_rad = 0.5;
  p.temporal_frequency_rad_s = 3.14159265358979;  // 0.5 Hz
  int64_t deadline = 1'000'000'000;
  double worst_error = 0;
  for (int k = 0; k < 2500; ++k) {  // 5 s
    if (k == 1) {
      ASSERT_TRUE(dut.Apply(Gait(p, 1)));
    }
    ReadFeedback(chain, deadline, fb);
    CycleInputs in;
    in.deadline_ns = deadline;
    dut.Step(static_cast<double>(deadline) * 1e-9, fb, cmd, in);
    // After the blend and the SEA's lag settle: the modules track the wave.
    if (k > 1500) {
      for (int i = 0; i < kModules; ++i) {
        const double err = std::abs(static_cast<double>(cmd[static_cast<std::size_t>(i)].position_rad) -
                                    chain.module(i).firmware_status().position_rad);
        worst_error = std::max(worst_error, err);
      }
    }
    for (int i = 0; i < kModules; ++i) {
      const auto& c = cmd[static_cast<std::size_t>(i)];
      if (c.expires_ns == 0) continue;
      vcan_sim::CommandUpdate u;
      u.has_position = true;
      u.position_rad = static_cast<double>(c.position_rad);
      chain.module(i).SubmitCommand(u);
    }
    chain.Step();
    chain.Step();
    deadline += kPeriodNs;
  }
  EXPECT_EQ(dut.mode(), MotionMode::kGait);
  // The SEA position loop lags a 0.5 Hz, 0.5 rad wave (1.57 rad/s peak) by a few tens of ms.
  EXPECT_LT(worst_error, 0.15);
  EXPECT_GT(worst_error, 0.0);
}

}  // namespace
}  // namespace snake::daemon
