// The sqlite3 telemetry log: sustained rows per second (WAL, batched), and a 1 kHz x 32-module
// run in wall time, reporting rows written, rows dropped and the control thread's push cost.
// Each case runs 3 repetitions and reports aggregates (read the _median rows).
#include <benchmark/benchmark.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>

#include "snake/daemon/telemetry_log.h"

namespace {

using snake::daemon::CommandSample;
using snake::daemon::FeedbackSample;
using snake::daemon::TelemetryLog;
using snake::daemon::TelemetryLogOptions;

class TempDb {
 public:
  TempDb() {
    path_ =
        (std::filesystem::temp_directory_path() / ("snake_tlog_bench_" + std::to_string(::getpid()) + ".db")).string();
    Remove();
  }
  ~TempDb() { Remove(); }
  const std::string& path() const { return path_; }

 private:
  void Remove() {
    for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path_ + suffix).c_str());
  }
  std::string path_;
};

FeedbackSample Feedback(double t_s, int module) {
  FeedbackSample f;
  f.time_s = t_s;
  f.module = module;
  f.position_rad = 0.1 * module;
  f.velocity_rad_s = 0.01 * t_s;
  f.torque_Nm = 1.5;
  f.current_A = 0.8;
  f.temperature_degC = 35.0;
  return f;
}

// As fast as the writer takes them: the producer retries a refused push, so nothing is dropped
// and the time is the writer's. Rows per second = items_per_second.
void BM_TelemetrySustainedFeedbackRows(benchmark::State& state) {
  const auto rows = static_cast<std::uint64_t>(state.range(0));
  TempDb tmp;
  TelemetryLogOptions o;
  o.path = tmp.path();
  TelemetryLog log(o);
  double t_s = 0.0;
  for (auto _ : state) {
    for (std::uint64_t i = 0; i < rows; ++i) {
      const FeedbackSample f = Feedback(t_s, static_cast<int>(i % 32));
      while (!log.Push(f)) std::this_thread::yield();
      if (i % 32 == 31) t_s += 0.001;
    }
    log.Flush();
  }
  const auto s = log.stats();
  state.SetItemsProcessed(static_cast<std::int64_t>(s.feedback.rows_written));
  state.counters["batches"] = static_cast<double>(s.batches);
  state.counters["max_batch_ms"] = s.max_batch_latency_s * 1e3;
  state.counters["refused_pushes"] = static_cast<double>(s.feedback.dropped);  // retried, so not lost
}
BENCHMARK(BM_TelemetrySustainedFeedbackRows)
    ->Arg(100000)
    ->Iterations(2)
    ->Repetitions(3)
    ->ReportAggregatesOnly(true)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

// The control loop at 1 kHz for 2 s of wall time with 32 modules: 32 feedback rows per cycle
// (arg 0), or 32 feedback and 32 command rows (arg 1), with the default options (rings of
// 65536 rows, 2 s of feedback); arg 2 is arg 0 with a feedback ring of 1024 rows (32 ms), to
// show the drop accounting when a batch takes longer than the ring lasts. Reports what
// was written and dropped and the worst time one cycle spent pushing.
void BM_Telemetry1kHz32Modules(benchmark::State& state) {
  const bool with_commands = state.range(0) == 1;
  const bool small_ring = state.range(0) == 2;
  constexpr int kModules = 32;
  constexpr int kCycles = 2000;
  std::uint64_t written = 0, dropped = 0, high_water = 0;
  double max_push_us = 0.0, max_batch_ms = 0.0, late_cycles = 0.0;
  for (auto _ : state) {
    TempDb tmp;
    TelemetryLogOptions o;
    o.path = tmp.path();
    if (small_ring) o.feedback_queue_capacity = 1024;
    TelemetryLog log(o);
    timespec next{};
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (int cycle = 0; cycle < kCycles; ++cycle) {
      next.tv_nsec += 1000000;
      if (next.tv_nsec >= 1000000000) {
        next.tv_nsec -= 1000000000;
        ++next.tv_sec;
      }
      const double t_s = cycle * 0.001;
      const auto t0 = std::chrono::steady_clock::now();
      for (int m = 0; m < kModules; ++m) {
        benchmark::DoNotOptimize(log.Push(Feedback(t_s, m)));
        if (with_commands) {
          CommandSample c;
          c.time_s = t_s;
          c.module = m;
          c.position_rad = 0.2;
          benchmark::DoNotOptimize(log.Push(c));
        }
      }
      max_push_us = std::max(max_push_us,
                             std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
      timespec now{};
      clock_gettime(CLOCK_MONOTONIC, &now);
      if (now.tv_sec > next.tv_sec || (now.tv_sec == next.tv_sec && now.tv_nsec > next.tv_nsec)) late_cycles += 1.0;
      clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    }
    log.Close();
    const auto s = log.stats();
    written = s.feedback.rows_written + s.commands.rows_written;
    dropped = s.feedback.dropped + s.commands.dropped;
    high_water = std::max(s.feedback.queue_high_water, s.commands.queue_high_water);
    max_batch_ms = s.max_batch_latency_s * 1e3;
  }
  state.counters["rows_written"] = static_cast<double>(written);
  state.counters["rows_dropped"] = static_cast<double>(dropped);
  state.counters["queue_high_water"] = static_cast<double>(high_water);
  state.counters["max_push_us_per_cycle"] = max_push_us;
  state.counters["max_batch_ms"] = max_batch_ms;
  state.counters["late_cycles"] = late_cycles;
}
BENCHMARK(BM_Telemetry1kHz32Modules)
    ->Arg(0)
    ->Arg(1)
    ->Arg(2)
    ->Iterations(1)
    ->Repetitions(3)
    ->ReportAggregatesOnly(true)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
