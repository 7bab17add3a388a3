// The command lease on its own: one commanding connection, the refusal text, safety and reads
// always allowed, release on disconnect, and which requests and statements need it.
#include "snake/daemon/lease.h"

#include <gtest/gtest.h>

#include <chrono>

namespace snake::daemon {
namespace {

using std::chrono::system_clock;

// 2026-12-18T09:16:06Z
const system_clock::time_point kT0 = system_clock::time_point(std::chrono::seconds(1797585366));

ClientInfo Client(uint64_t id, const std::string& name, pid_t pid, uid_t uid) {
  ClientInfo c;
  c.connection_id = id;
  c.name = name;
  c.pid = pid;
  c.uid = uid;
  return c;
}

TEST(LeaseTest, FormatUtc) {
  EXPECT_EQ(FormatUtc(system_clock::time_point{}), "1970-01-01T00:00:00Z");
  EXPECT_EQ(FormatUtc(kT0), "2026-12-18T09:16:06Z");
}

TEST(LeaseTest, FirstMotionTakesTheLeaseAndOthersAreRefusedWithTheHolder) {
  LeaseManager dut([] { return kT0; });
  const auto alice = Client(1, "alice@bench", 42, 1000);
  const auto bob = Client(2, "bob@lab", 43, 1001);
  auto d = dut.Authorize(CommandClass::kMotion, alice);
  EXPECT_TRUE(d.allowed);
  EXPECT_TRUE(d.acquired);
  d = dut.Authorize(CommandClass::kMotion, alice);
  EXPECT_TRUE(d.allowed);
  EXPECT_FALSE(d.acquired);
  d = dut.Authorize(CommandClass::kMotion, bob);
  EXPECT_FALSE(d.allowed);
  EXPECT_EQ(d.reason, "command lease held by alice@bench (pid 42, uid 1000) since 2026-12-18T09:16:06Z");
  ASSERT_TRUE(dut.holder());
  EXPECT_EQ(dut.holder()->connection_id, 1u);
}

TEST(LeaseTest, SafetyReadsAndLeaseQueriesAreAlwaysAllowed) {
  LeaseManager dut([] { return kT0; });
  ASSERT_TRUE(dut.Acquire(Client(1, "alice", 42, 0)).allowed);
  const auto bob = Client(2, "bob", 43, 0);
  for (auto c : {CommandClass::kSafety, CommandClass::kRead, CommandClass::kLease}) {
    const auto d = dut.Authorize(c, bob);
    EXPECT_TRUE(d.allowed);
    EXPECT_FALSE(d.acquired);
  }
  EXPECT_EQ(dut.holder()->name, "alice");
}

TEST(LeaseTest, ReleaseOnlyByTheHolderAndDisconnectFreesIt) {
  LeaseManager dut([] { return kT0; });
  const auto alice = Client(1, "alice", 42, 0);
  const auto bob = Client(2, "bob", 43, 0);
  ASSERT_TRUE(dut.Acquire(alice).acquired);
  EXPECT_FALSE(dut.Release(bob.connection_id));
  EXPECT_FALSE(dut.Disconnected(bob.connection_id));
  EXPECT_FALSE(dut.Acquire(bob).allowed);
  EXPECT_TRUE(dut.Disconnected(alice.connection_id));
  EXPECT_FALSE(dut.holder());
  EXPECT_TRUE(dut.Acquire(bob).acquired);
  EXPECT_TRUE(dut.Release(bob.connection_id));
  EXPECT_FALSE(dut.Release(bob.connection_id));
}

TEST(LeaseTest, InfoFromEachSide) {
  LeaseManager dut([] { return kT0; });
  EXPECT_FALSE(dut.Info(1).held());
  ASSERT_TRUE(dut.Acquire(Client(1, "alice", 42, 1000)).acquired);
  const auto mine = dut.Info(1);
  EXPECT_TRUE(mine.held());
  EXPECT_TRUE(mine.yours());
  EXPECT_EQ(mine.holder(), "alice");
  EXPECT_EQ(mine.pid(), 42);
  EXPECT_EQ(mine.uid(), 1000u);
  EXPECT_EQ(mine.since(), "2026-12-18T09:16:06Z");
  EXPECT_FALSE(dut.Info(2).yours());
}

TEST(LeaseTest, ClassifiesEveryCommand) {
  snaked::v1::Request r;
  EXPECT_EQ(Classify(r), CommandClass::kNone);
  r.mutable_status();
  EXPECT_EQ(Classify(r), CommandClass::kRead);
  r.mutable_modules();
  EXPECT_EQ(Classify(r), CommandClass::kRead);
  r.mutable_chain();
  EXPECT_EQ(Classify(r), CommandClass::kRead);
  r.mutable_watch();
  EXPECT_EQ(Classify(r), CommandClass::kRead);
  r.mutable_log_export();
  EXPECT_EQ(Classify(r), CommandClass::kRead);
  r.mutable_gait();
  EXPECT_EQ(Classify(r), CommandClass::kMotion);
  r.mutable_set();
  EXPECT_EQ(Classify(r), CommandClass::kMotion);
  r.mutable_run();
  EXPECT_EQ(Classify(r), CommandClass::kMotion);
  r.mutable_clear_faults();
  EXPECT_EQ(Classify(r), CommandClass::kMotion);
  r.mutable_stop();
  EXPECT_EQ(Classify(r), CommandClass::kSafety);
  r.mutable_estop();
  EXPECT_EQ(Classify(r), CommandClass::kSafety);
  r.mutable_abort();
  EXPECT_EQ(Classify(r), CommandClass::kSafety);
  r.mutable_lease();
  EXPECT_EQ(Classify(r), CommandClass::kLease);
  r.mutable_statement()->set_text("log chain.count");
  EXPECT_EQ(Classify(r), CommandClass::kRead);
  r.mutable_statement()->set_text("gait slithering amplitude = 0.5rad");
  EXPECT_EQ(Classify(r), CommandClass::kMotion);
}

TEST(LeaseTest, StatementsThatMove) {
  EXPECT_TRUE(StatementMoves("gait slithering amplitude = 0.5rad"));
  EXPECT_TRUE(StatementMoves("set amplitude = 0.9rad over 2s"));
  EXPECT_TRUE(StatementMoves("compliance on amplitude = 0.1rad"));
  EXPECT_TRUE(StatementMoves("if chain.count == 16 { hold }"));
  EXPECT_TRUE(StatementMoves("release"));
  EXPECT_TRUE(StatementMoves("repeat 2 { mark \"x\" }; lifetime 100ms"));
  EXPECT_FALSE(StatementMoves("stop"));
  EXPECT_FALSE(StatementMoves("log chain.count"));
  EXPECT_FALSE(StatementMoves("log \"gait set hold\""));  // words in a string are not keywords
  EXPECT_FALSE(StatementMoves("// gait slithering"));
  EXPECT_FALSE(StatementMoves("let x = 2; mark \"m\""));
  EXPECT_FALSE(StatementMoves(""));
  EXPECT_FALSE(StatementMoves("@@@ $$$"));  // bad characters are the compiler's to report
}

}  // namespace
}  // namespace snake::daemon
