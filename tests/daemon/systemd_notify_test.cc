#include "snake/daemon/systemd_notify.h"

#include <stdlib.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <optional>
#include <string>

#include <gtest/gtest.h>

namespace snake::daemon {
namespace {

// A fake systemd: a Unix datagram socket in a fresh temp directory, named by $NOTIFY_SOCKET.
class FakeNotifySocket {
 public:
  FakeNotifySocket() {
    char tmpl[] = "/tmp/snaked_notify_XXXXXX";
    const char* dir = ::mkdtemp(tmpl);
    if (dir == nullptr) return;  // bound() stays false and the test fails
    dir_ = dir;
    path_ = dir_ + "/notify";
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path_.c_str(), sizeof(a.sun_path) - 1);
    bound_ = ::bind(fd_, reinterpret_cast<const sockaddr*>(&a), sizeof(a)) == 0;
    timeval tv{2, 0};  // a missing message fails the test instead of hanging it
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    ::setenv("NOTIFY_SOCKET", path_.c_str(), 1);
  }
  ~FakeNotifySocket() {
    ::unsetenv("NOTIFY_SOCKET");
    if (fd_ >= 0) ::close(fd_);
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }
  bool bound() const { return bound_; }
  /// The next datagram (empty on timeout).
  std::string Receive() {
    char buf[4096];
    const ssize_t n = ::recvfrom(fd_, buf, sizeof(buf), 0, nullptr, nullptr);
    return n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
  }

 private:
  std::string dir_;
  std::string path_;
  int fd_ = -1;
  bool bound_ = false;
};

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
