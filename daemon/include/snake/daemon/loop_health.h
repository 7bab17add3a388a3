#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <string>

#include "snake/daemon/systemd_notify.h"

// "WATCHDOG=1 only while the control and I/O loops are healthy": each loop beats every
// iteration, and the supervision thread pings systemd only when every loop beat recently and
// said it was fine. A loop that stalls, or reports itself unhealthy, stops the pings, and
// systemd's WatchdogSec= restarts the daemon.
namespace snake::daemon {

class LoopHealth {
 public:
  static constexpr int kMaxLoops = 8;

  /// Setup, before the loops start: a loop named `name` ("control", "io:body") that must beat
  /// at least every max_silence_ns. Returns its id. @throws std::length_error beyond kMaxLoops,
  /// std::invalid_argument for max_silence_ns <= 0.
  int Register(std::string name, int64_t max_silence_ns);

  /// The loop's heartbeat at now_ns (CLOCK_MONOTONIC), healthy or not (an overrun, a bus off).
  /// Real-time safe: two relaxed atomic stores, no allocation, no lock, no throw.
  void RtBeat(int id, int64_t now_ns, bool healthy = true) noexcept;

  struct Verdict {
    bool healthy = false;
    std::string reason;  // empty when healthy: "control: silent for 120 ms (at most 20 ms)"
  };
  /// Every registered loop beat within its allowance and its last beat was healthy (any
  /// thread). No loops registered: not healthy.
  Verdict Check(int64_t now_ns) const;

  int size() const { return count_; }

 private:
  struct Loop {
    std::string name;
    int64_t max_silence_ns = 0;
    std::atomic<int64_t> last_beat_ns{-1};  // -1: never
    std::atomic<bool> healthy{false};
  };
  std::array<Loop, kMaxLoops> loops_;
  int count_ = 0;
};

/// Sends WATCHDOG=1 when the loops are healthy; otherwise withholds it and, once per episode,
/// says why in STATUS= ("watchdog withheld: ..."). Call at half of
/// Notifier::WatchdogInterval() from the supervision thread.
class WatchdogGate {
 public:
  /// Borrows both; they must outlive the gate.
  WatchdogGate(Notifier* notifier, const LoopHealth* health) : notifier_(notifier), health_(health) {}
  /// Returns the verdict it acted on.
  LoopHealth::Verdict Tick(int64_t now_ns);
  uint64_t pings() const { return pings_; }
  uint64_t withheld() const { return withheld_; }

 private:
  Notifier* notifier_;
  const LoopHealth* health_;
  bool was_healthy_ = true;
  uint64_t pings_ = 0;
  uint64_t withheld_ = 0;
};

}  // namespace snake::daemon
