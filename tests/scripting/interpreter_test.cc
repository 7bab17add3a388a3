// The interpreter as a cooperative task in simulated time: exact command timing, the step budget
// per tick, the fixed stack and call depth, global stop semantics, runtime errors with their call
// stack, and robustness against arbitrary scripts.
#include "snake/scripting/interpreter.h"

#include <gtest/gtest.h>

#include <cctype>
#include <random>

#include "fake_robot.h"
#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/testing/limit_malloc.h"

namespace snake::scripting {
namespace {

using testing::FakeRobot;

class InterpreterTest : public ::testing::Test {
 protected:
  InterpreterTest() : schema_(daemon::MissionSchema()), robot_(schema_) {}

  /// Compiles `text` (it must have no diagnostics) and makes an interpreter for it.
  Interpreter& Load(const std::string& text, InterpreterOptions options = {}) {
    file_ = SourceFile{"test.mission", text};
    CompileResult r = Compile(file_, schema_);
    EXPECT_TRUE(r.diagnostics.empty()) << Format(file_, r.diagnostics);
    program_ = std::move(r.program);
    dut_ = std::make_unique<Interpreter>(*program_, robot_, robot_, options);
    return *dut_;
  }

  /// Ticks every `tick_s` from `start_s` until the mission finishes or `until_s` passes.
  double RunUntilDone(double tick_s, double until_s, double start_s = 0.0) {
    double now = start_s;
    while (!dut_->finished() && now <= until_s + 1e-9) {
      robot_.set_now(now);
      dut_->Tick(now);
      if (dut_->finished()) break;
      now += tick_s;
    }
    return now;
  }

  Schema schema_;
  FakeRobot robot_;
  SourceFile file_;
  std::unique_ptr<Program> program_;
  std::unique_ptr<Interpreter> dut_;
};

TEST_F(InterpreterTest, CommandsLeaveAtTheirScheduledTimesWhateverTheTickRate) {
  // Ticks of 7 ms do not divide any of the waits; waits chain on their deadlines, so the command
  // times are exact and do not drift with the tick.
  const std::string mission = R"(
gait slithering amplitude = 0.5rad
wait 1s
set amplitude = 0.8rad over 0.5s
wait 250ms
repeat 4 {
  wait 0.1s
  mark "tick"
}
stop
)";
  SourceFile file{"timing.mission", mission};
  const CompileResult compiled = Compile(file, schema_);
  ASSERT_TRUE(compiled.program) << Format(file, compiled.diagnostics);
  for (double tick_s : {0.001, 0.007, 0.05}) {
    FakeRobot robot(schema_);
    Interpreter dut(*compiled.program, robot, robot);
    dut.Start(0.0);
    for (double now = 0.0; !dut.finished() && now < 10.0; now += tick_s) {
      robot.set_now(now);
      dut.Tick(now);
    }
    ASSERT_EQ(dut.state(), MissionState::kCompleted) << tick_s;
    const std::vector<double> expected = {0.0, 1.0, 1.35, 1.45, 1.55, 1.65, 1.65};
    ASSERT_EQ(robot.command_times().size(), expected.size());
    for (std::size_t i = 0; i < expected.size(); ++i)
      EXPECT_NEAR(robot.command_times()[i], expected[i], 1e-9) << "command " << i << " at tick " << tick_s;
  }
}

TEST_F(InterpreterTest, MissionClockStartsAtStart) {
  auto& dut = Load("wait 2s\nlog mission.elapsed\n");
  dut.Start(100.0);
  RunUntilDone(0.01, 110.0, 100.0);
  ASSERT_EQ(robot_.lines().size(), 1u);
  EXPECT_EQ(robot_.lines()[0], "t=2.000 log 2 s");
}

TEST_F(InterpreterTest, ABusyLoopRunsAtMostTheStepBudgetPerTick) {
  InterpreterOptions options;
  options.steps_per_tick = 500;
  auto& dut = Load("let i = 0\nwhile i < 100000 max 100000 {\n  i = i + 1\n}\nmark \"done\"\n", options);
  dut.Start(0.0);
  int ticks = 0;
  int total_steps = 0;
  while (!dut.finished() && ticks < 100000) {
    const TickResult r = dut.Tick(ticks * 0.001);
    EXPECT_LE(r.steps, options.steps_per_tick);
    total_steps += r.steps;
    ++ticks;
  }
  EXPECT_EQ(dut.state(), MissionState::kCompleted);
  // Each iteration costs the same handful of instructions, so the loop needs many ticks.
  EXPECT_GT(ticks, 100000 * 5 / options.steps_per_tick);
  EXPECT_EQ(total_steps > 0, true);
  ASSERT_EQ(robot_.lines().size(), 1u);
}

TEST_F(InterpreterTest, AnInfiniteLoopEndsAtItsCapWithoutHoldingTheCaller) {
  InterpreterOptions options;
  options.steps_per_tick = 1000;
  auto& dut = Load("while true max 50000 {\n}\n", options);
  dut.Start(0.0);
  int ticks = 0;
  while (!dut.finished()) {
    EXPECT_LE(dut.Tick(ticks * 0.01).steps, 1000);
    ++ticks;
    ASSERT_LT(ticks, 1000);
  }
  EXPECT_EQ(dut.state(), MissionState::kFailed);
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message, "the while loop at 1:1 reached its cap of 50000 iterations");
}

TEST_F(InterpreterTest, CallDepthIsBounded) {
  InterpreterOptions options;
  options.max_call_depth = 16;
  auto& dut = Load("proc f(n) {\n  f(n + 1)\n}\nf(0)\n", options);
  dut.Start(0.0);
  RunUntilDone(0.01, 1.0);
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message, "call depth limit of 16 reached calling 'f' (unbounded recursion?)");
  // The body plus 15 nested calls of f: the stack trace lists every caller.
  EXPECT_EQ(dut.error()->stack.size(), 15u);
}

TEST_F(InterpreterTest, StackIsBounded) {
  InterpreterOptions options;
  options.stack_slots = 64;
  options.max_call_depth = 1000;
  auto& dut = Load("proc f(n) {\n  let a = n\n  f(a + 1)\n}\nf(0)\n", options);
  dut.Start(0.0);
  RunUntilDone(0.01, 1.0);
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(dut.error()->diagnostic.message, "stack overflow calling 'f' (64 slots)");
  EXPECT_EQ(dut.state(), MissionState::kFailed);
}

TEST_F(InterpreterTest, RuntimeErrorsCarryTheCallStack) {
  auto& dut = Load(R"(proc inner(d) {
  log 1 / d
}
proc outer() {
  inner(0)
}
outer()
)");
  dut.Start(0.0);
  RunUntilDone(0.01, 1.0);
  ASSERT_TRUE(dut.error());
  EXPECT_EQ(FormatRuntimeError(file_, dut.error()->diagnostic, dut.error()->stack),
            "test.mission:2:9: runtime error: division by zero\n"
            "    log 1 / d\n"
            "          ^\n"
            "  called from test.mission:5:3 in outer\n"
            "  called from test.mission:7:1 in the mission body\n");
}

TEST_F(InterpreterTest, GlobalStopRunsTheAbortHandlerForABoundedTime) {
  InterpreterOptions options;
  options.handler_budget_s = 1.5;
  // The handler tries to outlast the stop: it is cut at its budget and the mission still ends.
  auto& dut = Load(R"(on abort {
  stop
  repeat 100 {
    wait 100ms
    mark "cleaning"
  }
}
gait slithering amplitude = 0.5rad
wait 1min
)", options);
  dut.Start(0.0);
  double now = 0.0;
  for (; now < 2.0; now += 0.01) {
    robot_.set_now(now);
    dut.Tick(now);
  }
  dut.Stop("operator");
  const double stopped_at = now;
  const double end = RunUntilDone(0.01, 100.0, now);
  EXPECT_TRUE(dut.finished());
  EXPECT_EQ(dut.state(), MissionState::kAborted);
  EXPECT_EQ(dut.abort_reason(), "operator");
  EXPECT_LE(end - stopped_at, options.handler_budget_s + 0.011);
  ASSERT_EQ(dut.notes().size(), 1u);
  EXPECT_EQ(dut.notes()[0], "on abort was cut after 1.5 s");
  // gait, stop, then the marks the handler managed before its budget ran out.
  EXPECT_GE(robot_.lines().size(), 2u + 14u);
  EXPECT_LE(robot_.lines().size(), 2u + 15u);
}

TEST_F(InterpreterTest, StopDuringAFaultHandlerStillAborts) {
  auto& dut = Load(R"(on fault any {
  wait 5s
  resume
}
on abort {
  log "abort:", event.reason
}
wait 1min
)");
  dut.Start(0.0);
  dut.Tick(0.0);
  dut.Fault("imu", 4);
  dut.Tick(0.5);
  EXPECT_EQ(dut.phase(), Phase::kFaultHandler);
  dut.Stop("e-stop");
  RunUntilDone(0.01, 10.0, 0.6);
  EXPECT_EQ(dut.state(), MissionState::kAborted);
  ASSERT_EQ(robot_.lines().size(), 1u);
  EXPECT_EQ(robot_.lines()[0], "t=0.600 log abort: e-stop");
}

TEST_F(InterpreterTest, NothingHappensAfterTheMissionEnds) {
  auto& dut = Load("mark \"only\"\n");
  dut.Start(0.0);
  dut.Tick(0.0);
  ASSERT_TRUE(dut.finished());
  dut.Fault("imu", 2);
  dut.Stop("late");
  dut.Start(1.0);
  EXPECT_EQ(dut.Tick(2.0).steps, 0);
  EXPECT_EQ(dut.state(), MissionState::kCompleted);
  EXPECT_EQ(robot_.lines().size(), 1u);
}

TEST_F(InterpreterTest, TooManyPendingFaultsStopTheMission) {
  InterpreterOptions options;
  options.max_pending_faults = 2;
  auto& dut = Load("on fault any {\n  wait 1s\n  resume\n}\nwait 1min\n", options);
  dut.Start(0.0);
  dut.Tick(0.0);
  for (int m = 1; m <= 4; ++m) dut.Fault("imu", m);
  RunUntilDone(0.01, 10.0);
  EXPECT_EQ(dut.state(), MissionState::kAborted);
  EXPECT_EQ(dut.abort_reason(), "more than 2 faults pending");
}

TEST_F(InterpreterTest, SteadyStateTicksDoNotAllocate) {
  // Waiting, polling telemetry and arithmetic allocate nothing once running (log and error
  // messages do: they are text for people).
  auto& dut = Load(R"(let x = 0rad
while true max 1000000 {
  x = x + estimate.roll * 2 + 0.001rad
  wait until module[3].temperature > 200degC or x > 1000rad timeout 10ms else {
    x = x - 0.5rad
  }
}
)");
  dut.Start(0.0);
  dut.Tick(0.0);
  snake::testing::LimitMalloc guard;
  for (int i = 1; i < 500; ++i) dut.Tick(i * 0.002);
  EXPECT_EQ(guard.allocations(), 0);
  EXPECT_FALSE(dut.finished());
}

TEST_F(InterpreterTest, ArbitraryScriptsNeverCrashOrHang) {
  // Mutations of a real mission: whatever compiles must run to an end or stay bounded per tick.
  const std::string seed_text = R"(mission "m" timeout 5s
on abort {
  stop
}
on fault any {
  resume
}
proc p(a: rad, n) {
  repeat n {
    set amplitude = a
    wait 10ms
  }
}
gait slithering amplitude = 0.5rad
p(0.6rad, 3)
wait until estimate.roll > 0.1rad timeout 1s else {
  log "x", mission.elapsed
}
let i = 0
while i < 10 max 20 {
  i = i + 1
}
)";
  std::mt19937 rng(20261218);
  const std::string alphabet = "{}()[]=+-*/<>.,:;\"\n 0123456789abcdefmsradHz_";
  int compiled = 0;
  for (int trial = 0; trial < 1000; ++trial) {
    std::string text = seed_text;
    const int edits = 1 + static_cast<int>(rng() % 3);
    for (int e = 0; e < edits; ++e) {
      // Line edits and digit changes keep many mutants compilable (so their run is exercised);
      // character edits probe the front end.
      std::vector<std::string> lines;
      for (std::size_t start = 0; start < text.size();) {
        const std::size_t nl = text.find('\n', start);
        const std::size_t end = nl == std::string::npos ? text.size() : nl + 1;
        lines.push_back(text.substr(start, end - start));
        start = end;
      }
      const std::size_t line = rng() % lines.size();
      const std::size_t at = rng() % text.size();
      const auto op = rng() % 6;
      switch (op) {
        case 0: lines.erase(lines.begin() + static_cast<std::ptrdiff_t>(line)); break;
        case 1: lines.insert(lines.begin() + static_cast<std::ptrdiff_t>(line), lines[rng() % lines.size()]); break;
        case 2: std::swap(lines[line], lines[rng() % lines.size()]); break;
        case 3:
          for (char& ch : lines[line])
            if (std::isdigit(static_cast<unsigned char>(ch)) != 0) ch = static_cast<char>('0' + rng() % 10);
          break;
        case 4: text.insert(at, 1, alphabet[rng() % alphabet.size()]); break;
        default: text.erase(at, 1 + rng() % 3); break;
      }
      if (op < 4) {
        text.clear();
        for (const auto& l : lines) text += l;
      }
    }
    SourceFile file{"fuzz.mission", text};
    const CompileResult r = Compile(file, schema_);
    if (!r.program) {
      EXPECT_FALSE(r.diagnostics.empty());
      continue;
    }
    ++compiled;
    FakeRobot robot(schema_);
    Interpreter dut(*r.program, robot, robot);
    dut.Start(0.0);
    for (int t = 0; t < 2000 && !dut.finished(); ++t) {
      robot.set_now(t * 0.01);
      EXPECT_LE(dut.Tick(t * 0.01).steps, InterpreterOptions{}.steps_per_tick);
      if (t == 300) dut.Fault("imu", 2);
    }
    // Whatever is still running (a mutated count or timeout can make it long) ends within the
    // handler budget of a global stop.
    if (!dut.finished()) {
      dut.Stop("test stop");
      for (int t = 0; t < 300 && !dut.finished(); ++t) dut.Tick(20.0 + t * 0.01);
    }
    EXPECT_TRUE(dut.finished()) << text;
  }
  EXPECT_GT(compiled, 100);  // the mutations keep a fair share compilable
}

}  // namespace
}  // namespace snake::scripting
