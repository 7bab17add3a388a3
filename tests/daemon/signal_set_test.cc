#include "snake/daemon/signal_set.h"

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <optional>

#include <gtest/gtest.h>

namespace snake::daemon {
namespace {

using std::chrono::milliseconds;

// The test binary is single-threaded, so raise() targets the one thread that blocks the signals.
TEST(SignalSetTest, EachSignalBecomesAnEvent) {
  SignalSet dut;
  EXPECT_GE(dut.fd(), 0);
  EXPECT_EQ(dut.Poll(), std::nullopt);
  const struct {
    int signal;
    SignalAction action;
  } cases[] = {{SIGTERM, SignalAction::kStop},
               {SIGINT, SignalAction::kStop},
               {SIGHUP, SignalAction::kReload},
               {SIGUSR1, SignalAction::kEStop}, {SIGUSR2, SignalAction::kReport}};
  for (const auto& c : cases) {
    ASSERT_EQ(::raise(c.signal), 0);
    const auto e = dut.Wait(milliseconds(1000));
    ASSERT_TRUE(e.has_value()) << c.signal;
    EXPECT_EQ(e->signal, c.signal);
    EXPECT_EQ(e->action, c.action);
    EXPECT_EQ(e->sender_pid, ::getpid());
    EXPECT_EQ(dut.Poll(), std::nullopt);
  }
}

TEST(SignalSetTest, WaitTimesOutWithoutASignal) {
  SignalSet dut;
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(dut.Wait(milliseconds(20)), std::nullopt);
  EXPECT_GE(std::chrono::steady_clock::now() - start, milliseconds(15));
}

TEST(SignalSetTest, PendingSignalsAreReadInOrderOfSignalNumber) {
  SignalSet dut;
  ASSERT_EQ(::raise(SIGTERM), 0);
  ASSERT_EQ(::raise(SIGHUP), 0);
  // Standard signals pending together are delivered lowest number first (SIGHUP = 1).
  const auto first = dut.Poll();
  const auto second = dut.Poll();
  ASSERT_TRUE(first && second);
  EXPECT_EQ(first->signal, SIGHUP);
  EXPECT_EQ(second->signal, SIGTERM);
  EXPECT_EQ(dut.Poll(), std::nullopt);
}

TEST(SignalSetTest, DestructionRestoresTheMask) {
  sigset_t before;
  ASSERT_EQ(pthread_sigmask(SIG_SETMASK, nullptr, &before), 0);
  ASSERT_EQ(sigismember(&before, SIGHUP), 0);
  {
    SignalSet dut;
    sigset_t during;
    ASSERT_EQ(pthread_sigmask(SIG_SETMASK, nullptr, &during), 0);
    EXPECT_EQ(sigismember(&during, SIGHUP), 1);
    EXPECT_EQ(sigismember(&during, SIGTERM), 1);
  }
  sigset_t after;
  ASSERT_EQ(pthread_sigmask(SIG_SETMASK, nullptr, &after), 0);
  EXPECT_EQ(sigismember(&after, SIGHUP), 0);
  EXPECT_EQ(sigismember(&after, SIGTERM), 0);
}

TEST(SignalSetTest, ActionNames) {
  EXPECT_EQ(ToString(SignalAction::kStop), "stop");
  EXPECT_EQ(ToString(SignalAction::kReload), "reload");
  EXPECT_EQ(ToString(SignalAction::kReport), "report");
  EXPECT_EQ(ToString(SignalAction::kEStop), "estop");
}

}  // namespace
}  // namespace snake::daemon
