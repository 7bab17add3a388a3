// The mission language: parse and check a 1,000-line mission (the issue asks for < 10 ms), and
// the interpreter's tick overhead (waiting, polling a condition, and per instruction).
#include <benchmark/benchmark.h>

#include <string>

#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/interpreter.h"
#include "snake/scripting/parser.h"

namespace {

using namespace snake::scripting;

/// A realistic 1,000-line mission: procedures, loops, waits, gaits, telemetry and handlers.
std::string ThousandLineMission() {
  std::string m = "mission \"bench\" timeout 30min\n";
  m += "require chain.count == 16, \"16 modules\"\nrequire module[*].temperature < 60degC, \"cool\"\n";
  m += "on abort {\n  stop\n  log \"aborted\", event.reason\n}\n";
  m += "on fault over_temperature {\n  set temporal_frequency = 0.2Hz over 1s\n  resume\n}\n";
  int lines = 10;
  int proc = 0;
  while (lines < 1000) {
    const std::string p = "step" + std::to_string(proc);
    m += "proc " + p + "(amplitude: rad, seconds: s, n) {\n";
    m += "  gait slithering amplitude = amplitude, temporal_frequency = 0.5Hz\n";
    m += "  let k = 0\n";
    m += "  repeat n {\n";
    m += "    set amplitude = amplitude + 0.01rad * k over 200ms\n";
    m += "    wait until gait.amplitude >= amplitude timeout seconds else {\n";
    m += "      log \"slow ramp\", k, mission.elapsed\n";
    m += "    }\n";
    m += "    k = k + 1\n";
    m += "  }\n";
    m += "  if estimate.roll > 0.5rad or module[3].temperature > 50degC {\n";
    m += "    compliance on amplitude = 0.1rad\n";
    m += "  } else {\n";
    m += "    compliance off\n";
    m += "  }\n";
    m += "}\n";
    m += p + "(0.4rad + 0.001rad * " + std::to_string(proc) + ", 2s, 3)\n";
    m += "mark \"" + p + " done\"\n";
    lines += 18;
    ++proc;
  }
  return m;
}

void BM_ParseAndCheckThousandLines(benchmark::State& state) {
  const SourceFile file{"bench.mission", ThousandLineMission()};
  const Schema schema = snake::daemon::MissionSchema();
  for (auto _ : state) {
    auto r = Compile(file, schema);
    if (!r.program) state.SkipWithError("the benchmark mission does not compile");
    benchmark::DoNotOptimize(r.program);
  }
  state.counters["lines"] = 1000;
}
BENCHMARK(BM_ParseAndCheckThousandLines)->Unit(benchmark::kMillisecond);

void BM_ParseOnlyThousandLines(benchmark::State& state) {
  const std::string text = ThousandLineMission();
  for (auto _ : state) {
    auto r = Parse(text);
    benchmark::DoNotOptimize(r.mission);
  }
}
BENCHMARK(BM_ParseOnlyThousandLines)->Unit(benchmark::kMillisecond);

/// A robot that accepts everything and reports fixed telemetry.
class NullRobot : public CommandSink, public TelemetryView {
 public:
  SinkResult Submit(const Command&) override { return {}; }
  Reading Read(int, int, int) const override { return Reading{true, 0.1, true, 0, {}}; }
  int Count(int) const override { return 16; }
  int CurrentGait() const override { return 1; }
  Reading ReadGaitParameter(std::string_view) const override { return Reading{true, 0.5, false, -1, {}}; }
};

std::unique_ptr<Program> CompileOrDie(const std::string& text) {
  const Schema schema = snake::daemon::MissionSchema();
  auto r = Compile(SourceFile{"b.mission", text}, schema);
  if (!r.program) std::abort();
  return std::move(r.program);
}

// A mission asleep in `wait`: what a tick costs the daemon when there is nothing to do.
void BM_TickWhileWaiting(benchmark::State& state) {
  auto program = CompileOrDie("wait 1000min\n");
  NullRobot robot;
  Interpreter dut(*program, robot, robot);
  dut.Start(0.0);
  double now = 0.0;
  for (auto _ : state) {
    now += 0.001;
    benchmark::DoNotOptimize(dut.Tick(now));
  }
}
BENCHMARK(BM_TickWhileWaiting);

// A `wait until` polling telemetry each tick.
void BM_TickPollingCondition(benchmark::State& state) {
  auto program = CompileOrDie(
      "wait until module[3].temperature > 200degC and estimate.roll > 1rad timeout 1000min else abort \"x\"\n");
  NullRobot robot;
  Interpreter dut(*program, robot, robot);
  dut.Start(0.0);
  double now = 0.0;
  for (auto _ : state) {
    now += 0.001;
    benchmark::DoNotOptimize(dut.Tick(now));
  }
}
BENCHMARK(BM_TickPollingCondition);

// A busy loop: the whole budget (10,000 instructions) per tick, to give the cost per step.
void BM_TickBusyBudget(benchmark::State& state) {
  auto program = CompileOrDie("let x = 0\nwhile true max 1000000 {\n  x = x + 1\n  if x > 100000 {\n    x = 0\n  }\n}\n");
  NullRobot robot;
  InterpreterOptions options;
  options.steps_per_tick = 10000;
  auto dut = std::make_unique<Interpreter>(*program, robot, robot, options);
  dut->Start(0.0);
  double now = 0.0;
  int64_t steps = 0;
  for (auto _ : state) {
    now += 0.001;
    const TickResult r = dut->Tick(now);
    steps += r.steps;
    if (dut->finished()) {
      state.PauseTiming();
      dut = std::make_unique<Interpreter>(*program, robot, robot, options);
      dut->Start(now);
      state.ResumeTiming();
    }
  }
  state.counters["steps_per_s"] = benchmark::Counter(static_cast<double>(steps), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_TickBusyBudget)->Unit(benchmark::kMicrosecond);

}  // namespace
