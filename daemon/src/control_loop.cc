#include "snake/daemon/control_loop.h"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace snake::daemon {

void Validate(const ControlLoopOptions& o) {
  auto fail = [](const std::string& what) { throw std::invalid_argument("ControlLoopOptions::" + what); };
  if (!(o.rate_hz >= 100.0 && o.rate_hz <= 1000.0))
    fail("rate_hz = " + std::to_string(o.rate_hz) + " is outside [100, 1000] Hz");
  if (o.realtime_priority < 1 || o.realtime_priority > 99)
    fail("realtime_priority = " + std::to_string(o.realtime_priority) + " is outside [1, 99]");
  if (!(o.require_realtime_above_hz > 0.0))
    fail("require_realtime_above_hz = " + std::to_string(o.require_realtime_above_hz) + " must be > 0");
  if (o.publish_every_cycles < 1)
    fail("publish_every_cycles = " + std::to_string(o.publish_every_cycles) + " must be >= 1");
}

ControlLoop::ControlLoop(const ControlLoopOptions& options, drivers::TimeSource& time)
    : options_(options), time_(time), period_ns_(0) {
  Validate(options_);
  period_ns_ = static_cast<int64_t>(std::llround(1e9 / options_.rate_hz));
  realtime_.scheduler = "not started";
  realtime_.memory = "not started";
}

ControlLoop::~ControlLoop() { Stop(); }

RealtimeStatus ControlLoop::ApplyRealtime() {
  RealtimeStatus r;
  if (options_.lock_memory) {
    if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) {
      r.memory_locked = true;
      r.memory = "mlockall: ok";
    } else {
      r.memory = std::string("mlockall: ") + std::strerror(errno);
    }
  } else {
    r.memory = "mlockall: not requested";
  }
  if (options_.request_realtime) {
    sched_param param{};
    param.sched_priority = options_.realtime_priority;
    const int err = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
    if (err == 0) {
      r.fifo = true;
      r.priority = options_.realtime_priority;
      r.scheduler = "SCHED_FIFO priority " + std::to_string(options_.realtime_priority);
    } else {
      r.scheduler = std::string("SCHED_FIFO refused (") + std::strerror(err) + "): running SCHED_OTHER";
    }
  } else {
    r.scheduler = "SCHED_OTHER (real time not requested)";
  }
  return r;
}

bool ControlLoop::MayArm(std::string* why) const {
  if (options_.rate_hz > options_.require_realtime_above_hz && !realtime_.fifo) {
    if (why != nullptr)
      *why = "the control rate " + std::to_string(static_cast<int>(options_.rate_hz)) +
             " Hz needs SCHED_FIFO above " + std::to_string(static_cast<int>(options_.require_realtime_above_hz)) +
             " Hz, and the loop got: " + realtime_.scheduler;
    return false;
  }
  return true;
}

void ControlLoop::Publish() {
  LoopStatistics s = counters_;
  s.period_error_p50_ns = period_error_.QuantileNs(0.5);
  s.period_error_p99_ns = period_error_.QuantileNs(0.99);
  s.period_error_max_ns = period_error_.max_ns();
  s.cycle_time_p50_ns = cycle_time_.QuantileNs(0.5);
  s.cycle_time_p99_ns = cycle_time_.QuantileNs(0.99);
  s.cycle_time_max_ns = cycle_time_.max_ns();
  published_.Write(s);
}

void ControlLoop::Run(const Cycle& cycle, uint64_t cycles) {
  int64_t start_ns = time_.NowNs();
  uint64_t k = 0;  // deadline number: deadline = start + k * period
  for (uint64_t done = 0; done < cycles && !stop_.load(std::memory_order_relaxed); ++done) {
    const int64_t deadline = start_ns + static_cast<int64_t>(k) * period_ns_;
    time_.SleepUntilNs(deadline);
    const int64_t woke = time_.NowNs();
    period_error_.Record(woke > deadline ? woke - deadline : 0);
    const CycleStatus status = cycle(deadline, counters_.cycles);
    const int64_t finished = time_.NowNs();
    cycle_time_.Record(finished - woke);
    ++counters_.cycles;
    ++k;
    // An overrun: the cycle ended after the next deadline. Keep the absolute schedule and drop
    // the deadlines already past, rather than running late cycles back to back.
    const int64_t next = start_ns + static_cast<int64_t>(k) * period_ns_;
    if (finished > next) {
      ++counters_.overruns;
      const auto behind = static_cast<uint64_t>((finished - next) / period_ns_) + 1;
      counters_.skipped_cycles += behind;
      k += behind;
    }
    if (counters_.cycles % static_cast<uint64_t>(options_.publish_every_cycles) == 0) Publish();
    if (status == CycleStatus::kStop) break;
  }
  Publish();
}

RealtimeStatus ControlLoop::Start(Cycle cycle) {
  if (thread_.joinable()) throw std::logic_error("ControlLoop::Start: the loop is already running");
  stop_.store(false);
  std::atomic<bool> applied{false};
  thread_ = StackThread(StackThread::kEstimatorStackBytes, [this, cycle = std::move(cycle), &applied] {
    realtime_ = ApplyRealtime();
    running_.store(true, std::memory_order_release);
    applied.store(true, std::memory_order_release);
    Run(cycle, UINT64_MAX);
    running_.store(false, std::memory_order_release);
  });
  while (!applied.load(std::memory_order_acquire)) std::this_thread::yield();
  return realtime_;
}

void ControlLoop::Stop() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
}

}  // namespace snake::daemon
