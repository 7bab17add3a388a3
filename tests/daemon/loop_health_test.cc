#include "snake/daemon/loop_health.h"

#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "fake_notify_socket.h"
#include "snake/daemon/systemd_notify.h"

namespace snake::daemon {
namespace {

constexpr int64_t kMs = 1000000;

TEST(LoopHealthTest, HealthyOnlyWhileEveryLoopBeatsInTime) {
  LoopHealth dut;
  EXPECT_FALSE(dut.Check(0).healthy);
  EXPECT_EQ(dut.Check(0).reason, "no loops registered");
  const int control = dut.Register("control", 20 * kMs);
  const int io = dut.Register("io:body", 100 * kMs);
  EXPECT_EQ(dut.size(), 2);
  EXPECT_EQ(dut.Check(0).reason, "control: has not run yet");

  dut.RtBeat(control, 1000 * kMs);
  dut.RtBeat(io, 1000 * kMs);
  EXPECT_TRUE(dut.Check(1010 * kMs).healthy);
  EXPECT_EQ(dut.Check(1010 * kMs).reason, "");
  // Exactly at the allowance is still fine; 1 ns beyond is not.
  EXPECT_TRUE(dut.Check(1020 * kMs).healthy);
  const auto late = dut.Check(1020 * kMs + 1);
  EXPECT_FALSE(late.healthy);
  EXPECT_EQ(late.reason, "control: silent for 20 ms (at most 20 ms)");

  dut.RtBeat(control, 1100 * kMs);
  EXPECT_EQ(dut.Check(1120 * kMs).reason, "io:body: silent for 120 ms (at most 100 ms)");
  dut.RtBeat(io, 1120 * kMs);
  EXPECT_TRUE(dut.Check(1120 * kMs).healthy);
}

TEST(LoopHealthTest, ALoopMayReportItselfUnhealthy) {
  LoopHealth dut;
  const int control = dut.Register("control", 20 * kMs);
  dut.RtBeat(control, 0, /*healthy=*/false);
  EXPECT_EQ(dut.Check(1 * kMs).reason, "control: reports a fault");
  dut.RtBeat(control, 2 * kMs);
  EXPECT_TRUE(dut.Check(3 * kMs).healthy);
}

TEST(LoopHealthTest, RegistrationLimits) {
  LoopHealth dut;
  EXPECT_THROW(dut.Register("x", 0), std::invalid_argument);
  for (int i = 0; i < LoopHealth::kMaxLoops; ++i) dut.Register("loop" + std::to_string(i), kMs);
  EXPECT_THROW(dut.Register("one too many", kMs), std::length_error);
  dut.RtBeat(-1, 0);  // ignored, no crash
  dut.RtBeat(LoopHealth::kMaxLoops, 0);
}

TEST(WatchdogGateTest, PingsOnlyWhileHealthyAndSaysWhyOnce) {
  FakeNotifySocket systemd;
  ASSERT_TRUE(systemd.bound());
  Notifier notifier;
  LoopHealth health;
  const int control = health.Register("control", 20 * kMs);
  WatchdogGate dut(&notifier, &health);

  health.RtBeat(control, 0);
  EXPECT_TRUE(dut.Tick(10 * kMs).healthy);
  EXPECT_EQ(systemd.Receive(), "WATCHDOG=1");

  // The control loop stalls: no ping, one STATUS line for the episode.
  EXPECT_FALSE(dut.Tick(50 * kMs).healthy);
  EXPECT_EQ(systemd.Receive(), "STATUS=watchdog withheld: control: silent for 50 ms (at most 20 ms)");
  EXPECT_FALSE(dut.Tick(60 * kMs).healthy);
  EXPECT_EQ(systemd.TryReceive(), "");

  // It recovers: the pings resume.
  health.RtBeat(control, 65 * kMs);
  EXPECT_TRUE(dut.Tick(70 * kMs).healthy);
  EXPECT_EQ(systemd.Receive(), "WATCHDOG=1");
  EXPECT_EQ(dut.pings(), 2u);
  EXPECT_EQ(dut.withheld(), 2u);
}

}  // namespace
}  // namespace snake::daemon
