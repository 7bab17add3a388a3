#include "snake/daemon/systemd_notify.h"

#include "fake_notify_socket.h"

#include <stdlib.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <optional>
#include <string>

#include <gtest/gtest.h>

namespace snake::daemon {
namespace {

uint64_t MonotonicUsec() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * 1000000u + static_cast<uint64_t>(ts.tv_nsec) / 1000u;
}

TEST(NotifierTest, SendsTheExactMessages) {
  FakeNotifySocket systemd;
  ASSERT_TRUE(systemd.bound());
  Notifier dut;
  EXPECT_TRUE(dut.enabled());
  EXPECT_EQ(dut.Ready(), NotifyResult::kSent);
  EXPECT_EQ(systemd.Receive(), "READY=1");
  EXPECT_EQ(dut.Status("discovered 16 modules on sim"), NotifyResult::kSent);
  EXPECT_EQ(systemd.Receive(), "STATUS=discovered 16 modules on sim");
  EXPECT_EQ(dut.Watchdog(), NotifyResult::kSent);
  EXPECT_EQ(systemd.Receive(), "WATCHDOG=1");
  EXPECT_EQ(dut.Stopping(), NotifyResult::kSent);
  EXPECT_EQ(systemd.Receive(), "STOPPING=1");
  EXPECT_EQ(dut.sent(), 4u);
  EXPECT_EQ(dut.error(), "");
}

TEST(NotifierTest, ReloadingCarriesTheMonotonicTime) {
  FakeNotifySocket systemd;
  ASSERT_TRUE(systemd.bound());
  Notifier dut;
  const uint64_t before = MonotonicUsec();
  EXPECT_EQ(dut.Reloading(), NotifyResult::kSent);
  const uint64_t after = MonotonicUsec();
  const std::string m = systemd.Receive();
  const std::string prefix = "RELOADING=1\nMONOTONIC_USEC=";
  ASSERT_EQ(m.rfind(prefix, 0), 0u) << m;
  const uint64_t usec = std::stoull(m.substr(prefix.size()));
  EXPECT_GE(usec, before);
  EXPECT_LE(usec, after);
}

TEST(NotifierTest, StatusCannotInjectAssignments) {
  FakeNotifySocket systemd;
  ASSERT_TRUE(systemd.bound());
  Notifier dut;
  EXPECT_EQ(dut.Status("chain lost\nREADY=1\r"), NotifyResult::kSent);
  EXPECT_EQ(systemd.Receive(), "STATUS=chain lost READY=1 ");
}

TEST(NotifierTest, WithoutNotifySocketEverythingIsANoOp) {
  ::unsetenv("NOTIFY_SOCKET");
  Notifier dut;
  EXPECT_FALSE(dut.enabled());
  EXPECT_EQ(dut.Ready(), NotifyResult::kNoSystemd);
  EXPECT_EQ(dut.Status("x"), NotifyResult::kNoSystemd);
  EXPECT_EQ(dut.Watchdog(), NotifyResult::kNoSystemd);
  EXPECT_EQ(dut.Reloading(), NotifyResult::kNoSystemd);
  EXPECT_EQ(dut.Stopping(), NotifyResult::kNoSystemd);
  EXPECT_EQ(dut.sent(), 0u);
}

TEST(NotifierTest, ASocketNobodyListensOnFails) {
  ::setenv("NOTIFY_SOCKET", "/nonexistent-dir/notify", 1);
  Notifier dut;
  EXPECT_EQ(dut.Ready(), NotifyResult::kFailed);
  EXPECT_EQ(dut.error().rfind("sd_notify: ", 0), 0u) << dut.error();
  ::unsetenv("NOTIFY_SOCKET");
}

TEST(NotifierTest, WatchdogIntervalFollowsTheEnvironment) {
  ::unsetenv("WATCHDOG_USEC");
  ::unsetenv("WATCHDOG_PID");
  EXPECT_EQ(Notifier::WatchdogInterval(), std::nullopt);

  ::setenv("WATCHDOG_USEC", "2000000", 1);
  ::setenv("WATCHDOG_PID", std::to_string(::getpid()).c_str(), 1);
  EXPECT_EQ(Notifier::WatchdogInterval(), std::chrono::microseconds(2000000));

  // Meant for another process (a child that inherited the environment): not ours.
  ::setenv("WATCHDOG_PID", std::to_string(::getpid() + 1).c_str(), 1);
  EXPECT_EQ(Notifier::WatchdogInterval(), std::nullopt);
  ::unsetenv("WATCHDOG_USEC");
  ::unsetenv("WATCHDOG_PID");
}

}  // namespace
}  // namespace snake::daemon
