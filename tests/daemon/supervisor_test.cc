// The safety supervisor and the daemon's lifecycle (daemon/include/snake/daemon/supervisor.h):
// every limit with every strategy and the exact commands written, the e-stop within one cycle
// (also from a real SIGUSR1 handler), no implicit resume after a fault, explicit Clear, module
// loss after exactly module_loss_cycles, DEGRADE vs STOP_CHAIN, bus off, command lifetimes,
// arming refusals with their exact text, the event ring and no allocation in Cycle().
#include "snake/daemon/supervisor.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "snake/daemon/config.h"
#include "snake/protocol/fault_codes.h"
#include "snake/testing/limit_malloc.h"

namespace snake::daemon {
namespace {

using drivers::JointCommand;
using drivers::JointFeedback;

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr int64_t kPeriodNs = 2'000'000;  // 500 Hz
constexpr int64_t kLifetimeNs = 250'000'000;

bool Same(float a, float b) { return (std::isnan(a) && std::isnan(b)) || a == b; }

::testing::AssertionResult Is(const JointCommand& c, float p, float v, float tau, float ff) {
  if (Same(c.position_rad, p) && Same(c.velocity_rad_s, v) && Same(c.torque_Nm, tau) && Same(c.feedforward_torque_Nm, ff)) {
    return ::testing::AssertionSuccess();
  }
  return ::testing::AssertionFailure() << "command {" << c.position_rad << ", " << c.velocity_rad_s << ", " << c.torque_Nm
                                       << ", " << c.feedforward_torque_Nm << "}, expected {" << p << ", " << v << ", "
                                       << tau << ", " << ff << "}";
}

float Measured(int i) { return 0.01f * static_cast<float>(i + 1); }

// A supervisor with fresh, healthy feedback (module i measured at 0.01 (i + 1) rad, 30 degC).
struct Rig {
  explicit Rig(const SupervisorOptions& o, bool arm = true)
      : dut(o), fb(static_cast<std::size_t>(o.module_count)), cmd(static_cast<std::size_t>(o.module_count)) {
    for (int i = 0; i < o.module_count; ++i) {
      JointFeedback& f = fb[static_cast<std::size_t>(i)];
      f.fresh = true;
      f.position_rad = Measured(i);
      f.velocity_rad_s = 0;
      f.torque_Nm = 0;
      f.winding_temperature_C = 30;
      f.board_temperature_C = 28;
    }
    EXPECT_TRUE(dut.ConfigureDone());
    EXPECT_TRUE(dut.DiscoveryDone());
    if (arm) Arm();
  }
  void Arm() {
    EXPECT_EQ(dut.RequestArm({}), "");
    Motion();
    Run();
    EXPECT_EQ(dut.state(), LifecycleState::kArmed) << dut.status().reason_text();
  }
  // The controller's command: position 0.1 rad to every module.
  void Motion() {
    for (auto& c : cmd) c = JointCommand{0.1f, kNaN, kNaN, kNaN, 0};
  }
  SupervisorStatus Run(bool healthy = true, BusState bus = BusState::kOk) {
    CycleInputs in;
    in.deadline_ns = deadline;
    in.loop_healthy = healthy;
    in.bus = bus;
    deadline += kPeriodNs;
    return dut.Cycle(fb, cmd, in);
  }
  // Motion, then a cycle.
  SupervisorStatus Step(bool healthy = true, BusState bus = BusState::kOk) {
    Motion();
    return Run(healthy, bus);
  }
  std::vector<SupervisorEvent> Drain() {
    std::vector<SupervisorEvent> out;
    SupervisorEvent e;
    while (dut.PopEvent(&e)) out.push_back(e);
    return out;
  }
  int64_t last_deadline() const { return deadline - kPeriodNs; }
  JointCommand& c(int i) { return cmd[static_cast<std::size_t>(i)]; }
  JointFeedback& f(int i) { return fb[static_cast<std::size_t>(i)]; }

  Supervisor dut;
  std::vector<JointFeedback> fb;
  std::vector<JointCommand> cmd;
  int64_t deadline = 1'000'000'000;
};

SupervisorOptions Options(int modules = 8) {
  SupervisorOptions o;
  o.module_count = modules;
  o.rate_hz = 500;
  o.command_lifetime_ns = kLifetimeNs;
  return o;
}

bool HasEvent(const std::vector<SupervisorEvent>& events, SupervisorEventKind kind, int module = -100) {
  for (const auto& e : events) {
    if (e.kind == kind && (module == -100 || e.module == module)) return true;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// Options

TEST(SupervisorOptionsTest, FromTheDefaultConfiguration) {
  const DaemonConfig config = DefaultSimConfig();
  const SupervisorOptions o = FromConfig(config.safety(), 500, {{"sim", 16}});
  EXPECT_EQ(o.module_count, 16);
  EXPECT_DOUBLE_EQ(o.min_position_rad, -std::numbers::pi / 2);
  EXPECT_DOUBLE_EQ(o.max_position_rad, std::numbers::pi / 2);
  EXPECT_EQ(o.position_strategy, LimitStrategy::kClamp);
  EXPECT_DOUBLE_EQ(o.max_velocity_rad_s, 33.0 * 2 * std::numbers::pi / 60);  // 3.456 rad/s
  EXPECT_DOUBLE_EQ(SupervisorOptions{}.max_velocity_rad_s, o.max_velocity_rad_s);
  EXPECT_EQ(o.velocity_strategy, LimitStrategy::kClamp);
  EXPECT_DOUBLE_EQ(o.max_torque_Nm, 7);
  EXPECT_EQ(o.torque_strategy, LimitStrategy::kClamp);
  EXPECT_DOUBLE_EQ(o.warn_temperature_C, 85);
  EXPECT_DOUBLE_EQ(o.max_temperature_C, 95);
  EXPECT_EQ(o.temperature_strategy, LimitStrategy::kStop);
  EXPECT_EQ(o.estop_action, EStopAction::kHold);
  EXPECT_TRUE(o.estop_overrides.empty());
  EXPECT_EQ(o.command_lifetime_ns, 250'000'000);
  EXPECT_EQ(o.module_loss, ModuleLossPolicy::kStopChain);
  EXPECT_EQ(o.module_loss_cycles, 10);
}

TEST(SupervisorOptionsTest, FromAConfigurationWithEveryField) {
  const DaemonConfig config = ParseConfig(R"(
    chains { name: "body" udp { addresses: "10.0.0.1-8" } expected_modules: 8 }
    chains { name: "tail" udp { addresses: "10.0.1.1-4" } expected_modules: 4 }
    gaits { max_joint_velocity_rad_s: 2 }
    safety {
      joint_position { min_rad: -1 max_rad: 1.2 strategy: HOLD }
      joint_velocity { max_rad_s: 2 strategy: STOP }
      joint_torque { max_nm: 5 strategy: RELEASE }
      temperature { warn_c: 70 max_c: 80 strategy: RELEASE }
      estop_action: ESTOP_RELEASE
      estop_overrides { chain: "body" module: 3 action: ESTOP_HOLD }
      estop_overrides { chain: "tail" module: 1 action: ESTOP_HOLD }
      command_lifetime_ms: 100
      module_loss: DEGRADE
      module_loss_cycles: 4
    })",
                                          "test.conf");
  const SupervisorOptions o = FromConfig(config.safety(), 500, {{"body", 8}, {"tail", 4}});
  EXPECT_DOUBLE_EQ(o.min_position_rad, -1);
  EXPECT_DOUBLE_EQ(o.max_position_rad, 1.2);
  EXPECT_EQ(o.position_strategy, LimitStrategy::kHold);
  EXPECT_DOUBLE_EQ(o.max_velocity_rad_s, 2);
  EXPECT_EQ(o.velocity_strategy, LimitStrategy::kStop);
  EXPECT_DOUBLE_EQ(o.max_torque_Nm, 5);
  EXPECT_EQ(o.torque_strategy, LimitStrategy::kRelease);
  EXPECT_DOUBLE_EQ(o.warn_temperature_C, 70);
  EXPECT_DOUBLE_EQ(o.max_temperature_C, 80);
  EXPECT_EQ(o.temperature_strategy, LimitStrategy::kRelease);
  EXPECT_EQ(o.estop_action, EStopAction::kRelease);
  // The chains are one snake: the tail chain's module 1 is the snake's module 8 + 1.
  EXPECT_EQ(o.module_count, 12);
  ASSERT_EQ(o.estop_overrides.size(), 2u);
  EXPECT_EQ(o.estop_overrides[0].first, 3);
  EXPECT_EQ(o.estop_overrides[0].second, EStopAction::kHold);
  EXPECT_EQ(o.estop_overrides[1].first, 9);
  EXPECT_EQ(o.estop_overrides[1].second, EStopAction::kHold);
  // An override of a chain that is not given, or past its modules, is named.
  EXPECT_THROW(FromConfig(config.safety(), 500, {{"body", 8}}), std::invalid_argument);
  EXPECT_THROW(FromConfig(config.safety(), 500, {{"body", 8}, {"tail", 1}}), std::invalid_argument);
  EXPECT_EQ(o.command_lifetime_ns, 100'000'000);
  EXPECT_EQ(o.module_loss, ModuleLossPolicy::kDegrade);
  EXPECT_EQ(o.module_loss_cycles, 4);
}

void ExpectInvalid(const SupervisorOptions& o, const std::string& message) {
  try {
    Validate(o);
    ADD_FAILURE() << "no error, expected: " << message;
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), message);
  }
}

TEST(SupervisorOptionsTest, ValidationNamesTheField) {
  EXPECT_NO_THROW(Validate(Options()));
  auto o = Options();
  o.module_count = 65;
  ExpectInvalid(o, "SupervisorOptions::module_count = 65 is outside [1, 64]");
  o = Options();
  o.max_velocity_rad_s = 0;
  ExpectInvalid(o, "SupervisorOptions::max_velocity_rad_s = 0 is outside (0, 10]");
  o = Options();
  o.max_torque_Nm = 13;
  ExpectInvalid(o, "SupervisorOptions::max_torque_Nm = 13 is outside (0, 12]");
  o = Options();
  o.min_position_rad = 1;
  o.max_position_rad = 0.5;
  ExpectInvalid(o, "SupervisorOptions::min_position_rad = 1 is not below max_position_rad = 0.5");
  o = Options();
  o.temperature_strategy = LimitStrategy::kClamp;
  ExpectInvalid(o, "SupervisorOptions::temperature_strategy = CLAMP does not apply to a temperature; use HOLD, STOP or RELEASE");
  o = Options();
  o.warn_temperature_C = 95;
  ExpectInvalid(o, "SupervisorOptions::warn_temperature_C = 95 is outside [0, max_temperature_C = 95)");
  o = Options();
  o.rate_hz = 1000;
  o.command_lifetime_ns = 2'000'000;
  ExpectInvalid(o, "SupervisorOptions::command_lifetime_ns = 2000000 is outside [1e7, 6e10] (10 ms .. 60 s)");
  o = Options();
  o.rate_hz = 100;
  o.command_lifetime_ns = 20'000'000;
  ExpectInvalid(o, "SupervisorOptions::command_lifetime_ns = 20000000 is shorter than 3 control periods (30000000 ns)");
  o = Options();
  o.module_loss_cycles = 0;
  ExpectInvalid(o, "SupervisorOptions::module_loss_cycles = 0 is outside [1, 1000]");
  o = Options(8);
  o.estop_overrides = {{8, EStopAction::kRelease}};
  ExpectInvalid(o, "SupervisorOptions::estop_overrides[0].module = 8 is outside [0, 7]");
  o = Options(8);
  o.estop_overrides = {{2, EStopAction::kRelease}, {2, EStopAction::kHold}};
  ExpectInvalid(o, "SupervisorOptions::estop_overrides[1].module = 2 is overridden twice");
  o = Options();
  o.max_temperature_C = 0;
  EXPECT_THROW(Supervisor s(o), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// Lifecycle

struct Recorder {
  std::vector<std::pair<LifecycleState, LifecycleState>> transitions;
  static void Observe(void* self, LifecycleState from, LifecycleState to) noexcept {
    static_cast<Recorder*>(self)->transitions.emplace_back(from, to);
  }
};

Lifecycle ReadyLifecycle() {
  Lifecycle l;
  l.ConfigureDone();
  l.DiscoveryDone();
  return l;
}

TEST(LifecycleTest, WalksThroughItsStatesAndReportsEveryTransition) {
  Lifecycle dut;
  Recorder r;
  dut.set_observer(&Recorder::Observe, &r);
  EXPECT_EQ(dut.state(), LifecycleState::kConfiguring);
  EXPECT_FALSE(dut.DiscoveryDone());
  EXPECT_EQ(dut.TryArm({}), "cannot arm: the daemon is configuring, not ready");
  EXPECT_TRUE(dut.ConfigureDone());
  EXPECT_EQ(dut.TryArm({}), "cannot arm: the daemon is discovering, not ready");
  EXPECT_TRUE(dut.DiscoveryDone());
  EXPECT_EQ(dut.state(), LifecycleState::kReady);
  EXPECT_EQ(dut.TryArm({}), "");
  EXPECT_EQ(dut.state(), LifecycleState::kArmed);
  EXPECT_EQ(dut.TryArm({}), "cannot arm: already armed");
  EXPECT_TRUE(dut.Disarm());
  EXPECT_FALSE(dut.Disarm());
  dut.Shutdown();
  EXPECT_EQ(dut.state(), LifecycleState::kShuttingDown);
  using S = LifecycleState;
  const std::vector<std::pair<S, S>> expected = {
      {S::kConfiguring, S::kDiscovering}, {S::kDiscovering, S::kReady}, {S::kReady, S::kArmed},
      {S::kArmed, S::kReady}, {S::kReady, S::kShuttingDown}};
  EXPECT_EQ(r.transitions, expected);
  EXPECT_STREQ(ToString(S::kEStopped), "estopped");
  EXPECT_STREQ(ToString(S::kShuttingDown), "shutting_down");
}

TEST(LifecycleTest, RefusesToArmWithEachReasonsText) {
  {
    Lifecycle dut = ReadyLifecycle();
    ArmConditions c;
    c.discovery_mismatch = "module 3: serial 1234 where the manifest has 1240";
    EXPECT_EQ(dut.TryArm(c), "cannot arm: discovery disagrees with the manifest: module 3: serial 1234 where the manifest has 1240");
    EXPECT_EQ(dut.state(), LifecycleState::kReady);
  }
  {
    Lifecycle dut = ReadyLifecycle();
    ArmConditions c;
    c.faulted_module = 5;
    c.fault_flags = protocol::FaultMaskBit(protocol::FaultCode::kOverCurrent) |
                    protocol::FaultMaskBit(protocol::FaultCode::kOverTemperature);
    EXPECT_EQ(dut.TryArm(c), "cannot arm: module 5 reports a fault: over_temperature, over_current");
  }
  {
    Lifecycle dut = ReadyLifecycle();
    ArmConditions c;
    c.estimator_healthy = false;
    c.estimator_reason = "3 of 16 accelerometers are outliers";
    EXPECT_EQ(dut.TryArm(c), "cannot arm: the estimator is unhealthy: 3 of 16 accelerometers are outliers");
  }
  {
    Lifecycle dut = ReadyLifecycle();
    ArmConditions c;
    c.loop_may_arm = false;
    c.loop_reason = "the control rate 500 Hz needs SCHED_FIFO above 250 Hz, and the loop got: sched_setscheduler: Operation not permitted";
    EXPECT_EQ(dut.TryArm(c),
              "cannot arm: the loop lacks real time: the control rate 500 Hz needs SCHED_FIFO above 250 Hz, and the "
              "loop got: sched_setscheduler: Operation not permitted");
  }
  {
    Lifecycle dut = ReadyLifecycle();
    ArmConditions c;
    c.latched_module = 2;
    c.latched_what = "limit (HOLD)";
    EXPECT_EQ(dut.TryArm(c), "cannot arm: module 2 has a latched limit (HOLD); clear it first");
  }
  {
    Lifecycle dut = ReadyLifecycle();
    dut.Fault(7, "over_current");
    EXPECT_EQ(dut.state(), LifecycleState::kFaulted);
    EXPECT_EQ(dut.TryArm({}), "cannot arm: a latched fault awaits clear (module 7: over_current)");
    dut.Fault(1, "imu");  // the first fault is the one named
    EXPECT_EQ(dut.TryArm({}), "cannot arm: a latched fault awaits clear (module 7: over_current)");
    EXPECT_TRUE(dut.Clear());
    EXPECT_EQ(dut.state(), LifecycleState::kReady);  // never armed by a clear
    EXPECT_EQ(dut.TryArm({}), "");
  }
  {
    Lifecycle dut = ReadyLifecycle();
    dut.Fault(-1, "bus_off");
    EXPECT_EQ(dut.TryArm({}), "cannot arm: a latched fault awaits clear (chain: bus_off)");
  }
  {
    Lifecycle dut = ReadyLifecycle();
    dut.EStop();
    EXPECT_EQ(dut.TryArm({}), "cannot arm: the e-stop is engaged (release it, then arm)");
  }
  {
    // The order: discovery before a faulted module before the estimator before the loop.
    Lifecycle dut = ReadyLifecycle();
    ArmConditions c;
    c.discovery_mismatch = "2 modules missing";
    c.faulted_module = 1;
    c.fault_flags = 1;
    c.estimator_healthy = false;
    c.loop_may_arm = false;
    EXPECT_EQ(dut.TryArm(c), "cannot arm: discovery disagrees with the manifest: 2 modules missing");
    c.discovery_mismatch = {};
    EXPECT_EQ(dut.TryArm(c), "cannot arm: module 1 reports a fault: over_temperature");
    c.faulted_module = -1;
    EXPECT_EQ(dut.TryArm(c), "cannot arm: the estimator is unhealthy: no reason given");
    c.estimator_healthy = true;
    EXPECT_EQ(dut.TryArm(c), "cannot arm: the loop lacks real time: no reason given");
  }
}

TEST(LifecycleTest, EStopAndFaultsNeverReArm) {
  Lifecycle dut;
  dut.ConfigureDone();
  dut.EStop();  // during discovery: remembered
  EXPECT_EQ(dut.state(), LifecycleState::kDiscovering);
  dut.DiscoveryDone();
  EXPECT_EQ(dut.state(), LifecycleState::kEStopped);
  EXPECT_TRUE(dut.ReleaseEStop());
  EXPECT_EQ(dut.state(), LifecycleState::kReady);
  EXPECT_EQ(dut.TryArm({}), "");
  dut.EStop();
  EXPECT_EQ(dut.state(), LifecycleState::kEStopped);
  dut.Fault(3, "over_temperature");  // while e-stopped: waits for the release
  EXPECT_EQ(dut.state(), LifecycleState::kEStopped);
  EXPECT_TRUE(dut.ReleaseEStop());
  EXPECT_EQ(dut.state(), LifecycleState::kFaulted);
  EXPECT_FALSE(dut.ReleaseEStop());
  EXPECT_TRUE(dut.Clear());
  EXPECT_EQ(dut.state(), LifecycleState::kReady);
}

// ---------------------------------------------------------------------------------------------
// Limits: every strategy of every joint limit, with the exact commands.

struct LimitCase {
  SafetyLimit limit;
  LimitStrategy strategy;
};

std::string Name(const ::testing::TestParamInfo<LimitCase>& info) {
  std::string s = std::string(ToString(info.param.limit)) + "_" + ToString(info.param.strategy);
  return s;
}

class SupervisorLimitTest : public ::testing::TestWithParam<LimitCase> {};

TEST_P(SupervisorLimitTest, AppliesTheStrategyToTheCommand) {
  const auto [limit, strategy] = GetParam();
  SupervisorOptions o = Options(6);
  o.min_position_rad = -1.0;
  o.max_position_rad = 1.25;
  o.max_velocity_rad_s = 2.5;
  o.max_torque_Nm = 5.0;
  if (limit == SafetyLimit::kPosition) o.position_strategy = strategy;
  if (limit == SafetyLimit::kVelocity) o.velocity_strategy = strategy;
  if (limit == SafetyLimit::kTorque) o.torque_strategy = strategy;
  Rig rig(o);
  rig.Drain();
  // Module 2 is commanded beyond the limit; the others within it.
  auto command = [&](bool beyond) {
    for (int i = 0; i < 6; ++i) {
      JointCommand& c = rig.c(i);
      const bool b = beyond && i == 2;
      c = JointCommand{};
      if (limit == SafetyLimit::kPosition) c.position_rad = b ? 1.5f : 0.5f;
      if (limit == SafetyLimit::kVelocity) {
        c.position_rad = 0.2f;
        c.velocity_rad_s = b ? -4.0f : 1.0f;
      }
      if (limit == SafetyLimit::kTorque) {
        c.torque_Nm = b ? 4.0f : 1.0f;  // within, but with the feed-forward beyond
        c.feedforward_torque_Nm = b ? 3.0f : 0.5f;
      }
    }
  };
  command(true);
  const SupervisorStatus s = rig.Run();
  auto within = [&](int i) {
    if (limit == SafetyLimit::kPosition) return Is(rig.c(i), 0.5f, kNaN, kNaN, kNaN);
    if (limit == SafetyLimit::kVelocity) return Is(rig.c(i), 0.2f, 1.0f, kNaN, kNaN);
    return Is(rig.c(i), kNaN, kNaN, 1.0f, 0.5f);
  };
  const float hold2 = Measured(2);
  switch (strategy) {
    case LimitStrategy::kClamp:
      if (limit == SafetyLimit::kPosition) {
        EXPECT_TRUE(Is(rig.c(2), 1.25f, kNaN, kNaN, kNaN));
      }
      if (limit == SafetyLimit::kVelocity) {
        EXPECT_TRUE(Is(rig.c(2), 0.2f, -2.5f, kNaN, kNaN));
      }
      if (limit == SafetyLimit::kTorque) {
        EXPECT_TRUE(Is(rig.c(2), kNaN, kNaN, 4.0f, 1.0f));  // tau + ff = 5
      }
      for (int i : {0, 1, 3, 4, 5}) EXPECT_TRUE(within(i)) << i;
      EXPECT_EQ(s.state, LifecycleState::kArmed);
      EXPECT_EQ(rig.dut.module_flags(2) & kModuleClamped, kModuleClamped);
      EXPECT_EQ(s.reason_text(), "");
      break;
    case LimitStrategy::kHold:
      EXPECT_TRUE(Is(rig.c(2), hold2, 0, 0, 0));
      for (int i : {0, 1, 3, 4, 5}) EXPECT_TRUE(within(i)) << i;
      EXPECT_EQ(s.state, LifecycleState::kArmed);
      EXPECT_EQ(s.held_mask, 1u << 2);
      EXPECT_EQ(s.degraded_modules, 1);
      break;
    case LimitStrategy::kStop:
      for (int i = 0; i < 6; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
      EXPECT_EQ(s.state, LifecycleState::kFaulted);
      EXPECT_TRUE(s.chain_held);
      EXPECT_EQ(s.held_mask, 0x3fu);
      break;
    case LimitStrategy::kRelease:
      EXPECT_TRUE(Is(rig.c(2), kNaN, kNaN, 0, 0));
      for (int i : {0, 1, 3, 4, 5}) EXPECT_TRUE(within(i)) << i;
      EXPECT_EQ(s.released_mask, 1u << 2);
      EXPECT_EQ(s.state, LifecycleState::kArmed);
      break;
  }
  for (int i = 0; i < 6; ++i) EXPECT_EQ(rig.c(i).expires_ns, rig.last_deadline() + kLifetimeNs) << i;
  const auto events = rig.Drain();
  EXPECT_TRUE(HasEvent(events, strategy == LimitStrategy::kClamp ? SupervisorEventKind::kLimitClamped
                                                                 : SupervisorEventKind::kLimitTripped, 2));
  for (const auto& e : events) {
    if (e.kind == SupervisorEventKind::kLimitClamped || e.kind == SupervisorEventKind::kLimitTripped) {
      EXPECT_EQ(e.code, static_cast<uint16_t>(limit));
      EXPECT_EQ(e.module, 2);
    }
  }
  if (strategy != LimitStrategy::kClamp) {
    EXPECT_EQ(s.latched_faults, 1);
    // The reason names the module, the limit and the strategy.
    const std::string reason(s.reason_text());
    EXPECT_EQ(reason.rfind(std::string("module 2: ") + ToString(limit) + " ", 0), 0u) << reason;
    EXPECT_NE(reason.find(std::string("(") + ToString(strategy) + ")"), std::string::npos) << reason;
  }

  // The next command is within the limit: CLAMP passes it; every other strategy stays latched.
  command(false);
  const SupervisorStatus s2 = rig.Run();
  if (strategy == LimitStrategy::kClamp) {
    for (int i = 0; i < 6; ++i) EXPECT_TRUE(within(i)) << i;
    EXPECT_TRUE(rig.Drain().empty());
    return;
  }
  if (strategy == LimitStrategy::kHold) {
    EXPECT_TRUE(Is(rig.c(2), hold2, 0, 0, 0));
  }
  if (strategy == LimitStrategy::kRelease) {
    EXPECT_TRUE(Is(rig.c(2), kNaN, kNaN, 0, 0));
  }
  if (strategy == LimitStrategy::kStop) {
    EXPECT_EQ(s2.state, LifecycleState::kFaulted);
    for (int i = 0; i < 6; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
  }
  // An explicit clear: module 2 runs again (after a STOP the daemon is ready, not armed).
  rig.dut.RequestClear(2);
  command(false);
  const SupervisorStatus s3 = rig.Run();
  EXPECT_EQ(s3.clear_fault_mask, 1u << 2);
  EXPECT_EQ(s3.latched_faults, 0);
  EXPECT_EQ(s3.reason_text(), "");
  if (strategy == LimitStrategy::kStop) {
    EXPECT_EQ(s3.state, LifecycleState::kReady);
    for (int i = 0; i < 6; ++i) EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
    EXPECT_EQ(rig.dut.RequestArm({}), "");
    command(false);
    rig.Run();
  }
  EXPECT_EQ(rig.dut.state(), LifecycleState::kArmed);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(within(i)) << i;
}

INSTANTIATE_TEST_SUITE_P(EveryStrategy, SupervisorLimitTest,
                         ::testing::Values(LimitCase{SafetyLimit::kPosition, LimitStrategy::kClamp},
                                           LimitCase{SafetyLimit::kPosition, LimitStrategy::kHold},
                                           LimitCase{SafetyLimit::kPosition, LimitStrategy::kStop},
                                           LimitCase{SafetyLimit::kPosition, LimitStrategy::kRelease},
                                           LimitCase{SafetyLimit::kVelocity, LimitStrategy::kClamp},
                                           LimitCase{SafetyLimit::kVelocity, LimitStrategy::kHold},
                                           LimitCase{SafetyLimit::kVelocity, LimitStrategy::kStop},
                                           LimitCase{SafetyLimit::kVelocity, LimitStrategy::kRelease},
                                           LimitCase{SafetyLimit::kTorque, LimitStrategy::kClamp},
                                           LimitCase{SafetyLimit::kTorque, LimitStrategy::kHold},
                                           LimitCase{SafetyLimit::kTorque, LimitStrategy::kStop},
                                           LimitCase{SafetyLimit::kTorque, LimitStrategy::kRelease}),
                         Name);

TEST(SupervisorLimitsTest, ClampsTorqueAloneAndBothSigns) {
  SupervisorOptions o = Options(3);
  o.max_torque_Nm = 5;
  Rig rig(o);
  rig.c(0) = JointCommand{kNaN, kNaN, 9.0f, kNaN, 0};
  rig.c(1) = JointCommand{kNaN, kNaN, -6.0f, 2.0f, 0};  // tau -> -5, then the sum -3 is within
  rig.c(2) = JointCommand{kNaN, kNaN, kNaN, -7.5f, 0};  // feed-forward alone
  rig.Run();
  EXPECT_TRUE(Is(rig.c(0), kNaN, kNaN, 5.0f, kNaN));
  EXPECT_TRUE(Is(rig.c(1), kNaN, kNaN, -5.0f, 2.0f));
  EXPECT_TRUE(Is(rig.c(2), kNaN, kNaN, kNaN, -5.0f));
}

// The thermal model's derating scales the commanded torque limit (a clamp whatever the torque
// strategy: a warm module is limited, not stopped); the full limit keeps its strategy.
TEST(SupervisorLimitsTest, ThermalDeratingClampsTheCommandedTorqueNotTheStrategy) {
  SupervisorOptions o = Options(3);
  o.max_torque_Nm = 5;
  o.torque_strategy = LimitStrategy::kStop;
  Rig rig(o);
  rig.dut.SetTorqueLimitScale(0, 0.5f);   // 2.5 N*m
  rig.dut.SetTorqueLimitScale(1, 0.0f);   // over temperature: no torque at all
  rig.dut.SetTorqueLimitScale(2, 7.0f);   // out of range: clamped to 1
  EXPECT_FLOAT_EQ(rig.dut.torque_limit_scale(2), 1.0f);
  rig.c(0) = JointCommand{kNaN, kNaN, 4.0f, -0.5f, 0};  // tau -> 2.5, the sum 2.0 is within
  rig.c(1) = JointCommand{kNaN, kNaN, -1.0f, kNaN, 0};
  rig.c(2) = JointCommand{kNaN, kNaN, 4.0f, kNaN, 0};   // within the full limit
  const SupervisorStatus st = rig.Run();
  EXPECT_TRUE(Is(rig.c(0), kNaN, kNaN, 2.5f, -0.5f));
  EXPECT_TRUE(Is(rig.c(1), kNaN, kNaN, 0.0f, kNaN));
  EXPECT_TRUE(Is(rig.c(2), kNaN, kNaN, 4.0f, kNaN));
  EXPECT_EQ(rig.dut.state(), LifecycleState::kArmed) << st.reason_text();  // derating never trips STOP
}

TEST(SupervisorLimitsTest, AMeasurementBeyondAClampLimitIsReportedNotActedOn) {
  Rig rig(Options(4));
  rig.Drain();
  rig.f(1).position_rad = 1.7f;  // beyond pi/2, e.g. pushed there
  rig.f(3).velocity_rad_s = -4.0f;
  const SupervisorStatus s = rig.Step();
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(Is(rig.c(i), 0.1f, kNaN, kNaN, kNaN)) << i;
  EXPECT_EQ(s.state, LifecycleState::kArmed);
  auto events = rig.Drain();
  ASSERT_EQ(events.size(), 2u);
  EXPECT_EQ(events[0].kind, SupervisorEventKind::kLimitExceededMeasured);
  EXPECT_EQ(events[0].module, 1);
  EXPECT_EQ(events[0].code, static_cast<uint16_t>(SafetyLimit::kPosition));
  EXPECT_FLOAT_EQ(events[0].value, 1.7f);
  EXPECT_EQ(events[1].module, 3);
  EXPECT_EQ(events[1].code, static_cast<uint16_t>(SafetyLimit::kVelocity));
  rig.Step();
  EXPECT_TRUE(rig.Drain().empty());  // reported once per episode
}

TEST(SupervisorLimitsTest, AMeasurementBeyondAHoldLimitHoldsTheModule) {
  SupervisorOptions o = Options(4);
  o.torque_strategy = LimitStrategy::kHold;
  Rig rig(o);
  rig.f(2).torque_Nm = -7.5f;
  const SupervisorStatus s = rig.Step();
  EXPECT_TRUE(Is(rig.c(2), Measured(2), 0, 0, 0));
  EXPECT_TRUE(Is(rig.c(1), 0.1f, kNaN, kNaN, kNaN));
  EXPECT_EQ(s.reason_text(), "module 2: joint_torque -7.500 Nm above 7.000 (HOLD)");
}

TEST(SupervisorLimitsTest, DisarmedOnlyTheMeasurementsCount) {
  SupervisorOptions o = Options(3);
  o.position_strategy = LimitStrategy::kHold;
  Rig rig(o, /*arm=*/false);
  rig.Motion();
  rig.c(1).position_rad = 2.0f;  // dropped anyway: no trip
  SupervisorStatus s = rig.Run();
  EXPECT_EQ(s.latched_faults, 0);
  rig.f(2).position_rad = -1.8f;  // a measurement out of range trips even disarmed
  s = rig.Step();
  EXPECT_EQ(s.latched_faults, 1);
  EXPECT_EQ(s.held_mask, 0u);  // but nothing is written while disarmed
  EXPECT_EQ(rig.c(2).expires_ns, 0);
}

TEST(SupervisorLimitsTest, AControllersZeroTorqueIsNotARelease) {
  Rig rig(Options(2));
  rig.c(0) = JointCommand{kNaN, kNaN, 0.0f, kNaN, 0};
  rig.c(1) = JointCommand{kNaN, kNaN, 0.5f, kNaN, 0};
  const SupervisorStatus s = rig.Run();
  EXPECT_EQ(s.released_mask, 0u);
  EXPECT_TRUE(Is(rig.c(0), kNaN, kNaN, 0.0f, kNaN));
}

// ---------------------------------------------------------------------------------------------
// Temperature

class SupervisorTemperatureTest : public ::testing::TestWithParam<LimitStrategy> {};

TEST_P(SupervisorTemperatureTest, WarnsThenActsAndStaysLatchedAfterCooling) {
  const LimitStrategy strategy = GetParam();
  SupervisorOptions o = Options(5);
  o.temperature_strategy = strategy;
  Rig rig(o);
  rig.Drain();
  rig.f(3).winding_temperature_C = 88;  // in the warning band
  SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.temperature_warnings, 1);
  EXPECT_EQ(rig.dut.module_flags(3) & kModuleTemperatureWarning, kModuleTemperatureWarning);
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(Is(rig.c(i), 0.1f, kNaN, kNaN, kNaN));
  auto events = rig.Drain();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SupervisorEventKind::kTemperatureWarning);
  EXPECT_FLOAT_EQ(events[0].value, 88);

  rig.f(3).winding_temperature_C = 50;
  rig.f(3).board_temperature_C = 96.5f;  // the hotter of the two counts
  s = rig.Step();
  EXPECT_EQ(s.reason_text(), std::string("module 3: temperature 96.5 degC above 95.0 degC (") + ToString(strategy) + ")");
  for (int cooled = 0; cooled < 2; ++cooled) {
    if (strategy == LimitStrategy::kStop) {
      EXPECT_EQ(s.state, LifecycleState::kFaulted);
      for (int i = 0; i < 5; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
    } else {
      EXPECT_EQ(s.state, LifecycleState::kArmed);
      EXPECT_TRUE(strategy == LimitStrategy::kHold ? Is(rig.c(3), Measured(3), 0, 0, 0) : Is(rig.c(3), kNaN, kNaN, 0, 0));
      EXPECT_TRUE(Is(rig.c(4), 0.1f, kNaN, kNaN, kNaN));
    }
    rig.f(3).board_temperature_C = 40;  // cooled down: nothing changes until a clear
    s = rig.Step();
  }
  rig.dut.RequestClearAll();
  s = rig.Step();
  EXPECT_EQ(s.latched_faults, 0);
  EXPECT_EQ(s.state, strategy == LimitStrategy::kStop ? LifecycleState::kReady : LifecycleState::kArmed);
}

INSTANTIATE_TEST_SUITE_P(EveryStrategy, SupervisorTemperatureTest,
                         ::testing::Values(LimitStrategy::kHold, LimitStrategy::kStop, LimitStrategy::kRelease),
                         [](const ::testing::TestParamInfo<LimitStrategy>& p) { return std::string(ToString(p.param)); });

// ---------------------------------------------------------------------------------------------
// E-stop

TEST(SupervisorEStopTest, EveryModuleGetsItsActionInTheVeryNextCycle) {
  SupervisorOptions o = Options(8);
  o.estop_action = EStopAction::kHold;
  o.estop_overrides = {{1, EStopAction::kRelease}, {6, EStopAction::kRelease}};
  Rig rig(o);
  rig.Drain();
  rig.dut.RequestEStop();
  const SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kEStopped);
  EXPECT_TRUE(s.estopped);
  EXPECT_FALSE(s.armed);
  for (int i = 0; i < 8; ++i) {
    if (i == 1 || i == 6) {
      EXPECT_TRUE(Is(rig.c(i), kNaN, kNaN, 0, 0)) << i;
    } else {
      EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
    }
    EXPECT_EQ(rig.c(i).expires_ns, rig.last_deadline() + kLifetimeNs) << i;
  }
  EXPECT_EQ(s.released_mask, (1u << 1) | (1u << 6));
  EXPECT_EQ(s.held_mask, 0xffu & ~((1u << 1) | (1u << 6)));
  const auto events = rig.Drain();
  EXPECT_TRUE(HasEvent(events, SupervisorEventKind::kEStop));
  EXPECT_TRUE(HasEvent(events, SupervisorEventKind::kStateChange));

  // It holds where each module was when it engaged, whatever the controller says later.
  rig.f(0).position_rad = 0.5f;
  rig.Step();
  EXPECT_TRUE(Is(rig.c(0), Measured(0), 0, 0, 0));

  // Release: disarmed (nothing written), and arming is explicit.
  rig.dut.ReleaseEStop();
  SupervisorStatus r = rig.Step();
  EXPECT_EQ(r.state, LifecycleState::kReady);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
  r = rig.Step();
  EXPECT_EQ(r.state, LifecycleState::kReady);
  EXPECT_EQ(rig.dut.RequestArm({}), "");
  r = rig.Step();
  EXPECT_EQ(r.state, LifecycleState::kArmed);
  for (int i = 0; i < 8; ++i) EXPECT_TRUE(Is(rig.c(i), 0.1f, kNaN, kNaN, kNaN)) << i;
}

TEST(SupervisorEStopTest, ReleaseByDefaultWithHoldOverrides) {
  SupervisorOptions o = Options(4);
  o.estop_action = EStopAction::kRelease;
  o.estop_overrides = {{0, EStopAction::kHold}};
  Rig rig(o);
  rig.dut.RequestEStop();
  rig.Step();
  EXPECT_TRUE(Is(rig.c(0), Measured(0), 0, 0, 0));
  for (int i = 1; i < 4; ++i) EXPECT_TRUE(Is(rig.c(i), kNaN, kNaN, 0, 0)) << i;
}

TEST(SupervisorEStopTest, WinsOverAReleaseInTheSameCycleAndIsRefusedToArm) {
  Rig rig(Options(3));
  rig.dut.RequestEStop();
  rig.Step();
  rig.dut.ReleaseEStop();
  rig.dut.RequestEStop();
  EXPECT_EQ(rig.Step().state, LifecycleState::kEStopped);
  EXPECT_EQ(rig.dut.RequestArm({}), "");  // the caller's conditions are fine ...
  const SupervisorStatus s = rig.Step();  // ... the cycle refuses
  EXPECT_EQ(s.state, LifecycleState::kEStopped);
  EXPECT_EQ(s.reason_text(), "cannot arm: the e-stop is engaged (release it, then arm)");
  EXPECT_TRUE(HasEvent(rig.Drain(), SupervisorEventKind::kArmRefused));
}

Supervisor* g_signal_target = nullptr;
void OnSigusr1(int) { g_signal_target->RequestEStop(); }

TEST(SupervisorEStopTest, FromARealSignalHandler) {
  Rig rig(Options(16));
  g_signal_target = &rig.dut;
  struct sigaction action {};
  struct sigaction previous {};
  action.sa_handler = &OnSigusr1;
  sigemptyset(&action.sa_mask);
  ASSERT_EQ(sigaction(SIGUSR1, &action, &previous), 0);
  ASSERT_EQ(raise(SIGUSR1), 0);
  ASSERT_EQ(sigaction(SIGUSR1, &previous, nullptr), 0);
  g_signal_target = nullptr;
  const SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kEStopped);
  for (int i = 0; i < 16; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
}

// ---------------------------------------------------------------------------------------------
// Faults: latched, no implicit resume, explicit clear.

TEST(SupervisorFaultTest, NoImplicitResumeAfterTheModuleFlagClears) {
  Rig rig(Options(6));
  rig.Drain();
  const uint32_t over_current = protocol::FaultMaskBit(protocol::FaultCode::kOverCurrent);
  rig.f(4).fault_flags = over_current;
  SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  EXPECT_TRUE(s.chain_held);
  EXPECT_EQ(s.fault_mask, 1u << 4);
  EXPECT_EQ(s.reason_text(), "module 4: fault over_current (the chain holds until clear)");
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
  auto events = rig.Drain();
  ASSERT_TRUE(HasEvent(events, SupervisorEventKind::kModuleFault, 4));
  for (const auto& e : events) {
    if (e.kind == SupervisorEventKind::kModuleFault) {
      EXPECT_EQ(e.code, static_cast<uint16_t>(protocol::FaultCode::kOverCurrent));
    }
  }

  rig.f(4).fault_flags = 0;  // the module's flag goes away (it was cleared on the module)
  for (int k = 0; k < 50; ++k) s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;

  // Arming is refused by the cycle while the fault is latched.
  EXPECT_EQ(rig.dut.RequestArm({}), "");
  s = rig.Step();
  EXPECT_EQ(s.reason_text(), "cannot arm: a latched fault awaits clear (module 4: over_current)");
  EXPECT_EQ(s.state, LifecycleState::kFaulted);

  // Clear another module: still latched.
  rig.dut.RequestClear(1);
  s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);

  rig.dut.RequestClear(4);
  s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kReady);
  EXPECT_EQ(s.clear_fault_mask, 1u << 4);
  EXPECT_EQ(s.latched_faults, 0);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
  EXPECT_EQ(rig.dut.RequestArm({}), "");
  s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kArmed);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(Is(rig.c(i), 0.1f, kNaN, kNaN, kNaN)) << i;
}

TEST(SupervisorFaultTest, AClearWhileTheFaultIsStillThereLatchesAgain) {
  Rig rig(Options(3));
  rig.f(0).fault_flags = protocol::FaultMaskBit(protocol::FaultCode::kImu);
  rig.Step();
  rig.dut.RequestClearAll();
  const SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  EXPECT_EQ(s.fault_mask, 1u);
  EXPECT_EQ(s.clear_fault_mask, 0x7u);  // the modules are still asked to clear theirs
  EXPECT_EQ(s.reason_text(), "module 0: fault imu (the chain holds until clear)");
}

TEST(SupervisorFaultTest, AnExpiredCommandIsReportedNotLatched) {
  Rig rig(Options(3), /*arm=*/false);
  rig.Drain();
  // Disarmed, the modules' watchdogs fire (as they should): command_expired and its fault bit.
  rig.f(1).command_expired = true;
  rig.f(1).fault_flags = protocol::FaultMaskBit(protocol::FaultCode::kCommandExpired);
  SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kReady);
  EXPECT_EQ(s.fault_mask, 0u);
  const auto events = rig.Drain();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SupervisorEventKind::kCommandExpired);
  EXPECT_EQ(events[0].module, 1);
  EXPECT_EQ(rig.dut.RequestArm({}), "");
  s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kArmed) << s.reason_text();
}

TEST(SupervisorFaultTest, AFaultWhileDisarmedLatchesButDoesNotStartHolding) {
  Rig rig(Options(3), /*arm=*/false);
  rig.f(2).fault_flags = protocol::FaultMaskBit(protocol::FaultCode::kUnderVoltage);
  const SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  EXPECT_TRUE(s.chain_held);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
  EXPECT_EQ(s.held_mask, 0u);
}

// ---------------------------------------------------------------------------------------------
// Module loss and the bus

void Miss(Rig* rig, int module, uint32_t cycles) {
  rig->f(module).fresh = false;
  rig->f(module).missed_cycles = cycles;
}

TEST(SupervisorLossTest, DegradeAfterExactlyModuleLossCycles) {
  SupervisorOptions o = Options(6);
  o.module_loss = ModuleLossPolicy::kDegrade;
  o.module_loss_cycles = 4;
  Rig rig(o);
  rig.Drain();
  for (uint32_t k = 1; k < 4; ++k) {
    Miss(&rig, 3, k);
    const SupervisorStatus s = rig.Step();
    EXPECT_EQ(s.lost_modules, 0) << k;
    EXPECT_TRUE(Is(rig.c(3), 0.1f, kNaN, kNaN, kNaN)) << k;
  }
  Miss(&rig, 3, 4);
  SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.lost_modules, 1);
  EXPECT_EQ(s.lost_mask, 1u << 3);
  EXPECT_EQ(s.degraded_modules, 1);
  EXPECT_EQ(s.state, LifecycleState::kArmed);
  EXPECT_TRUE(rig.dut.module_lost(3));
  EXPECT_TRUE(Is(rig.c(3), kNaN, kNaN, kNaN, kNaN));
  EXPECT_EQ(rig.c(3).expires_ns, 0);
  for (int i : {0, 1, 2, 4, 5}) EXPECT_TRUE(Is(rig.c(i), 0.1f, kNaN, kNaN, kNaN)) << i;
  EXPECT_EQ(s.reason_text(), "module 3: lost (no feedback for 4 cycles; DEGRADE)");
  auto events = rig.Drain();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SupervisorEventKind::kModuleLost);
  EXPECT_EQ(events[0].module, 3);

  // It comes back: still treated as lost until cleared.
  rig.f(3).fresh = true;
  rig.f(3).missed_cycles = 0;
  s = rig.Step();
  EXPECT_TRUE(rig.dut.module_lost(3));
  EXPECT_EQ(rig.c(3).expires_ns, 0);
  rig.dut.RequestClear(3);
  s = rig.Step();
  EXPECT_EQ(s.lost_modules, 0);
  EXPECT_TRUE(Is(rig.c(3), 0.1f, kNaN, kNaN, kNaN));
  EXPECT_EQ(s.state, LifecycleState::kArmed);
}

TEST(SupervisorLossTest, StopChainHoldsEveryModule) {
  SupervisorOptions o = Options(5);
  o.module_loss = ModuleLossPolicy::kStopChain;
  o.module_loss_cycles = 2;
  Rig rig(o);
  Miss(&rig, 1, 1);
  EXPECT_EQ(rig.Step().state, LifecycleState::kArmed);
  Miss(&rig, 1, 2);
  const SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  EXPECT_TRUE(s.chain_held);
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;  // last positions
  EXPECT_EQ(s.reason_text(), "module 1: lost (no feedback for 2 cycles; STOP_CHAIN)");
  EXPECT_EQ(s.degraded_modules, 0);
  EXPECT_EQ(s.latched_faults, 1);
}

TEST(SupervisorLossTest, BusOffStopsTheChainUntilClear) {
  Rig rig(Options(4));
  rig.Drain();
  EXPECT_EQ(rig.Step(true, BusState::kWarning).state, LifecycleState::kArmed);
  EXPECT_EQ(rig.Step(true, BusState::kPassive).bus, BusState::kPassive);
  for (int i = 0; i < 4; ++i) Miss(&rig, i, 1);
  SupervisorStatus s = rig.Step(true, BusState::kBusOff);
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  EXPECT_TRUE(s.chain_held);
  EXPECT_EQ(s.lost_modules, 4);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
  auto events = rig.Drain();
  int bus_events = 0;
  for (const auto& e : events) bus_events += e.kind == SupervisorEventKind::kBusState ? 1 : 0;
  EXPECT_EQ(bus_events, 3);  // warning, passive, bus_off
  // The bus recovers: still held.
  for (int i = 0; i < 4; ++i) rig.f(i).fresh = true, rig.f(i).missed_cycles = 0;
  s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  rig.dut.RequestClearAll();
  s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kReady);
  EXPECT_EQ(s.latched_faults, 0);
}

TEST(SupervisorLossTest, LostTelemetryEventsAreAFault) {
  Rig rig(Options(3));
  CycleInputs in;
  in.deadline_ns = rig.deadline;
  in.telemetry_events_overflowed = true;
  rig.Motion();
  SupervisorStatus s = rig.dut.Cycle(rig.fb, rig.cmd, in);
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  EXPECT_EQ(s.latched_faults, 1);
  EXPECT_EQ(s.reason_text(), "the telemetry log refused events (events_overflowed); the chain holds until clear");
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(Is(rig.c(i), Measured(i), 0, 0, 0)) << i;
  s = rig.Step();  // the flag is latched in the log too; here it stays latched until ClearAll
  EXPECT_EQ(s.state, LifecycleState::kFaulted);
  rig.dut.RequestClear(0);
  EXPECT_EQ(rig.Step().state, LifecycleState::kFaulted);
  rig.dut.RequestClearAll();
  EXPECT_EQ(rig.Step().state, LifecycleState::kReady);
}

TEST(SupervisorLossTest, BusOffUnderDegradeLosesEveryModule) {
  SupervisorOptions o = Options(4);
  o.module_loss = ModuleLossPolicy::kDegrade;
  Rig rig(o);
  for (int i = 0; i < 4; ++i) Miss(&rig, i, 1);
  const SupervisorStatus s = rig.Step(true, BusState::kBusOff);
  EXPECT_EQ(s.state, LifecycleState::kArmed);
  EXPECT_EQ(s.lost_modules, 4);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
}

// ---------------------------------------------------------------------------------------------
// Command lifetimes

TEST(SupervisorLifetimeTest, EveryCommandedModuleExpiresAfterTheLifetime) {
  Rig rig(Options(4));
  rig.Motion();
  rig.c(2) = JointCommand{};  // the controller leaves module 2 alone
  rig.c(3).expires_ns = 12345;  // whatever the controller wrote is replaced
  rig.Run();
  for (int i : {0, 1, 3}) EXPECT_EQ(rig.c(i).expires_ns, rig.last_deadline() + kLifetimeNs) << i;
  EXPECT_EQ(rig.c(2).expires_ns, 0);
  EXPECT_EQ(rig.dut.module_flags(2) & kModuleNotCommanded, kModuleNotCommanded);
}

TEST(SupervisorLifetimeTest, AnUnhealthyLoopWritesNoMotion) {
  Rig rig(Options(4));
  rig.Drain();
  SupervisorStatus s = rig.Step(false);
  EXPECT_TRUE(s.motion_withheld);
  EXPECT_EQ(s.state, LifecycleState::kArmed);
  for (int i = 0; i < 4; ++i) {
    EXPECT_TRUE(Is(rig.c(i), kNaN, kNaN, kNaN, kNaN)) << i;
    EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
  }
  EXPECT_TRUE(HasEvent(rig.Drain(), SupervisorEventKind::kLoopUnhealthy));
  s = rig.Step(true);
  EXPECT_FALSE(s.motion_withheld);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(rig.c(i).expires_ns, rig.last_deadline() + kLifetimeNs) << i;
  EXPECT_TRUE(HasEvent(rig.Drain(), SupervisorEventKind::kLoopHealthy));
}

TEST(SupervisorLifetimeTest, ShortSpansWriteNothing) {
  Rig rig(Options(4));
  std::vector<JointCommand> three(3, JointCommand{0.1f, kNaN, kNaN, kNaN, 99});
  CycleInputs in;
  in.deadline_ns = 5;
  const SupervisorStatus s = rig.dut.Cycle(rig.fb, three, in);
  for (const auto& c : three) {
    EXPECT_TRUE(Is(c, kNaN, kNaN, kNaN, kNaN));
    EXPECT_EQ(c.expires_ns, 0);
  }
  EXPECT_EQ(s.reason_text(), "supervisor: feedback or commands shorter than module_count; nothing written");
}

TEST(SupervisorLifetimeTest, DisarmedWritesNothing) {
  Rig rig(Options(4), /*arm=*/false);
  rig.Step();
  for (int i = 0; i < 4; ++i) EXPECT_EQ(rig.c(i).expires_ns, 0) << i;
  rig.Arm();
  rig.dut.RequestDisarm();
  EXPECT_EQ(rig.Step().state, LifecycleState::kReady);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(Is(rig.c(i), kNaN, kNaN, kNaN, kNaN)) << i;
}

// ---------------------------------------------------------------------------------------------
// Arming through the supervisor

TEST(SupervisorArmTest, TheCallersConditionsAreCheckedAtOnce) {
  Rig rig(Options(4), /*arm=*/false);
  ArmConditions c;
  c.estimator_healthy = false;
  c.estimator_reason = "not converged";
  EXPECT_EQ(rig.dut.RequestArm(c), "cannot arm: the estimator is unhealthy: not converged");
  EXPECT_EQ(rig.Step().state, LifecycleState::kReady);
}

TEST(SupervisorArmTest, AModulesLatchedLimitRefusesTheArm) {
  SupervisorOptions o = Options(4);
  o.position_strategy = LimitStrategy::kHold;
  Rig rig(o);
  rig.Motion();
  rig.c(2).position_rad = 2.0f;
  rig.Run();
  rig.dut.RequestDisarm();
  rig.Step();
  EXPECT_EQ(rig.dut.RequestArm({}), "");
  const SupervisorStatus s = rig.Step();
  EXPECT_EQ(s.state, LifecycleState::kReady);
  EXPECT_EQ(s.reason_text(), "cannot arm: module 2 has a latched limit (HOLD); clear it first");
}

TEST(SupervisorArmTest, TheStateMachineShowsInStatusAndEvents) {
  Rig rig(Options(2), /*arm=*/false);
  auto events = rig.Drain();
  ASSERT_EQ(events.size(), 2u);  // configuring -> discovering -> ready
  EXPECT_EQ(events[0].kind, SupervisorEventKind::kStateChange);
  EXPECT_EQ(events[0].code, static_cast<uint16_t>(LifecycleState::kDiscovering));
  EXPECT_EQ(events[0].value, static_cast<float>(LifecycleState::kConfiguring));
  EXPECT_EQ(events[1].code, static_cast<uint16_t>(LifecycleState::kReady));
  rig.Step();
  EXPECT_EQ(rig.dut.published_status().state, LifecycleState::kReady);
  EXPECT_EQ(rig.dut.published_status().cycles, 1u);
  rig.dut.RequestShutdown();
  EXPECT_EQ(rig.Step().state, LifecycleState::kShuttingDown);
  EXPECT_EQ(rig.dut.published_status().state, LifecycleState::kShuttingDown);
}

// ---------------------------------------------------------------------------------------------
// The event ring and no allocation

TEST(SupervisorEventsTest, ARingOfFixedCapacityCountsWhatItDrops) {
  SupervisorOptions o = Options(8);
  o.event_capacity = 4;
  o.position_strategy = LimitStrategy::kHold;
  Rig rig(o, /*arm=*/false);  // 2 state changes in the ring
  rig.Arm();                  // 3
  rig.Motion();
  for (int i = 0; i < 8; ++i) rig.c(i).position_rad = 3.0f;  // 8 trips: 1 fits
  const SupervisorStatus s = rig.Run();
  EXPECT_EQ(s.events_dropped, 7u);
  auto events = rig.Drain();
  ASSERT_EQ(events.size(), 4u);
  EXPECT_EQ(events[3].kind, SupervisorEventKind::kLimitTripped);
  EXPECT_EQ(events[3].module, 0);
  EXPECT_EQ(events[3].time_ns, rig.last_deadline());
  EXPECT_FLOAT_EQ(events[3].value, 3.0f);
}

TEST(SupervisorEventsTest, AnotherThreadDrainsWhileTheCycleRunsAndRequestsArrive) {
  SupervisorOptions o = Options(4);
  o.event_capacity = 64;
  Rig rig(o);
  rig.Drain();
  std::atomic<bool> done{false};
  std::atomic<int> drained{0};
  std::thread consumer([&] {
    SupervisorEvent e;
    while (!done.load(std::memory_order_acquire)) {
      while (rig.dut.PopEvent(&e)) drained.fetch_add(1, std::memory_order_relaxed);
      std::this_thread::yield();
    }
    while (rig.dut.PopEvent(&e)) drained.fetch_add(1, std::memory_order_relaxed);
  });
  std::thread requester([&] {
    for (int k = 0; k < 200; ++k) {
      rig.dut.RequestEStop();
      std::this_thread::yield();
      rig.dut.ReleaseEStop();
    }
  });
  uint64_t cycles = 0;
  for (int k = 0; k < 5000; ++k) {
    rig.f(0).winding_temperature_C = (k % 2 == 0) ? 90.0f : 30.0f;  // a warning every other cycle
    rig.Step();
    ++cycles;
  }
  requester.join();
  rig.Step();  // a pending e-stop wins over a pending release in the same cycle
  rig.dut.ReleaseEStop();
  rig.Step();
  done.store(true, std::memory_order_release);
  consumer.join();
  const SupervisorStatus s = rig.dut.status();
  EXPECT_EQ(cycles, 5000u);
  EXPECT_GT(drained.load(), 0);
  // Every event was either drained or counted as dropped (at least the 2500 warnings).
  EXPECT_GE(static_cast<uint64_t>(drained.load()) + s.events_dropped, 2500u);
  EXPECT_EQ(s.state, LifecycleState::kReady);  // released, and not re-armed
}

TEST(SupervisorRealtimeTest, CycleAllocatesNothing) {
  SupervisorOptions o = Options(16);
  o.velocity_strategy = LimitStrategy::kHold;
  o.torque_strategy = LimitStrategy::kRelease;
  o.module_loss = ModuleLossPolicy::kDegrade;
  o.estop_overrides = {{3, EStopAction::kRelease}};
  Rig rig(o);
  long allocations = 0;
  {
    testing::LimitMalloc guard;
    for (int k = 0; k < 2000; ++k) {
      rig.Motion();
      rig.c(k % 16).position_rad = 2.5f;           // clamped
      if (k % 97 == 0) rig.c(5).velocity_rad_s = 9;  // held
      if (k % 89 == 0) rig.c(6).torque_Nm = 11;      // released
      rig.f(7).fresh = (k % 300) < 250;
      rig.f(7).missed_cycles = rig.f(7).fresh ? 0 : static_cast<uint32_t>(k % 300 - 249);
      rig.f(8).winding_temperature_C = (k % 400) < 200 ? 30.0f : 97.0f;
      rig.f(9).fault_flags = (k % 500) == 100 ? 1u : 0u;
      if (k % 250 == 50) rig.dut.RequestEStop();
      if (k % 250 == 60) rig.dut.ReleaseEStop();
      if (k % 250 == 70) rig.dut.RequestClearAll();
      if (k % 250 == 80) (void)rig.dut.RequestArm({}) ;
      (void)rig.Run(k % 333 != 0, k % 700 == 5 ? BusState::kBusOff : BusState::kOk);
      SupervisorEvent e;
      while (rig.dut.PopEvent(&e)) {
      }
    }
    allocations = guard.allocations();
  }
  // RequestArm builds its std::string only for a refusal; with no conditions it returns "".
  EXPECT_EQ(allocations, 0);
}

}  // namespace
}  // namespace snake::daemon
