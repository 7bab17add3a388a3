// snakectl's library side: values with units into base units, command lines into requests
// (checked against the real schema), exit codes, and replies printed for people.
#include "snake/daemon/cli_client.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <sstream>

#include "snake/daemon/mission_schema.h"

namespace snake::daemon::cli {
namespace {

const scripting::Schema& TheSchema() {
  static const scripting::Schema schema = MissionSchema();
  return schema;
}

int UsageCode(const std::vector<std::string>& args, std::string* message = nullptr) {
  try {
    BuildCommand(args, TheSchema());
  } catch (const CommandError& e) {
    if (message) *message = e.what();
    return e.exit_code();
  }
  return 0;
}

TEST(CliClientTest, ParseQuantityToBaseUnits) {
  std::string error;
  auto q = ParseQuantity("0.6rad", &error);
  ASSERT_TRUE(q) << error;
  EXPECT_DOUBLE_EQ(q->value, 0.6);
  EXPECT_EQ(q->dim, scripting::dims::kAngle);
  q = ParseQuantity("-20deg", &error);
  ASSERT_TRUE(q) << error;
  EXPECT_NEAR(q->value, -20.0 * std::numbers::pi / 180.0, 1e-12);
  q = ParseQuantity("150ms", &error);
  ASSERT_TRUE(q) << error;
  EXPECT_DOUBLE_EQ(q->value, 0.15);
  EXPECT_EQ(q->dim, scripting::dims::kTime);
  q = ParseQuantity("0.5Hz", &error);
  ASSERT_TRUE(q) << error;
  EXPECT_NEAR(q->value, std::numbers::pi, 1e-12);  // cycles per second: 2 pi rad/s
  q = ParseQuantity("3", &error);
  ASSERT_TRUE(q) << error;
  EXPECT_TRUE(q->dim.dimensionless());
  EXPECT_FALSE(ParseQuantity("2sec", &error));
  EXPECT_NE(error.find("sec"), std::string::npos) << error;
  EXPECT_FALSE(ParseQuantity("rad", &error));
  EXPECT_FALSE(ParseQuantity("1 rad", &error));
  EXPECT_FALSE(ParseQuantity("", &error));
}

TEST(CliClientTest, GaitValuesAreCheckedAgainstTheSchemaAndSentInBaseUnits) {
  const Command c = BuildCommand({"gait", "slithering", "amplitude=20deg"}, TheSchema());
  EXPECT_EQ(c.kind, CommandKind::kOneShot);
  ASSERT_TRUE(c.request.has_gait());
  EXPECT_EQ(c.request.gait().name(), "slithering");
  EXPECT_NEAR(c.request.gait().parameters().at("amplitude"), 20.0 * std::numbers::pi / 180.0, 1e-12);
  std::string message;
  EXPECT_EQ(UsageCode({"gait", "slithering", "amplitude=2s"}, &message), kExitUsage);
  EXPECT_EQ(message, "gait slithering amplitude needs a number in rad, got a number in s ('2s')");
  EXPECT_EQ(UsageCode({"gait", "slithering", "speed=1"}, &message), kExitUsage);
  EXPECT_NE(message.find("gait slithering has no parameter 'speed' (parameters: "), std::string::npos) << message;
  EXPECT_EQ(UsageCode({"gait", "moonwalk"}, &message), kExitUsage);
  EXPECT_NE(message.find("unknown gait 'moonwalk'"), std::string::npos);
  EXPECT_EQ(UsageCode({"gait", "slithering", "amplitude"}), kExitUsage);
  EXPECT_EQ(UsageCode({"gait"}), kExitUsage);
}

TEST(CliClientTest, OtherCommands) {
  Command c = BuildCommand({"set", "amplitude", "0.9rad", "over", "2s"}, TheSchema());
  EXPECT_EQ(c.request.set().parameter(), "amplitude");
  EXPECT_DOUBLE_EQ(c.request.set().value(), 0.9);
  EXPECT_DOUBLE_EQ(c.request.set().over_s(), 2.0);
  EXPECT_EQ(UsageCode({"set", "amplitude"}), kExitUsage);
  EXPECT_EQ(UsageCode({"set", "amplitude", "0.9rad", "over", "2rad"}), kExitUsage);

  c = BuildCommand({"clear", "3"}, TheSchema());
  EXPECT_TRUE(c.request.clear_faults().has_module());
  EXPECT_EQ(c.request.clear_faults().module(), 3u);
  EXPECT_FALSE(BuildCommand({"clear"}, TheSchema()).request.clear_faults().has_module());
  EXPECT_EQ(UsageCode({"clear", "x"}), kExitUsage);

  c = BuildCommand({"watch", "--rate", "20", "--count", "5", "gait.amplitude"}, TheSchema());
  EXPECT_EQ(c.kind, CommandKind::kWatch);
  EXPECT_DOUBLE_EQ(c.request.watch().rate_hz(), 20.0);
  EXPECT_EQ(c.request.watch().count(), 5u);
  ASSERT_EQ(c.request.watch().fields_size(), 1);
  EXPECT_DOUBLE_EQ(BuildCommand({"watch"}, TheSchema()).request.watch().rate_hz(), 10.0);
  EXPECT_EQ(UsageCode({"watch", "--rate", "0"}), kExitUsage);
  EXPECT_EQ(UsageCode({"watch", "--rate", "5Hz"}), kExitUsage);
  EXPECT_EQ(UsageCode({"watch", "--count"}), kExitUsage);

  c = BuildCommand({"log", "export", "feedback", "--since", "10", "--until", "2min"}, TheSchema());
  EXPECT_EQ(c.request.log_export().table(), "feedback");
  EXPECT_DOUBLE_EQ(c.request.log_export().since_s(), 10.0);
  EXPECT_DOUBLE_EQ(c.request.log_export().until_s(), 120.0);
  EXPECT_EQ(UsageCode({"log", "export"}), kExitUsage);
  EXPECT_EQ(UsageCode({"log"}), kExitUsage);

  EXPECT_EQ(BuildCommand({"lease", "acquire"}, TheSchema()).request.lease().action(), snaked::v1::Lease::ACQUIRE);
  EXPECT_EQ(UsageCode({"lease", "steal"}), kExitUsage);
  EXPECT_EQ(BuildCommand({}, TheSchema()).kind, CommandKind::kShell);
  EXPECT_EQ(BuildCommand({"shell"}, TheSchema()).kind, CommandKind::kShell);
  EXPECT_TRUE(BuildCommand({"estop"}, TheSchema()).request.has_estop());
  EXPECT_EQ(UsageCode({"status", "extra"}), kExitUsage);
  EXPECT_EQ(UsageCode({"frobnicate"}), kExitUsage);
  EXPECT_EQ(UsageCode({"run", "/nonexistent/x.mission"}), kExitNoInput);
}

TEST(CliClientTest, ExitCodes) {
  Reply r;
  r.set_ok(true);
  EXPECT_EQ(ExitCode(r), kExitOk);
  r.set_ok(false);
  r.mutable_error()->set_code(snaked::v1::ERROR_LEASE_HELD);
  EXPECT_EQ(ExitCode(r), 75);
  r.mutable_error()->set_code(snaked::v1::ERROR_BAD_MISSION);
  EXPECT_EQ(ExitCode(r), 65);
  r.mutable_error()->set_code(snaked::v1::ERROR_PERMISSION_DENIED);
  EXPECT_EQ(ExitCode(r), 77);
  r.mutable_error()->set_code(snaked::v1::ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(ExitCode(r), 1);
}

TEST(CliClientTest, PrintsStatusAndErrors) {
  Reply r;
  r.set_ok(true);
  auto* s = r.mutable_status();
  s->set_state(snaked::v1::STATE_IDLE);
  auto* c = s->add_chains();
  c->set_name("sim");
  c->set_transport("can-inproc");
  c->set_modules(16);
  c->set_expected_modules(16);
  s->mutable_lease()->set_held(true);
  s->mutable_lease()->set_holder("alice");
  s->mutable_lease()->set_pid(42);
  s->mutable_lease()->set_since("2026-12-18T09:16:06Z");
  std::ostringstream out, err;
  PrintReply(r, out, err);
  EXPECT_EQ(out.str(),
            "state: idle\n"
            "chain sim: 16/16 modules, can-inproc, no gait\n"
            "command lease: held by alice (pid 42, uid 0) since 2026-12-18T09:16:06Z\n");
  EXPECT_EQ(err.str(), "");

  Reply e;
  e.mutable_error()->set_code(snaked::v1::ERROR_BAD_MISSION);
  e.mutable_error()->set_message("<prompt>: 1 error");
  e.mutable_error()->set_diagnostics("<prompt>:1:6: error: x\n  wait 5\n       ^");
  std::ostringstream out2, err2;
  PrintReply(e, out2, err2);
  EXPECT_EQ(out2.str(), "");
  EXPECT_EQ(err2.str(), "snakectl: <prompt>: 1 error\n<prompt>:1:6: error: x\n  wait 5\n       ^\n");
}

// The estimator's line: health, filter, why not healthy, the consistency of its last update and
// its resets with the last one's reason.
TEST(CliClientTest, PrintsTheEstimatorsConsistencyAndResets) {
  Reply r;
  r.set_ok(true);
  auto* s = r.mutable_status();
  s->set_state(snaked::v1::STATE_IDLE);
  auto* e = s->mutable_estimator();
  e->set_healthy(false);
  e->set_filter("ssukf");
  e->set_detail("the pose filter diverged and was reset");
  e->set_resets(2);
  e->set_last_reset("reset: innovations inconsistent");
  e->set_nis_per_row(112.456);
  std::ostringstream out, err;
  PrintReply(r, out, err);
  EXPECT_EQ(out.str(),
            "state: idle\n"
            "estimator: NOT healthy (ssukf): the pose filter diverged and was reset; NIS per row 112.46, 2 resets "
            "(last: reset: innovations inconsistent)\n"
            "command lease: free\n");
  e->set_healthy(true);
  e->clear_detail();
  e->set_resets(0);
  e->clear_last_reset();
  e->set_nis_per_row(0.93);
  std::ostringstream out2;
  PrintReply(r, out2, err);
  EXPECT_EQ(out2.str(), "state: idle\nestimator: healthy (ssukf); NIS per row 0.93, 0 resets\ncommand lease: free\n");
  EXPECT_EQ(err.str(), "");
}

TEST(CliClientTest, DefaultSocketPathFollowsTheConfigRule) {
  ConfigEnvironment env;
  EXPECT_EQ(DefaultSocketPath(env), "snaked-run/snaked.sock");
  env.runtime_directory = "/run/snaked";
  EXPECT_EQ(DefaultSocketPath(env), "/run/snaked/snaked.sock");
  EXPECT_NE(DefaultClientName().find('@'), std::string::npos);
}

TEST(CliClientTest, ConnectingWithoutADaemonIsUnavailable) {
  try {
    Connection c("/nonexistent-dir-snaked/snaked.sock");
    FAIL();
  } catch (const CommandError& e) {
    EXPECT_EQ(e.exit_code(), kExitUnavailable);
    EXPECT_NE(std::string(e.what()).find("needs a running snaked"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace snake::daemon::cli
