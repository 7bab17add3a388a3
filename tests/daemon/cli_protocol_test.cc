// The CLI socket's wire format: protobuf's JSON mapping of cli.proto, one object per line
// (daemon/CLI.md). Golden strings pin the exact JSON; bad lines come back with a reason.
#include "snake/daemon/cli_protocol.h"

#include <gtest/gtest.h>

#include <string>

namespace snake::daemon {
namespace {

using snaked::v1::ErrorCode;

std::string Line(const google::protobuf::Message& m) { return ToJsonLine(m); }

template <typename M>
M RoundTrip(const M& m) {
  M back;
  std::string error;
  EXPECT_TRUE(ParseJsonLine(ToJsonLine(m), &back, &error)) << error;
  EXPECT_EQ(back.SerializeAsString(), m.SerializeAsString());
  return back;
}

TEST(CliProtocolTest, StatusRequestGolden) {
  Request r;
  r.set_id(7);
  r.set_client("alice@bench");
  r.mutable_status();
  EXPECT_EQ(Line(r), "{\"id\":7,\"client\":\"alice@bench\",\"status\":{}}\n");
  RoundTrip(r);
}

TEST(CliProtocolTest, GaitRequestGoldenInBaseUnits) {
  Request r;
  r.set_id(2);
  r.set_client("alice");
  r.mutable_gait()->set_name("slithering");
  (*r.mutable_gait()->mutable_parameters())["amplitude"] = 0.6;
  EXPECT_EQ(Line(r),
            "{\"id\":2,\"client\":\"alice\",\"gait\":{\"name\":\"slithering\",\"parameters\":{\"amplitude\":0.6}}}\n");
  RoundTrip(r);
}

TEST(CliProtocolTest, SetClearLeaseAndLogExportGolden) {
  Request set;
  set.set_id(3);
  set.mutable_set()->set_parameter("amplitude");
  set.mutable_set()->set_value(0.9);
  set.mutable_set()->set_over_s(2);
  EXPECT_EQ(Line(set), "{\"id\":3,\"set\":{\"parameter\":\"amplitude\",\"value\":0.9,\"overS\":2}}\n");

  Request clear_one;
  clear_one.set_id(4);
  clear_one.mutable_clear_faults()->set_module(0);  // optional: module 0 is present
  EXPECT_EQ(Line(clear_one), "{\"id\":4,\"clearFaults\":{\"module\":0}}\n");
  Request clear_all;
  clear_all.set_id(5);
  clear_all.mutable_clear_faults();
  EXPECT_EQ(Line(clear_all), "{\"id\":5,\"clearFaults\":{}}\n");
  EXPECT_FALSE(RoundTrip(clear_all).clear_faults().has_module());

  Request lease;
  lease.set_id(6);
  lease.mutable_lease()->set_action(snaked::v1::Lease::ACQUIRE);
  EXPECT_EQ(Line(lease), "{\"id\":6,\"lease\":{\"action\":\"ACQUIRE\"}}\n");

  Request log;
  log.set_id(8);
  log.mutable_log_export()->set_table("feedback");
  log.mutable_log_export()->set_since_s(10);
  EXPECT_EQ(Line(log), "{\"id\":8,\"logExport\":{\"table\":\"feedback\",\"sinceS\":10}}\n");
  RoundTrip(log);
}

TEST(CliProtocolTest, StatementAndWatchGolden) {
  Request st;
  st.set_id(9);
  st.mutable_statement()->set_text("gait slithering amplitude = 0.5rad");
  EXPECT_EQ(Line(st), "{\"id\":9,\"statement\":{\"text\":\"gait slithering amplitude = 0.5rad\"}}\n");
  Request w;
  w.set_id(10);
  w.mutable_watch()->set_rate_hz(20);
  w.mutable_watch()->add_fields("gait.amplitude");
  w.mutable_watch()->set_count(3);
  EXPECT_EQ(Line(w), "{\"id\":10,\"watch\":{\"rateHz\":20,\"fields\":[\"gait.amplitude\"],\"count\":3}}\n");
}

TEST(CliProtocolTest, ErrorReplyGoldenOmitsOkFalse) {
  const Reply r = ErrorReply(5, snaked::v1::ERROR_LEASE_HELD,
                             "command lease held by alice (pid 42, uid 1000) since 2026-12-18T09:16:06Z");
  EXPECT_EQ(Line(r),
            "{\"id\":5,\"error\":{\"code\":\"ERROR_LEASE_HELD\",\"message\":\"command lease held by alice (pid 42, "
            "uid 1000) since 2026-12-18T09:16:06Z\"}}\n");
  EXPECT_FALSE(RoundTrip(r).ok());
}

// protobuf's printer escapes '<' and '>' as \u003c and \u003e (valid JSON; any parser reads them back).
TEST(CliProtocolTest, BadMissionReplyCarriesDiagnostics) {
  const Reply r =
      ErrorReply(3, snaked::v1::ERROR_BAD_MISSION, "1 error",
                 "<prompt>:1:6: error: 'wait' needs a number in s, got a plain number\n  wait 5\n       ^\n");
  EXPECT_EQ(Line(r),
            "{\"id\":3,\"error\":{\"code\":\"ERROR_BAD_MISSION\",\"message\":\"1 error\",\"diagnostics\":"
            "\"\\u003cprompt\\u003e:1:6: error: 'wait' needs a number in s, got a plain number\\n  wait 5\\n       "
            "^\\n\"}}\n");
  RoundTrip(r);
}

TEST(CliProtocolTest, StatusReplyGolden) {
  Reply r;
  r.set_id(1);
  r.set_ok(true);
  auto* s = r.mutable_status();
  s->set_state(snaked::v1::STATE_IDLE);
  auto* c = s->add_chains();
  c->set_name("sim");
  c->set_transport("can-inproc");
  c->set_modules(16);
  c->set_expected_modules(16);
  s->set_log_path("snaked-state/log/telemetry.db");
  s->mutable_lease();
  EXPECT_EQ(Line(r),
            "{\"id\":1,\"ok\":true,\"status\":{\"state\":\"STATE_IDLE\",\"chains\":[{\"name\":\"sim\",\"transport\":"
            "\"can-inproc\",\"modules\":16,\"expectedModules\":16}],\"logPath\":\"snaked-state/log/telemetry.db\","
            "\"lease\":{}}}\n");
  RoundTrip(r);
}

TEST(CliProtocolTest, WatchSampleGoldenSeqIsAString) {
  Reply r;
  r.set_id(10);
  r.set_ok(true);
  r.mutable_sample()->set_seq(3);
  r.mutable_sample()->set_time_s(1.5);
  (*r.mutable_sample()->mutable_values())["gait.amplitude"] = 0.6;
  r.mutable_sample()->set_last(true);
  EXPECT_EQ(Line(r),
            "{\"id\":10,\"ok\":true,\"sample\":{\"seq\":\"3\",\"timeS\":1.5,\"values\":{\"gait.amplitude\":0.6},"
            "\"last\":true}}\n");
  RoundTrip(r);
}

TEST(CliProtocolTest, ParsesProtoFieldNamesAndNumbersAsSent) {
  Request r;
  std::string error;
  ASSERT_TRUE(ParseJsonLine("{\"id\": 4, \"log_export\": {\"table\": \"events\", \"until_s\": 5}}\r\n", &r, &error))
      << error;
  EXPECT_EQ(r.id(), 4u);
  EXPECT_EQ(r.log_export().table(), "events");
  EXPECT_TRUE(r.log_export().has_until_s());
  EXPECT_FALSE(r.log_export().has_since_s());
  EXPECT_EQ(CommandName(r), "log export");
}

TEST(CliProtocolTest, MalformedLinesAreRejectedWithAReason) {
  Request r;
  std::string error;
  EXPECT_FALSE(ParseJsonLine("{\"id\": }", &r, &error));
  EXPECT_FALSE(error.empty());
  EXPECT_EQ(error.find('\n'), std::string::npos);

  error.clear();
  EXPECT_FALSE(ParseJsonLine("{\"id\":1,\"frobnicate\":{}}", &r, &error));
  EXPECT_NE(error.find("frobnicate"), std::string::npos) << error;
  EXPECT_EQ(RecoverRequestId("{\"id\":1,\"frobnicate\":{}}"), 1u);
  EXPECT_EQ(RecoverRequestId("{\"id\": }"), 0u);

  error.clear();
  EXPECT_FALSE(ParseJsonLine("{\"id\":\"seven\"}", &r, &error));
  EXPECT_FALSE(error.empty());

  error.clear();
  EXPECT_FALSE(ParseJsonLine("   \n", &r, &error));
  EXPECT_EQ(error, "empty line: expected one JSON object");

  error.clear();
  EXPECT_FALSE(ParseJsonLine("{\"lease\":{\"action\":\"STEAL\"}}", &r, &error));
  EXPECT_FALSE(error.empty());
  EXPECT_EQ(r.command_case(), Request::COMMAND_NOT_SET);  // cleared on failure
}

}  // namespace
}  // namespace snake::daemon
