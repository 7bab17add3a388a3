#pragma once

#include <cstdint>

// Where the drivers get the time from. Real transports use the monotonic clock; a chain
// emulated in-process in simulated time supplies its own, so the same discovery, LSS and cyclic
// code runs against it (vcan_sim::EmulatorTime).
namespace snake::drivers {

class TimeSource {
 public:
  virtual ~TimeSource() = default;
  virtual int64_t NowNs() = 0;
  /// Returns once the time is at least t_ns (sleeping, or advancing simulated time).
  virtual void SleepUntilNs(int64_t t_ns) = 0;
  double NowS() { return static_cast<double>(NowNs()) * 1e-9; }
};

/// CLOCK_MONOTONIC; SleepUntilNs uses clock_nanosleep(TIMER_ABSTIME).
class MonotonicClock final : public TimeSource {
 public:
  int64_t NowNs() override;
  void SleepUntilNs(int64_t t_ns) override;
  static MonotonicClock& Instance();
};

/// Waits until `fd` is readable or CLOCK_MONOTONIC reaches deadline_ns. ppoll, not poll: a
/// 1 kHz cycle's deadline needs better than poll's millisecond timeout.
void WaitFdReadable(int fd, int64_t deadline_ns);

/// A kernel receive stamp (SO_TIMESTAMPNS gives CLOCK_REALTIME) moved onto CLOCK_MONOTONIC.
int64_t RealtimeStampToMonotonicNs(int64_t realtime_sec, int64_t realtime_nsec);

}  // namespace snake::drivers
