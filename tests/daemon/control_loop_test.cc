// The control loop's schedule and statistics in simulated time (exact), its real-time requests
// and arming rule, a short real run, the seqlock its statistics cross threads through, and no
// allocation per cycle.
#include "snake/daemon/control_loop.h"

#include <gtest/gtest.h>

#include <random>
#include <thread>
#include <vector>

#include "snake/testing/limit_malloc.h"

namespace snake::daemon {
namespace {

/// Simulated time: sleeping jumps to the deadline plus a programmed lateness; a cycle costs
/// what the test says.
class FakeTime : public drivers::TimeSource {
 public:
  int64_t NowNs() override { return now_ns_; }
  void SleepUntilNs(int64_t t_ns) override {
    if (t_ns > now_ns_) now_ns_ = t_ns;
    now_ns_ += next_lateness_ns_;
  }
  void Advance(int64_t ns) { now_ns_ += ns; }
  int64_t now_ns_ = 1'000'000'000;
  int64_t next_lateness_ns_ = 0;
};

ControlLoopOptions Options(double rate_hz) {
  ControlLoopOptions o;
  o.rate_hz = rate_hz;
  o.request_realtime = false;
  o.lock_memory = false;
  o.publish_every_cycles = 10;
  return o;
}

TEST(ControlLoopTest, CyclesRunOnAnAbsoluteSchedule) {
  FakeTime time;
  ControlLoop dut(Options(500), time);
  std::vector<int64_t> deadlines;
  const int64_t start = time.now_ns_;
  dut.Run([&](int64_t deadline, uint64_t) {
    deadlines.push_back(deadline);
    time.Advance(300'000);  // 0.3 ms of work in a 2 ms period
    return CycleStatus::kOk;
  }, 100);
  ASSERT_EQ(deadlines.size(), 100u);
  for (std::size_t k = 0; k < deadlines.size(); ++k) EXPECT_EQ(deadlines[k], start + static_cast<int64_t>(k) * 2'000'000);
  const LoopStatistics s = dut.statistics();
  EXPECT_EQ(s.cycles, 100u);
  EXPECT_EQ(s.overruns, 0u);
  EXPECT_EQ(s.period_error_max_ns, 0);
  // The histogram's bins are 2 % wide: the quantile is the bin's upper edge.
  EXPECT_NEAR(static_cast<double>(s.cycle_time_p50_ns), 300'000.0, 0.021 * 300'000.0);
}

TEST(ControlLoopTest, LatenessIsMeasuredAndDoesNotAccumulate) {
  FakeTime time;
  ControlLoop dut(Options(1000), time);
  std::mt19937 rng(7);
  std::uniform_int_distribution<int64_t> late(0, 200'000);  // up to 0.2 ms late
  int64_t worst = 0;
  const int64_t start = time.now_ns_;
  int64_t last_deadline = 0;
  dut.Run([&](int64_t deadline, uint64_t) {
    worst = std::max(worst, time.now_ns_ - deadline);
    last_deadline = deadline;
    time.next_lateness_ns_ = late(rng);
    return CycleStatus::kOk;
  }, 1000);
  // 1000 cycles later the deadline is exactly 999 periods on: lateness never shifts the schedule.
  EXPECT_EQ(last_deadline, start + 999 * 1'000'000);
  const LoopStatistics s = dut.statistics();
  EXPECT_EQ(s.overruns, 0u);
  EXPECT_EQ(s.period_error_max_ns, worst);
  EXPECT_LE(s.period_error_p99_ns, static_cast<int64_t>(200'000 * 1.021));
  EXPECT_GE(s.period_error_p99_ns, 180'000);
}

TEST(ControlLoopTest, AnOverrunIsCountedAndTheLateDeadlinesAreDropped) {
  FakeTime time;
  ControlLoop dut(Options(1000), time);
  std::vector<int64_t> deadlines;
  const int64_t start = time.now_ns_;
  dut.Run([&](int64_t deadline, uint64_t index) {
    deadlines.push_back(deadline);
    time.Advance(index == 5 ? 3'500'000 : 100'000);  // cycle 5 takes 3.5 periods
    return CycleStatus::kOk;
  }, 10);
  const LoopStatistics s = dut.statistics();
  EXPECT_EQ(s.overruns, 1u);
  EXPECT_EQ(s.skipped_cycles, 3u);  // deadlines 6, 7 and 8 had passed when cycle 5 ended
  ASSERT_EQ(deadlines.size(), 10u);
  EXPECT_EQ(deadlines[5], start + 5'000'000);
  EXPECT_EQ(deadlines[6], start + 9'000'000);
  EXPECT_EQ(s.cycle_time_max_ns, 3'500'000);
}

TEST(ControlLoopTest, ACycleCanStopTheLoop) {
  FakeTime time;
  ControlLoop dut(Options(100), time);
  int runs = 0;
  dut.Run([&](int64_t, uint64_t index) {
    ++runs;
    return index == 4 ? CycleStatus::kStop : CycleStatus::kOk;
  }, 100);
  EXPECT_EQ(runs, 5);
  EXPECT_EQ(dut.statistics().cycles, 5u);
}

TEST(ControlLoopTest, TheCycleBookkeepingAllocatesNothing) {
  FakeTime time;
  ControlLoop dut(Options(1000), time);
  const ControlLoop::Cycle cycle = [&](int64_t, uint64_t) {
    time.Advance(50'000);
    return CycleStatus::kOk;
  };
  snake::testing::LimitMalloc guard;
  dut.Run(cycle, 500);
  EXPECT_EQ(guard.allocations(), 0);
}

TEST(ControlLoopTest, BadOptionsAreNamed) {
  FakeTime time;
  auto expect_error = [&](ControlLoopOptions o, const std::string& text) {
    try {
      ControlLoop dut(o, time);
      ADD_FAILURE() << "no error for " << text;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
  };
  ControlLoopOptions o = Options(500);
  o.rate_hz = 5000;
  expect_error(o, "ControlLoopOptions::rate_hz = 5000.000000 is outside [100, 1000] Hz");
  o = Options(500);
  o.realtime_priority = 0;
  expect_error(o, "realtime_priority = 0 is outside [1, 99]");
  o = Options(500);
  o.publish_every_cycles = 0;
  expect_error(o, "publish_every_cycles");
}

TEST(ControlLoopTest, RefusesToArmAboveTheRealtimeRateWithoutSchedFifo) {
  FakeTime time;
  ControlLoopOptions o = Options(1000);
  o.require_realtime_above_hz = 250;
  ControlLoop fast(o, time);
  fast.Start([](int64_t, uint64_t) { return CycleStatus::kStop; });
  fast.Stop();
  std::string why;
  EXPECT_FALSE(fast.MayArm(&why));
  EXPECT_EQ(why, "the control rate 1000 Hz needs SCHED_FIFO above 250 Hz, and the loop got: "
                 "SCHED_OTHER (real time not requested)");
  ControlLoop slow(Options(200), time);
  EXPECT_TRUE(slow.MayArm(&why));
}

TEST(ControlLoopTest, ReportsWhatTheSystemGranted) {
  drivers::MonotonicClock& clock = drivers::MonotonicClock::Instance();
  ControlLoopOptions o = Options(500);
  o.request_realtime = true;
  ControlLoop dut(o, clock);
  const RealtimeStatus r = dut.Start([](int64_t, uint64_t index) {
    return index >= 9 ? CycleStatus::kStop : CycleStatus::kOk;
  });
  while (dut.running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));  // it stops itself
  dut.Stop();
  // Either granted (root, or LimitRTPRIO) or refused with the system's reason: never silent.
  if (r.fifo) {
    EXPECT_EQ(r.scheduler, "SCHED_FIFO priority 80");
  } else {
    EXPECT_NE(r.scheduler.find("SCHED_FIFO refused ("), std::string::npos) << r.scheduler;
  }
  EXPECT_EQ(r.memory, "mlockall: not requested");
  EXPECT_EQ(dut.statistics().cycles, 10u);
}

TEST(ControlLoopTest, RunsOnItsOwnThreadInRealTime) {
  ControlLoop dut(Options(500), drivers::MonotonicClock::Instance());
  std::atomic<uint64_t> seen{0};
  dut.Start([&](int64_t, uint64_t) {
    seen.fetch_add(1, std::memory_order_relaxed);
    return CycleStatus::kOk;
  });
  EXPECT_TRUE(dut.running());
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const LoopStatistics during = dut.statistics();  // read while it runs: never waits on the loop
  dut.Stop();
  EXPECT_FALSE(dut.running());
  EXPECT_GT(seen.load(), 20u);  // about 100 in 200 ms; generous for a loaded machine
  EXPECT_LE(during.cycles, seen.load());
  EXPECT_EQ(dut.statistics().cycles, seen.load());
}

TEST(SeqLockTest, ReadersSeeWholeSnapshotsWhileTheWriterRuns) {
  struct Snapshot {
    uint64_t a = 0, b = 0, c = 0;  // always equal when written
  };
  SeqLock<Snapshot> lock;
  std::atomic<bool> done{false};
  std::atomic<bool> reading{false};
  std::thread writer([&] {
    while (!reading.load()) std::this_thread::yield();  // overlap the two, even on a loaded machine
    for (uint64_t i = 1; i <= 200'000; ++i) lock.Write(Snapshot{i, i, i});
    done.store(true);
  });
  uint64_t last = 0;
  uint64_t reads = 0;
  reading.store(true);
  while (!done.load() || reads == 0) {
    const Snapshot s = lock.Read();
    ASSERT_EQ(s.a, s.b);
    ASSERT_EQ(s.b, s.c);
    ASSERT_GE(s.a, last);  // one writer: values only grow
    last = s.a;
    ++reads;
  }
  writer.join();
  EXPECT_EQ(lock.Read().a, 200'000u);
  EXPECT_GT(reads, 0u);
}

}  // namespace
}  // namespace snake::daemon
