#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <thread>

#include "snake/common/stack_thread.h"
#include "snake/daemon/seqlock.h"
#include "snake/drivers/latency_histogram.h"
#include "snake/drivers/time_source.h"

// snaked's control thread: one cycle per period on an absolute schedule (deadline k = start +
// k * period, slept to with clock_nanosleep(TIMER_ABSTIME) through drivers::TimeSource), so
// lateness never accumulates. It asks for SCHED_FIFO and mlockall and reports what it got; it
// keeps overrun counters and histograms of the period error and the cycle time, which other
// threads read through a seqlock without ever making the loop wait.
namespace snake::daemon {

struct ControlLoopOptions {
  double rate_hz = 500.0;  // [100, 1000] (the range)
  bool request_realtime = true;
  int realtime_priority = 80;  // SCHED_FIFO priority, [1, 99]
  bool lock_memory = true;     // mlockall(MCL_CURRENT | MCL_FUTURE)
  /// Above this rate the loop refuses to arm without SCHED_FIFO (MayArm()).
  double require_realtime_above_hz = 250.0;
  /// Statistics are published to readers every this many cycles.
  int publish_every_cycles = 50;
};

/// Throws std::invalid_argument naming the field and its valid range.
void Validate(const ControlLoopOptions& options);

/// What the operating system granted, said plainly (status, telemetry and the log show it).
struct RealtimeStatus {
  bool fifo = false;
  int priority = 0;
  bool memory_locked = false;
  std::string scheduler;  // "SCHED_FIFO priority 80", or why not ("sched_setscheduler: Operation not permitted")
  std::string memory;     // "mlockall: ok" or the error
};

/// What a cycle tells the loop.
enum class CycleStatus : uint8_t { kOk, kStop };

struct LoopStatistics {
  uint64_t cycles = 0;
  uint64_t overruns = 0;        // cycles that ended after the next cycle's deadline
  uint64_t skipped_cycles = 0;  // deadlines dropped after an overrun (the schedule stays absolute)
  int64_t period_error_p50_ns = 0;  // wake-up lateness against the deadline
  int64_t period_error_p99_ns = 0;
  int64_t period_error_max_ns = 0;
  int64_t cycle_time_p50_ns = 0;  // the cycle's own run time
  int64_t cycle_time_p99_ns = 0;
  int64_t cycle_time_max_ns = 0;
};

class ControlLoop {
 public:
  /// `deadline_ns` is the cycle's scheduled time, `index` its number from 0. The cycle must not
  /// allocate, lock, throw or block on I/O (the daemon's cycle: read feedback, estimate, control,
  /// limits, write commands).
  using Cycle = std::function<CycleStatus(int64_t deadline_ns, uint64_t index)>;

  /// @throws std::invalid_argument for bad options.
  ControlLoop(const ControlLoopOptions& options, drivers::TimeSource& time);
  ~ControlLoop();
  ControlLoop(const ControlLoop&) = delete;
  ControlLoop& operator=(const ControlLoop&) = delete;

  /// Starts the control thread, applies the real-time requests to it and returns what it got.
  RealtimeStatus Start(Cycle cycle);
  /// Runs `cycles` cycles on the calling thread (simulated-time tests and tools); the same code
  /// as the thread's. Returns early when the cycle says kStop or Stop() is called.
  void Run(const Cycle& cycle, uint64_t cycles);
  /// Asks the loop to stop after its current cycle and joins the thread.
  void Stop();
  bool running() const { return running_.load(std::memory_order_acquire); }

  /// The latest published statistics (at most publish_every_cycles old). Never blocks the loop.
  LoopStatistics statistics() const { return published_.Read(); }
  const RealtimeStatus& realtime() const { return realtime_; }
  /// False, with the reason, when the rate needs real-time scheduling that was not granted.
  bool MayArm(std::string* why) const;
  int64_t period_ns() const { return period_ns_; }

 private:
  void Publish();
  RealtimeStatus ApplyRealtime();

  ControlLoopOptions options_;
  drivers::TimeSource& time_;
  int64_t period_ns_;
  StackThread thread_;  // the cycle may run the pose filter inline (its Eigen buffers on this stack)
  std::atomic<bool> stop_{false};
  std::atomic<bool> running_{false};
  RealtimeStatus realtime_;
  // Owned by the loop's thread.
  drivers::LatencyHistogram period_error_;
  drivers::LatencyHistogram cycle_time_;
  LoopStatistics counters_;
  SeqLock<LoopStatistics> published_;
};

}  // namespace snake::daemon
