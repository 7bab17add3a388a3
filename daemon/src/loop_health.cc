#include "snake/daemon/loop_health.h"

#include <stdexcept>
#include <utility>

namespace snake::daemon {
namespace {

std::string Ms(int64_t ns) { return std::to_string(ns / 1000000) + " ms"; }

}  // namespace

int LoopHealth::Register(std::string name, int64_t max_silence_ns) {
  if (count_ >= kMaxLoops) throw std::length_error("LoopHealth: more than " + std::to_string(kMaxLoops) + " loops");
  if (max_silence_ns <= 0) throw std::invalid_argument("LoopHealth: " + name + ": max_silence_ns must be > 0");
  Loop& l = loops_[static_cast<size_t>(count_)];
  l.name = std::move(name);
  l.max_silence_ns = max_silence_ns;
  return count_++;
}

void LoopHealth::RtBeat(int id, int64_t now_ns, bool healthy) noexcept {
  if (id < 0 || id >= count_) return;
  Loop& l = loops_[static_cast<size_t>(id)];
  l.healthy.store(healthy, std::memory_order_relaxed);
  l.last_beat_ns.store(now_ns, std::memory_order_relaxed);
}

LoopHealth::Verdict LoopHealth::Check(int64_t now_ns) const {
  if (count_ == 0) return {false, "no loops registered"};
  for (int i = 0; i < count_; ++i) {
    const Loop& l = loops_[static_cast<size_t>(i)];
    const int64_t last = l.last_beat_ns.load(std::memory_order_relaxed);
    if (last < 0) return {false, l.name + ": has not run yet"};
    if (now_ns - last > l.max_silence_ns) {
      return {false, l.name + ": silent for " + Ms(now_ns - last) + " (at most " + Ms(l.max_silence_ns) + ")"};
    }
    if (!l.healthy.load(std::memory_order_relaxed)) return {false, l.name + ": reports a fault"};
  }
  return {true, ""};
}

LoopHealth::Verdict WatchdogGate::Tick(int64_t now_ns) {
  LoopHealth::Verdict v = health_->Check(now_ns);
  if (v.healthy) {
    if (notifier_->Watchdog() == NotifyResult::kSent) ++pings_;
  } else {
    ++withheld_;
    if (was_healthy_) notifier_->Status("watchdog withheld: " + v.reason);
  }
  was_healthy_ = v.healthy;
  return v;
}

}  // namespace snake::daemon
