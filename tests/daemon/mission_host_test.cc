// A mission run through the MissionHost: the commands reach the control thread's queue in the
// gaits library's own names and units, validated (unknown parameters, wrong units and ranges are
// refused with the library's message); telemetry comes from the control thread's snapshot.
#include "snake/daemon/mission_host.h"

#include <gtest/gtest.h>

#include <fstream>
#include <numbers>
#include <sstream>
#include <variant>

#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/interpreter.h"

namespace snake::daemon {
namespace {

using scripting::Interpreter;
using scripting::MissionState;

class MissionHostTest : public ::testing::Test {
 protected:
  MissionHostTest() : schema_(MissionSchema()), queue_(64) {
    TelemetrySnapshot s;
    s.module_count = 16;
    s.expected_modules = 16;
    for (int i = 0; i < 16; ++i) {
      s.modules[static_cast<std::size_t>(i)].present = true;
      s.modules[static_cast<std::size_t>(i)].temperature_degC = 30.0 + i;
    }
    s.estimate_valid = true;
    s.estimator_healthy = true;
    s.roll_rad = 0.25;
    telemetry_.Write(s);
  }

  /// Compiles and runs `text` to its end with the host refreshed before every tick.
  Interpreter& Run(const std::string& text, MissionHostOptions options = {}) {
    file_ = scripting::SourceFile{"host.mission", text};
    auto r = scripting::Compile(file_, schema_);
    EXPECT_TRUE(r.program) << scripting::Format(file_, r.diagnostics);
    program_ = std::move(r.program);
    options.log = [this](std::string_view k, std::string_view t) { logged_.push_back(std::string(k) + ": " + std::string(t)); };
    host_ = std::make_unique<MissionHost>(schema_, telemetry_, queue_, options);
    dut_ = std::make_unique<Interpreter>(*program_, *host_, *host_);
    dut_->Start(0.0);
    for (int t = 0; t < 1000 && !dut_->finished(); ++t) {
      host_->Refresh();
      dut_->Tick(t * 0.01);
    }
    return *dut_;
  }
  std::vector<ControlCommand> Drain() {
    std::vector<ControlCommand> out;
    ControlCommand c;
    while (queue_.TryPop(&c)) out.push_back(c);
    return out;
  }

  scripting::Schema schema_;
  SeqLock<TelemetrySnapshot> telemetry_;
  SpscQueue<ControlCommand> queue_;
  scripting::SourceFile file_;
  std::unique_ptr<scripting::Program> program_;
  std::unique_ptr<MissionHost> host_;
  std::unique_ptr<Interpreter> dut_;
  std::vector<std::string> logged_;
};

TEST_F(MissionHostTest, GaitParametersArriveInTheLibrarysUnits) {
  auto& dut = Run("gait rolling_helix amplitude = 0.9rad, temporal_frequency = 0.25Hz\n"
                  "gait slithering amplitude = 0.5rad, temporal_frequency = 0.5Hz\n");
  ASSERT_EQ(dut.state(), MissionState::kCompleted);
  const auto commands = Drain();
  ASSERT_EQ(commands.size(), 2u);
  const auto& helix = std::get<gaits::RollingHelixParameters>(commands[0].gait);
  EXPECT_DOUBLE_EQ(helix.amplitude_rad, 0.9);
  EXPECT_NEAR(helix.temporal_frequency_cycles_s, 0.25, 1e-12);  // cycles/s, from Hz
  EXPECT_DOUBLE_EQ(helix.spatial_frequency_cycles_per_module, 0.05);  // the library's default
  const auto& slither = std::get<gaits::SlitheringParameters>(commands[1].gait);
  EXPECT_NEAR(slither.temporal_frequency_rad_s, std::numbers::pi, 1e-12);  // rad/s, from 0.5 Hz
}

TEST_F(MissionHostTest, SetIsValidatedAgainstTheRunningGait) {
  TelemetrySnapshot s = telemetry_.Read();
  s.gait_running = true;
  s.gait = gaits::DefaultParameters(gaits::GaitKind::kPipeCrawl);
  telemetry_.Write(s);
  // In a procedure the checker cannot know the gait; the host refuses the wrong unit.
  auto& dut = Run("proc widen() {\n  set amplitude = 0.9rad\n}\nwiden()\n");
  EXPECT_EQ(dut.state(), MissionState::kFailed);
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message, "set amplitude was refused: amplitude of pipe_crawl is in rad/SL, not rad");
  EXPECT_TRUE(Drain().empty());
}

TEST_F(MissionHostTest, GainsGoToTheControlThreadOrAreRefusedWithTheChainsReason) {
  auto& dut = Run("gains kp = 20Nm/rad, kd = 0.5Nm*s/rad\n");
  ASSERT_EQ(dut.state(), MissionState::kCompleted);
  const auto commands = Drain();
  ASSERT_EQ(commands.size(), 1u);
  EXPECT_EQ(commands[0].kind, ControlCommand::Kind::kGains);
  ASSERT_EQ(commands[0].value_count, 2);
  EXPECT_STREQ(commands[0].names[0].text, "kp");
  EXPECT_DOUBLE_EQ(commands[0].values[0], 20.0);
  EXPECT_STREQ(commands[0].names[1].text, "kd");
  EXPECT_DOUBLE_EQ(commands[0].values[1], 0.5);

  MissionHostOptions can;
  can.module_gains = false;
  can.module_gains_refusal = "chain 'body' (can) cannot take module gains from snaked";
  auto& refused = Run("gains kp = 20Nm/rad\n", can);
  EXPECT_EQ(refused.state(), MissionState::kFailed);
  ASSERT_TRUE(refused.error());
  EXPECT_EQ(refused.error()->diagnostic.message,
            "gains was refused: chain 'body' (can) cannot take module gains from snaked");
  EXPECT_TRUE(Drain().empty());
}

// A torque motion is checked by the gaits library here, off the control thread: its options'
// ranges are its own (nu = 0 has no rolling direction; the head drive within max_torque).
TEST_F(MissionHostTest, TorqueMotionsAreCheckedWithTheLibrarysMessage) {
  auto& ok = Run("motion roll_in_shape nu = 1.5Nm/rad, max_torque = 5Nm\n");
  ASSERT_EQ(ok.state(), MissionState::kCompleted);
  auto commands = Drain();
  ASSERT_EQ(commands.size(), 1u);
  EXPECT_EQ(commands[0].kind, ControlCommand::Kind::kMotion);
  EXPECT_STREQ(commands[0].motion, "roll_in_shape");
  auto& zero = Run("motion roll_in_shape nu = 0Nm/rad\n");
  EXPECT_EQ(zero.state(), MissionState::kFailed);
  ASSERT_TRUE(zero.error());
  EXPECT_EQ(zero.error()->diagnostic.message.rfind("motion roll_in_shape was refused: RollInShapeOptions::nu_Nm_rad = 0", 0), 0u)
      << zero.error()->diagnostic.message;
  EXPECT_NE(zero.error()->diagnostic.message.find("nu_Nm_rad"), std::string::npos) << zero.error()->diagnostic.message;
  auto& head = Run("motion sliding lambda = -1Nm, head_amplitude = 3Nm, max_torque = 2Nm\n");
  EXPECT_EQ(head.state(), MissionState::kFailed);
  ASSERT_TRUE(head.error());
  EXPECT_NE(head.error()->diagnostic.message.find("head_amplitude"), std::string::npos)
      << head.error()->diagnostic.message;
  EXPECT_TRUE(Drain().empty());
}

TEST_F(MissionHostTest, OutOfRangeValuesGetTheLibrarysMessage) {
  TelemetrySnapshot s = telemetry_.Read();
  s.gait_running = true;
  s.gait = gaits::DefaultParameters(gaits::GaitKind::kSlithering);
  telemetry_.Write(s);
  auto& dut = Run("proc widen(a: rad) {\n  set amplitude = a\n}\nwiden(3rad)\n");
  ASSERT_TRUE(dut.error());
  EXPECT_NE(dut.error()->diagnostic.message.find("set amplitude was refused: SlitheringParameters::amplitude_rad = 3 is outside the valid range"),
            std::string::npos) << dut.error()->diagnostic.message;
}

TEST_F(MissionHostTest, TelemetryComesFromTheSnapshot) {
  auto& dut = Run("assert chain.count == 16, \"count\"\n"
                  "assert module[3].temperature == 32degC, \"module 3\"\n"
                  "assert estimate.roll == 0.25rad, \"roll\"\n"
                  "log module[16].temperature\n"
                  "log module[17].temperature\n");
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message, "module[17].temperature is not available: no such module in the chain");
  ASSERT_EQ(logged_.size(), 1u);
  EXPECT_EQ(logged_[0], "mission log: 45 degC");
}

TEST_F(MissionHostTest, AQuietModuleIsMissingDataNotAValue) {
  TelemetrySnapshot s = telemetry_.Read();
  s.modules[4].present = false;
  telemetry_.Write(s);
  auto& dut = Run("assert not module[5].present, \"lost\"\nlog module[5].torque\n");
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message, "module[5].torque is not available: the module is not answering");
}

TEST_F(MissionHostTest, StopHoldReleaseAndComplianceReachTheQueue) {
  TelemetrySnapshot s = telemetry_.Read();
  s.gait_running = true;
  s.gait = gaits::DefaultParameters(gaits::GaitKind::kPoleClimbing);
  telemetry_.Write(s);
  auto& dut = Run("gait pole_climbing amplitude = 1.1rad\ncompliance on amplitude = 0.1rad\nhold\nstop\nrelease\nlifetime 150ms\n");
  ASSERT_EQ(dut.state(), MissionState::kCompleted);
  const auto c = Drain();
  ASSERT_EQ(c.size(), 6u);
  EXPECT_EQ(c[1].kind, ControlCommand::Kind::kComplianceOn);
  ASSERT_EQ(c[1].value_count, 1);
  EXPECT_STREQ(c[1].names[0].text, "amplitude_rad");
  EXPECT_DOUBLE_EQ(c[1].values[0], 0.1);
  EXPECT_EQ(c[2].kind, ControlCommand::Kind::kHold);
  EXPECT_EQ(c[3].kind, ControlCommand::Kind::kStop);
  EXPECT_EQ(c[4].kind, ControlCommand::Kind::kRelease);
  EXPECT_EQ(c[5].kind, ControlCommand::Kind::kLifetime);
  EXPECT_DOUBLE_EQ(c[5].value, 0.15);
}

TEST_F(MissionHostTest, AGaitThenASetInOneTickUseTheCommandedGait) {
  // Nothing applies the commands here (no control thread): the set must still see the gait the
  // mission just selected, and carry its parameters, not the snapshot's.
  auto& dut = Run("gait slithering amplitude = 0.5rad\n"
                  "set amplitude = 0.6rad over 2s\n"
                  "set steering_offset = 0.1rad\n"
                  "assert gait.name == \"slithering\", \"the commanded gait\"\n"
                  "assert gait.amplitude == 0.6rad, \"the commanded value\"\n");
  ASSERT_EQ(dut.state(), MissionState::kCompleted)
      << (dut.error() ? dut.error()->diagnostic.message : dut.abort_reason());
  const auto c = Drain();
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c[0].sequence, 1u);
  EXPECT_EQ(c[2].sequence, 3u);
  const auto& last = std::get<gaits::SlitheringParameters>(c[2].gait);
  EXPECT_DOUBLE_EQ(last.amplitude_rad, 0.6);  // the first set is not undone by the second
  EXPECT_DOUBLE_EQ(last.steering_offset_rad, 0.1);
}

TEST_F(MissionHostTest, ComplianceRhoMustBeInTheRunningGaitsUnit) {
  TelemetrySnapshot s = telemetry_.Read();
  s.gait_running = true;
  s.gait = gaits::DefaultParameters(gaits::GaitKind::kPipeCrawl);
  telemetry_.Write(s);
  auto& dut = Run("proc c() {\n  compliance on amplitude = 0.1rad\n}\nc()\n");
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message,
            "compliance on was refused: rho amplitude of pipe_crawl is in rad/SL, not rad");
}

TEST_F(MissionHostTest, ComputedMotionArgumentsAreRangeChecked) {
  auto& dut = Run("let t = 50Nm\nmotion roll_in_shape nu = 1Nm/rad, max_torque = t\n");
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message,
            "motion roll_in_shape was refused: max_torque = 50 Nm is outside its range [0 Nm, 12 Nm]");
  EXPECT_TRUE(Drain().empty());
}

// The README's demo mission through the real host, with a stand-in for the control thread that
// applies each queued command at the next cycle (instantly: no ramps) and publishes a snapshot.
TEST_F(MissionHostTest, TheDemoMissionRunsToItsEnd) {
  std::ifstream in(std::string(SNAKE_SOURCE_DIR) + "/missions/demo.mission");
  std::ostringstream text;
  text << in.rdbuf();
  file_ = scripting::SourceFile{"missions/demo.mission", text.str()};
  auto r = scripting::Compile(file_, schema_);
  ASSERT_TRUE(r.program) << scripting::Format(file_, r.diagnostics);
  MissionHost host(schema_, telemetry_, queue_);
  Interpreter dut(*r.program, host, host);
  dut.Start(0.0);
  int commands = 0;
  for (int t = 0; t < 20000 && !dut.finished(); ++t) {
    TelemetrySnapshot s = telemetry_.Read();
    ControlCommand c;
    while (queue_.TryPop(&c)) {
      ++commands;
      if (c.kind == ControlCommand::Kind::kGait || c.kind == ControlCommand::Kind::kSet) {
        s.gait_running = true;
        s.gait = c.gait;
      } else if (c.kind == ControlCommand::Kind::kStop || c.kind == ControlCommand::Kind::kRelease) {
        s.gait_running = false;
      }
      s.applied_command = c.sequence;
    }
    telemetry_.Write(s);
    host.Refresh();
    dut.Tick(t * 0.01);
  }
  ASSERT_TRUE(dut.finished());
  EXPECT_EQ(dut.state(), MissionState::kCompleted)
      << dut.abort_reason() << (dut.error() ? scripting::FormatRuntimeError(file_, dut.error()->diagnostic, dut.error()->stack) : "");
  // lifetime, 3 gaits, a set, compliance on and off, stop (the last tick's are still queued).
  commands += static_cast<int>(Drain().size());
  EXPECT_EQ(commands, 8);
}

TEST_F(MissionHostTest, AFullQueueIsARefusalNotALoss) {
  SpscQueue<ControlCommand> tiny(1);
  MissionHost host(schema_, telemetry_, tiny);
  host.Refresh();
  scripting::Command stop;
  stop.kind = scripting::CommandKind::kStop;
  EXPECT_TRUE(host.Submit(stop).accepted);
  const auto r = host.Submit(stop);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, "the control loop is not taking commands (queue full)");
}

}  // namespace
}  // namespace snake::daemon
