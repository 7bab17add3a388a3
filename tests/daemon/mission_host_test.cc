// A mission run through the MissionHost: the commands reach the control thread's queue in the
// gaits library's own names and units, validated (unknown parameters, wrong units and ranges are
// refused with the library's message); telemetry comes from the control thread's snapshot.
#include "snake/daemon/mission_host.h"

#include <gtest/gtest.h>

#include <numbers>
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
  Interpreter& Run(const std::string& text) {
    file_ = scripting::SourceFile{"host.mission", text};
    auto r = scripting::Compile(file_, schema_);
    EXPECT_TRUE(r.program) << scripting::Format(file_, r.diagnostics);
    program_ = std::move(r.program);
    host_ = std::make_unique<MissionHost>(schema_, telemetry_, queue_, MissionHostOptions{[this](std::string_view k, std::string_view t) {
      logged_.push_back(std::string(k) + ": " + std::string(t));
    }});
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
