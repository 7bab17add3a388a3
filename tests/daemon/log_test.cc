// snaked's stderr log: journald's priority prefixes, one record per line, and the rate limit on
// repeated messages (digits ignored), with its summary once the window ends.
#include "snake/daemon/log.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace snake::daemon {
namespace {

struct Captured {
  std::vector<std::string> lines;
  std::chrono::steady_clock::time_point now{};
  Logger Make(bool journal) {
    Logger::Options o;
    o.journal = journal;
    o.burst = 3;
    o.window = std::chrono::milliseconds(1000);
    o.sink = [this](std::string_view l) { lines.emplace_back(l); };
    o.clock = [this] { return now; };
    return Logger(o);
  }
};

TEST(LoggerTest, JournaldGetsThePriorityPrefixAndATerminalTheName) {
  Captured c;
  Logger j = c.Make(true);
  j.Error("disk full");
  j.Warning("module 3 hot");
  j.Notice("armed");
  j.Info("cli: connected");
  ASSERT_EQ(c.lines.size(), 4u);
  EXPECT_EQ(c.lines[0], "<3>error: disk full\n");
  EXPECT_EQ(c.lines[1], "<4>warning: module 3 hot\n");
  EXPECT_EQ(c.lines[2], "<5>armed\n");
  EXPECT_EQ(c.lines[3], "<6>cli: connected\n");
  Logger t = c.Make(false);
  t.Warning("two\nlines");
  EXPECT_EQ(c.lines.back(), "snaked: warning: two lines\n");  // one record, one line
}

TEST(LoggerTest, RepeatedMessagesAreCountedAndSummarised) {
  Captured c;
  Logger log = c.Make(false);
  for (int i = 0; i < 10; ++i) log.Warning("module " + std::to_string(i) + " lost");
  log.Notice("something else");
  // The burst of 3, then counted; another message is not affected.
  ASSERT_EQ(c.lines.size(), 4u);
  EXPECT_EQ(c.lines[2], "snaked: warning: module 2 lost\n");
  EXPECT_EQ(c.lines[3], "snaked: something else\n");
  EXPECT_EQ(log.suppressed(), 7u);
  c.now += std::chrono::milliseconds(1001);
  log.Info("later");  // the window ended: the summary first, naming the last one suppressed
  ASSERT_EQ(c.lines.size(), 6u);
  EXPECT_EQ(c.lines[4], "snaked: warning: module 9 lost (7 similar messages suppressed)\n");
  EXPECT_EQ(c.lines[5], "snaked: later\n");
  log.Warning("module 1 lost");  // a new window
  EXPECT_EQ(c.lines.back(), "snaked: warning: module 1 lost\n");
}

}  // namespace
}  // namespace snake::daemon
