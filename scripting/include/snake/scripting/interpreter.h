#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "snake/scripting/diagnostics.h"
#include "snake/scripting/host.h"
#include "snake/scripting/program.h"

namespace snake::scripting {

struct InterpreterOptions {
  /// Instructions per Tick(): a busy loop spreads over ticks instead of holding the caller.
  int steps_per_tick = 10'000;
  /// The value stack, fixed at construction: locals and temporaries of every active call.
  int stack_slots = 1024;
  int max_call_depth = 32;
  /// How long `on abort` (and `on timeout`) may run, in mission time, before it is cut.
  double handler_budget_s = 2.0;
  /// Faults reported while one is being handled wait here; more than this aborts the mission.
  int max_pending_faults = 8;
};

enum class MissionState : uint8_t {
  kReady,      // constructed, not started
  kRunning,
  kCompleted,  // the body ran to its end
  kAborted,    // abort statement, stop, timeout or unhandled fault (abort_reason() says which)
  kFailed,     // runtime error, failed assert or require (error() has it)
};
std::string_view ToString(MissionState state);

enum class Phase : uint8_t { kBody, kFaultHandler, kTimeoutHandler, kAbortHandler, kDone };
std::string_view ToString(Phase phase);

struct RuntimeError {
  Diagnostic diagnostic;
  std::vector<StackFrame> stack;  // innermost call first
};

struct TickResult {
  MissionState state = MissionState::kReady;
  Phase phase = Phase::kBody;
  int steps = 0;
};

/// Runs a compiled mission as a cooperative task: the daemon's mission thread calls Tick() at
/// its own rate, off the control thread. A tick runs at most steps_per_tick instructions and
/// returns at the first wait; it never blocks. Time is only what the caller passes in, so tests
/// run in simulated time. Commands leave only through the sink.
///
/// Waits chain on their deadlines (`wait 1s` ten times takes 10 s, not 10 s plus tick delays).
/// Stop() is a global stop: it cannot be caught; the body is cut, `on abort` runs for at most
/// handler_budget_s, and the mission ends.
class Interpreter {
 public:
  /// The program and the sink/telemetry must outlive the interpreter. Allocates here only.
  Interpreter(const Program& program, CommandSink& sink, const TelemetryView& telemetry,
              InterpreterOptions options = {});

  void Start(double now_s);
  TickResult Tick(double now_s);

  /// A global stop (snakectl stop/abort, e-stop, shutdown). Takes effect at the next Tick().
  void Stop(std::string_view reason);
  /// A module fault: runs the best-matching `on fault` handler, or aborts the mission.
  void Fault(std::string_view kind, int module);

  MissionState state() const { return state_; }
  Phase phase() const { return phase_; }
  bool finished() const { return phase_ == Phase::kDone; }
  const std::string& abort_reason() const { return abort_reason_; }
  const std::optional<RuntimeError>& error() const { return error_; }
  /// The statement running now (status and the daemon's mission-line events).
  SourceLocation location() const;
  /// Notes such as "on abort was cut after 2 s".
  const std::vector<std::string>& notes() const { return notes_; }

 private:
  struct Frame {
    int function = 0;
    int pc = 0;
    int base = 0;
  };
  enum class Wake : uint8_t { kNone, kTime, kPoll, kBudget };
  struct Context {
    std::vector<Value> stack;
    int sp = 0;
    std::vector<Frame> frames;
    int depth = 0;
    Wake wake = Wake::kNone;
    double wake_s = 0.0;
    double logical_s = 0.0;  // the mission clock as this context has advanced it
    bool resync = false;     // set when the body resumes after a handler: its clock catches up
  };
  enum class RunResult : uint8_t { kYield, kEnd, kResume, kAbort, kError };
  struct PendingFault {
    int kind = -1;
    int module = 0;
    char text[40] = {};
  };

  void Reset(Context& context, int function, double now_s);
  RunResult Run(Context& context, double now_s, int& budget);
  RunResult Fail(Context& context, std::string message);
  void BeginAbort(std::string reason, MissionState final_state, double now_s);
  void BeginHandler(Phase phase, int function, double now_s);
  void Finish();
  bool StartPendingFault(double now_s);

  const Program& program_;
  CommandSink& sink_;
  const TelemetryView& telemetry_;
  InterpreterOptions options_;

  Context body_;
  Context handler_;
  MissionState state_ = MissionState::kReady;
  MissionState final_state_ = MissionState::kAborted;
  Phase phase_ = Phase::kBody;
  double start_s_ = 0.0;
  double handler_started_s_ = 0.0;
  bool stop_requested_ = false;
  std::string stop_reason_;
  std::string abort_reason_;
  std::optional<RuntimeError> error_;
  std::vector<std::string> notes_;
  std::vector<Value> globals_;
  std::vector<bool> global_set_;
  std::vector<PendingFault> pending_;
  PendingFault current_fault_;
  std::vector<CommandArg> args_;
  std::string text_;
};

}  // namespace snake::scripting
