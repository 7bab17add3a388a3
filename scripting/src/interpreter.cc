#include "snake/scripting/interpreter.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace snake::scripting {

std::string_view ToString(MissionState state) {
  switch (state) {
    case MissionState::kReady: return "ready";
    case MissionState::kRunning: return "running";
    case MissionState::kCompleted: return "completed";
    case MissionState::kAborted: return "aborted";
    case MissionState::kFailed: return "failed";
  }
  return "?";
}

std::string_view ToString(Phase phase) {
  switch (phase) {
    case Phase::kBody: return "body";
    case Phase::kFaultHandler: return "on fault";
    case Phase::kTimeoutHandler: return "on timeout";
    case Phase::kAbortHandler: return "on abort";
    case Phase::kDone: return "done";
  }
  return "?";
}

std::string_view ToString(CommandKind kind) {
  switch (kind) {
    case CommandKind::kGait: return "gait";
    case CommandKind::kSet: return "set";
    case CommandKind::kComplianceOn: return "compliance on";
    case CommandKind::kComplianceOff: return "compliance off";
    case CommandKind::kMotion: return "motion";
    case CommandKind::kHold: return "hold";
    case CommandKind::kStop: return "stop";
    case CommandKind::kRelease: return "release";
    case CommandKind::kGains: return "gains";
    case CommandKind::kLifetime: return "lifetime";
    case CommandKind::kLog: return "log";
    case CommandKind::kMark: return "mark";
  }
  return "?";
}

namespace {

std::string Num(double v) { return FormatNumber(v); }

bool WholeIn(double v, double lo, double hi) { return std::isfinite(v) && v == std::floor(v) && v >= lo && v <= hi; }

}  // namespace

Interpreter::Interpreter(const Program& program, CommandSink& sink, const TelemetryView& telemetry,
                         InterpreterOptions options)
    : program_(program), sink_(sink), telemetry_(telemetry), options_(options) {
  for (Context* c : {&body_, &handler_}) {
    c->stack.resize(static_cast<std::size_t>(std::max(options_.stack_slots, 1)));
    c->frames.resize(static_cast<std::size_t>(std::max(options_.max_call_depth, 1)));
  }
  globals_.resize(program_.global_names.size());
  global_set_.assign(program_.global_names.size(), false);
  pending_.reserve(static_cast<std::size_t>(std::max(options_.max_pending_faults, 1)));
  std::size_t max_args = 0;
  for (const auto& t : program_.commands) max_args = std::max(max_args, t.arg_names.size());
  args_.resize(max_args);
  text_.reserve(256);
  stop_reason_.reserve(128);
  abort_reason_.reserve(256);
}

void Interpreter::Reset(Context& c, int function, double now_s) {
  c.sp = 0;
  c.depth = 1;
  c.wake = Wake::kNone;
  c.logical_s = now_s;
  const auto& f = program_.functions[static_cast<std::size_t>(function)];
  c.frames[0] = Frame{function, f.entry, 0};
  if (f.stack_needed > static_cast<int>(c.stack.size())) {
    c.depth = 0;  // Run() reports it
    return;
  }
  for (int i = 0; i < f.local_count; ++i) c.stack[static_cast<std::size_t>(i)] = Value{};
  c.sp = f.local_count;
}

void Interpreter::Start(double now_s) {
  if (state_ != MissionState::kReady) return;
  state_ = MissionState::kRunning;
  phase_ = Phase::kBody;
  start_s_ = now_s;
  Reset(body_, 0, now_s);
}

void Interpreter::Stop(std::string_view reason) {
  if (stop_requested_) return;
  stop_requested_ = true;
  stop_reason_ = reason.empty() ? std::string("stopped") : std::string(reason);
}

void Interpreter::Fault(std::string_view kind, int module) {
  if (phase_ == Phase::kDone || phase_ == Phase::kAbortHandler) return;
  PendingFault f;
  for (std::size_t i = 0; i < program_.fault_kinds.size(); ++i)
    if (program_.fault_kinds[i] == kind) f.kind = static_cast<int>(i);
  f.module = module;
  const std::size_t n = std::min(kind.size(), sizeof f.text - 1);
  std::memcpy(f.text, kind.data(), n);
  f.text[n] = '\0';
  if (pending_.size() >= static_cast<std::size_t>(std::max(options_.max_pending_faults, 1))) {
    // Too many at once to handle one by one: that is itself a reason to stop.
    if (!stop_requested_) Stop("more than " + std::to_string(options_.max_pending_faults) + " faults pending");
    return;
  }
  pending_.push_back(f);
}

SourceLocation Interpreter::location() const {
  const Context& c = phase_ == Phase::kBody ? body_ : handler_;
  if (c.depth <= 0) return {};
  const int pc = c.frames[static_cast<std::size_t>(c.depth - 1)].pc;
  if (pc < 0 || pc >= static_cast<int>(program_.locations.size())) return {};
  return program_.locations[static_cast<std::size_t>(pc)];
}

void Interpreter::Finish() {
  phase_ = Phase::kDone;
  state_ = final_state_;
}

void Interpreter::BeginHandler(Phase phase, int function, double now_s) {
  phase_ = phase;
  handler_started_s_ = now_s;
  Reset(handler_, function, now_s);
}

void Interpreter::BeginAbort(std::string reason, MissionState final_state, double now_s) {
  abort_reason_ = std::move(reason);
  final_state_ = final_state;
  pending_.clear();
  if (program_.abort_handler >= 0) {
    BeginHandler(Phase::kAbortHandler, program_.abort_handler, now_s);
  } else {
    Finish();
  }
}

bool Interpreter::StartPendingFault(double now_s) {
  if (pending_.empty()) return false;
  current_fault_ = pending_.front();
  pending_.erase(pending_.begin());
  // Best match: kind and module, then kind, then module, then any.
  int best = -1;
  int best_score = -1;
  for (std::size_t i = 0; i < program_.fault_handlers.size(); ++i) {
    const auto& h = program_.fault_handlers[i];
    const bool kind_ok = h.kind < 0 || h.kind == current_fault_.kind;
    const bool module_ok = h.module == 0 || h.module == current_fault_.module;
    if (!kind_ok || !module_ok) continue;
    const int score = (h.kind >= 0 ? 2 : 0) + (h.module != 0 ? 1 : 0);
    if (score > best_score) {
      best = static_cast<int>(i);
      best_score = score;
    }
  }
  abort_reason_ = "fault " + std::string(current_fault_.text) + " on module[" + std::to_string(current_fault_.module) + "]";
  if (best < 0) {
    BeginAbort(abort_reason_ + " (no 'on fault' handler)", MissionState::kAborted, now_s);
    return true;
  }
  BeginHandler(Phase::kFaultHandler, program_.fault_handlers[static_cast<std::size_t>(best)].function, now_s);
  return true;
}

TickResult Interpreter::Tick(double now_s) {
  TickResult result;
  int budget = std::max(options_.steps_per_tick, 1);
  if (state_ == MissionState::kRunning) {
    if (stop_requested_ && phase_ != Phase::kAbortHandler && phase_ != Phase::kDone)
      BeginAbort(stop_reason_, MissionState::kAborted, now_s);
    if ((phase_ == Phase::kBody || phase_ == Phase::kFaultHandler) && program_.timeout_s > 0 &&
        now_s - start_s_ >= program_.timeout_s) {
      const std::string reason = "mission timeout of " + FormatQuantity(program_.timeout_s, Dim::Of(kTime)) + " reached";
      if (program_.timeout_handler >= 0) {
        abort_reason_ = reason;
        BeginHandler(Phase::kTimeoutHandler, program_.timeout_handler, now_s);
      } else {
        BeginAbort(reason, MissionState::kAborted, now_s);
      }
    }
    if ((phase_ == Phase::kTimeoutHandler || phase_ == Phase::kAbortHandler) &&
        now_s - handler_started_s_ >= options_.handler_budget_s) {
      notes_.push_back(std::string(ToString(phase_)) + " was cut after " + Num(options_.handler_budget_s) + " s");
      if (phase_ == Phase::kTimeoutHandler) BeginAbort(abort_reason_, MissionState::kAborted, now_s);
      else Finish();
    }
    if (phase_ == Phase::kBody) StartPendingFault(now_s);

    while (phase_ != Phase::kDone && budget > 0) {
      Context& c = phase_ == Phase::kBody ? body_ : handler_;
      const RunResult r = Run(c, now_s, budget);
      if (r == RunResult::kYield) break;
      const std::string message = text_;  // set by Run for kAbort and kError
      switch (phase_) {
        case Phase::kBody:
          if (r == RunResult::kEnd) {
            final_state_ = MissionState::kCompleted;
            Finish();
          } else {
            BeginAbort(message, r == RunResult::kError ? MissionState::kFailed : MissionState::kAborted, now_s);
          }
          break;
        case Phase::kFaultHandler:
          if (r == RunResult::kResume) {
            phase_ = Phase::kBody;
            body_.resync = true;
            abort_reason_.clear();  // the fault was handled: nothing is aborting
            StartPendingFault(now_s);
          } else if (r == RunResult::kEnd) {
            BeginAbort(abort_reason_ + " (its handler ended without 'resume')", MissionState::kAborted, now_s);
          } else {
            BeginAbort(message, r == RunResult::kError ? MissionState::kFailed : MissionState::kAborted, now_s);
          }
          break;
        case Phase::kTimeoutHandler:
          BeginAbort(r == RunResult::kError ? message : abort_reason_,
                     r == RunResult::kError ? MissionState::kFailed : MissionState::kAborted, now_s);
          break;
        case Phase::kAbortHandler:
          if (r == RunResult::kError) {
            // The handler's own failure must not go unseen: the rest of it did not run.
            const SourceLocation at = handler_.depth > 0
                ? program_.locations[static_cast<std::size_t>(handler_.frames[static_cast<std::size_t>(handler_.depth - 1)].pc)]
                : SourceLocation{};
            notes_.push_back("on abort failed at " + std::to_string(at.line) + ":" + std::to_string(at.column) + ": " + message);
          }
          Finish();
          break;
        case Phase::kDone: break;
      }
    }
  }
  result.state = phase_ == Phase::kDone ? state_ : state_;
  result.phase = phase_;
  result.steps = std::max(options_.steps_per_tick, 1) - budget;
  return result;
}

Interpreter::RunResult Interpreter::Fail(Context& c, std::string message) {
  RuntimeError e;
  const Frame& top = c.frames[static_cast<std::size_t>(std::max(c.depth - 1, 0))];
  const int pc = std::clamp(top.pc, 0, static_cast<int>(program_.locations.size()) - 1);
  e.diagnostic = Diagnostic{Severity::kError, program_.locations.empty() ? SourceLocation{} : program_.locations[static_cast<std::size_t>(pc)], message};
  for (int d = c.depth - 1; d >= 1; --d) {
    const Frame& caller = c.frames[static_cast<std::size_t>(d - 1)];
    const int call_pc = std::clamp(caller.pc - 1, 0, static_cast<int>(program_.locations.size()) - 1);
    e.stack.push_back(StackFrame{program_.functions[static_cast<std::size_t>(caller.function)].name,
                                 program_.locations[static_cast<std::size_t>(call_pc)]});
  }
  if (!error_) error_ = std::move(e);  // the first error is the cause; later ones follow from it
  text_ = std::move(message);
  return RunResult::kError;
}

Interpreter::RunResult Interpreter::Run(Context& c, double now_s, int& budget) {
  if (c.depth <= 0) return Fail(c, "stack overflow: the mission needs more than " + std::to_string(c.stack.size()) + " stack slots");
  // Waking up.
  switch (c.wake) {
    case Wake::kTime:
      if (now_s < c.wake_s) return RunResult::kYield;
      // Waits chain on their deadlines; after a fault handler held the body, its clock catches
      // up with the present instead, so later waits are not shortened.
      c.logical_s = c.resync ? std::max(c.wake_s, now_s) : c.wake_s;
      break;
    case Wake::kPoll:
    case Wake::kBudget:
      c.logical_s = std::max(c.logical_s, now_s);
      break;
    case Wake::kNone: break;
  }
  c.wake = Wake::kNone;
  c.resync = false;

  Frame* frame = &c.frames[static_cast<std::size_t>(c.depth - 1)];
  Value* locals = &c.stack[static_cast<std::size_t>(frame->base)];
  auto pop = [&]() -> Value { return c.stack[static_cast<std::size_t>(--c.sp)]; };
  auto push = [&](const Value& v) { c.stack[static_cast<std::size_t>(c.sp++)] = v; };
  auto number = [](double v) { return Value{ValueType::kNumber, v, false, {}}; };
  auto boolean = [](bool v) { return Value{ValueType::kBool, 0.0, v, {}}; };

  while (true) {
    if (budget <= 0) {
      c.wake = Wake::kBudget;
      return RunResult::kYield;
    }
    --budget;
    const Instruction ins = program_.code[static_cast<std::size_t>(frame->pc)];
    ++frame->pc;
    switch (ins.op) {
      case Op::kConst: push(program_.constants[static_cast<std::size_t>(ins.a)]); break;
      case Op::kLoadLocal: push(locals[ins.a]); break;
      case Op::kStoreLocal: locals[ins.a] = pop(); break;
      case Op::kLoadGlobal:
        if (!global_set_[static_cast<std::size_t>(ins.a)]) {
          --frame->pc;
          return Fail(c, "'" + std::string(program_.global_names[static_cast<std::size_t>(ins.a)]) +
                             "' is read before its 'let' has run");
        }
        push(globals_[static_cast<std::size_t>(ins.a)]);
        break;
      case Op::kStoreGlobal:
        globals_[static_cast<std::size_t>(ins.a)] = pop();
        global_set_[static_cast<std::size_t>(ins.a)] = true;
        break;
      case Op::kPop: --c.sp; break;
      case Op::kTelemetry: {
        int index = 0;
        const auto& field = program_.telemetry[static_cast<std::size_t>(ins.a)][static_cast<std::size_t>(ins.b)];
        if (ins.c == 1) {
          const double v = pop().number;
          if (!WholeIn(v, 1, 1e9)) {
            --frame->pc;
            return Fail(c, std::string(program_.telemetry_groups[static_cast<std::size_t>(ins.a)]) +
                               " numbers are whole and start at 1; got " + Num(v));
          }
          index = static_cast<int>(v);
        }
        const Reading r = telemetry_.Read(ins.a, ins.b, index);
        if (!r.ok) {
          --frame->pc;
          std::string path(program_.telemetry_groups[static_cast<std::size_t>(ins.a)]);
          if (ins.c == 1) path += "[" + std::to_string(index) + "]";
          path += std::string(field.path.substr(field.path.find('.')));
          return Fail(c, path + " is not available" + (r.reason.empty() ? std::string() : ": " + std::string(r.reason)));
        }
        if (field.type == ValueType::kNumber) {
          push(number(r.number));
        } else if (field.type == ValueType::kBool) {
          push(boolean(r.boolean));
        } else {
          if (r.enum_index < 0 || r.enum_index >= static_cast<int>(field.enum_values.size())) {
            --frame->pc;
            return Fail(c, std::string(field.path) + " reported a value outside its list (" + std::to_string(r.enum_index) + ")");
          }
          push(Value{ValueType::kString, 0, false, field.enum_values[static_cast<std::size_t>(r.enum_index)]});
        }
        break;
      }
      case Op::kGaitParameter: {
        const std::string_view name = program_.constants[static_cast<std::size_t>(ins.a)].text;
        const Reading r = telemetry_.ReadGaitParameter(name);
        if (!r.ok) {
          --frame->pc;
          return Fail(c, "gait." + std::string(name) + " is not available" +
                             (r.reason.empty() ? std::string() : ": " + std::string(r.reason)));
        }
        push(number(r.number));
        break;
      }
      case Op::kGaitName: {
        const int g = telemetry_.CurrentGait();
        const std::size_t none = program_.gait_names.size() - 1;
        const std::size_t i = g >= 0 && static_cast<std::size_t>(g) < none ? static_cast<std::size_t>(g) : none;
        push(Value{ValueType::kString, 0, false, program_.gait_names[i]});
        break;
      }
      case Op::kMissionValue:
        switch (static_cast<MissionValue>(ins.a)) {
          case MissionValue::kElapsed: push(number(c.logical_s - start_s_)); break;
          case MissionValue::kReason: push(Value{ValueType::kString, 0, false, abort_reason_}); break;
          case MissionValue::kEventModule: push(number(current_fault_.module)); break;
          case MissionValue::kEventKind: push(Value{ValueType::kString, 0, false, current_fault_.text}); break;
          case MissionValue::kName: push(Value{ValueType::kString, 0, false, program_.name}); break;
        }
        break;
      case Op::kCount: push(number(telemetry_.Count(ins.a))); break;
      case Op::kNegate: c.stack[static_cast<std::size_t>(c.sp - 1)].number = -c.stack[static_cast<std::size_t>(c.sp - 1)].number; break;
      case Op::kNot: c.stack[static_cast<std::size_t>(c.sp - 1)].boolean = !c.stack[static_cast<std::size_t>(c.sp - 1)].boolean; break;
      case Op::kAdd: case Op::kSubtract: case Op::kMultiply: case Op::kDivide: case Op::kModulo: {
        const double b = pop().number;
        const double a = pop().number;
        double r = 0;
        if ((ins.op == Op::kDivide || ins.op == Op::kModulo) && b == 0.0) {
          --frame->pc;
          return Fail(c, ins.op == Op::kDivide ? "division by zero" : "remainder by zero");
        }
        switch (ins.op) {
          case Op::kAdd: r = a + b; break;
          case Op::kSubtract: r = a - b; break;
          case Op::kMultiply: r = a * b; break;
          case Op::kDivide: r = a / b; break;
          default: r = std::fmod(a, b); break;
        }
        if (!std::isfinite(r)) {
          --frame->pc;
          return Fail(c, "arithmetic overflow (" + Num(a) + ", " + Num(b) + ")");
        }
        push(number(r));
        break;
      }
      case Op::kEqual: case Op::kNotEqual: {
        const Value b = pop();
        const Value a = pop();
        bool eq = false;
        if (a.type == ValueType::kNumber) eq = a.number == b.number;
        else if (a.type == ValueType::kBool) eq = a.boolean == b.boolean;
        else eq = a.text == b.text;
        push(boolean(ins.op == Op::kEqual ? eq : !eq));
        break;
      }
      case Op::kLess: case Op::kLessEqual: case Op::kGreater: case Op::kGreaterEqual: {
        const double b = pop().number;
        const double a = pop().number;
        const bool r = ins.op == Op::kLess ? a < b : ins.op == Op::kLessEqual ? a <= b : ins.op == Op::kGreater ? a > b : a >= b;
        push(boolean(r));
        break;
      }
      case Op::kBuiltin: {
        double args[3] = {0, 0, 0};
        for (int i = ins.b - 1; i >= 0; --i) args[i] = pop().number;
        double r = 0;
        switch (static_cast<Builtin>(ins.a)) {
          case Builtin::kAbs: r = std::fabs(args[0]); break;
          case Builtin::kMin: r = std::min(args[0], args[1]); break;
          case Builtin::kMax: r = std::max(args[0], args[1]); break;
          case Builtin::kClamp:
            if (args[1] > args[2]) {
              --frame->pc;
              return Fail(c, "clamp() lower bound " + Num(args[1]) + " is above its upper bound " + Num(args[2]));
            }
            r = std::clamp(args[0], args[1], args[2]);
            break;
          case Builtin::kSqrt:
            if (args[0] < 0) {
              --frame->pc;
              return Fail(c, "sqrt() of a negative number (" + Num(args[0]) + ")");
            }
            r = std::sqrt(args[0]);
            break;
          case Builtin::kSin: r = std::sin(args[0]); break;
          case Builtin::kCos: r = std::cos(args[0]); break;
          case Builtin::kFloor: r = std::floor(args[0]); break;
          case Builtin::kRound: r = std::round(args[0]); break;
        }
        push(number(r));
        break;
      }
      case Op::kJump:
        frame->pc = ins.a;
        break;
      case Op::kJumpIfFalse:
        if (!pop().boolean) frame->pc = ins.a;
        break;
      case Op::kJumpIfTrue:
        if (pop().boolean) frame->pc = ins.a;
        break;
      case Op::kJumpIfFalseKeep:
        if (!c.stack[static_cast<std::size_t>(c.sp - 1)].boolean) frame->pc = ins.a;
        else --c.sp;
        break;
      case Op::kJumpIfTrueKeep:
        if (c.stack[static_cast<std::size_t>(c.sp - 1)].boolean) frame->pc = ins.a;
        else --c.sp;
        break;
      case Op::kCall: {
        const auto& f = program_.functions[static_cast<std::size_t>(ins.a)];
        if (c.depth >= static_cast<int>(c.frames.size())) {
          --frame->pc;
          return Fail(c, "call depth limit of " + std::to_string(c.frames.size()) + " reached calling '" + f.name +
                             "' (unbounded recursion?)");
        }
        const int base = c.sp - ins.b;
        if (base + f.stack_needed > static_cast<int>(c.stack.size())) {
          --frame->pc;
          return Fail(c, "stack overflow calling '" + f.name + "' (" + std::to_string(c.stack.size()) + " slots)");
        }
        for (int i = ins.b; i < f.local_count; ++i) c.stack[static_cast<std::size_t>(base + i)] = Value{};
        c.sp = base + f.local_count;
        c.frames[static_cast<std::size_t>(c.depth)] = Frame{ins.a, f.entry, base};
        ++c.depth;
        frame = &c.frames[static_cast<std::size_t>(c.depth - 1)];
        locals = &c.stack[static_cast<std::size_t>(frame->base)];
        break;
      }
      case Op::kReturn:
        c.sp = frame->base;
        --c.depth;
        if (c.depth == 0) return RunResult::kEnd;
        frame = &c.frames[static_cast<std::size_t>(c.depth - 1)];
        locals = &c.stack[static_cast<std::size_t>(frame->base)];
        break;
      case Op::kWait: {
        const double d = pop().number;
        if (!(d >= 0) || !std::isfinite(d)) {
          --frame->pc;
          return Fail(c, "'wait' needs a duration >= 0, got " + Num(d) + " s");
        }
        c.wake = Wake::kTime;
        c.wake_s = c.logical_s + d;
        if (now_s < c.wake_s) return RunResult::kYield;
        c.logical_s = c.wake_s;
        c.wake = Wake::kNone;
        break;
      }
      case Op::kWaitStart: {
        const double d = pop().number;
        if (!(d > 0) || !std::isfinite(d)) {
          --frame->pc;
          return Fail(c, "'wait until' needs a timeout > 0, got " + Num(d) + " s");
        }
        locals[ins.a] = number(c.logical_s + d);
        break;
      }
      case Op::kWaitCheck:
        if (now_s >= locals[ins.a].number) {
          c.logical_s = std::max(c.logical_s, locals[ins.a].number);
          frame->pc = ins.b;
        } else {
          frame->pc = ins.c;
          c.wake = Wake::kPoll;
          return RunResult::kYield;
        }
        break;
      case Op::kLoopStart: {
        const double n = pop().number;
        const auto kind = static_cast<LoopKind>(ins.b);
        const double lo = kind == LoopKind::kRepeat ? 0 : 1;
        // The cap the checker enforces on constants, here for computed counts.
        const auto kMax = static_cast<double>(program_.max_loop_iterations);
        if (!WholeIn(n, lo, kMax)) {
          --frame->pc;
          return Fail(c, std::string(kind == LoopKind::kRepeat ? "'repeat' count" : "'while' iteration cap") +
                             " must be a whole number in [" + Num(lo) + ", " + Num(kMax) + "], got " + Num(n));
        }
        locals[ins.a] = number(n);
        if (kind == LoopKind::kWhile) locals[ins.a + 1] = number(n);
        break;
      }
      case Op::kRepeatNext:
        if (locals[ins.a].number <= 0) frame->pc = ins.b;
        else locals[ins.a].number -= 1;
        break;
      case Op::kWhileGuard:
        if (locals[ins.a].number <= 0) {
          --frame->pc;
          return Fail(c, program_.loop_descriptions[static_cast<std::size_t>(ins.b)] + " reached its cap of " +
                             Num(locals[ins.a + 1].number) + " iterations");
        }
        locals[ins.a].number -= 1;
        break;
      case Op::kCommand: {
        const auto& t = program_.commands[static_cast<std::size_t>(ins.a)];
        Command cmd;
        cmd.kind = t.kind;
        cmd.name = t.name;
        cmd.location = program_.locations[static_cast<std::size_t>(frame->pc - 1)];
        cmd.time_s = c.logical_s - start_s_;
        if (t.has_text) cmd.text = pop().text;
        if (t.has_over) cmd.over_s = pop().number;
        if (t.has_value) cmd.value = pop().number;
        const std::size_t n = t.arg_names.size();
        for (std::size_t i = n; i-- > 0;) args_[i] = CommandArg{t.arg_names[i], pop().number, t.arg_dims[i]};
        cmd.value_dim = t.value_dim;
        cmd.args = std::span<const CommandArg>(args_.data(), n);
        if (cmd.kind == CommandKind::kSet && cmd.over_s < 0) {
          --frame->pc;
          return Fail(c, "'over' needs a duration >= 0, got " + Num(cmd.over_s) + " s");
        }
        if (cmd.kind == CommandKind::kLifetime && !(cmd.value > 0)) {
          --frame->pc;
          return Fail(c, "'lifetime' needs a duration > 0, got " + Num(cmd.value) + " s");
        }
        const SinkResult r = sink_.Submit(cmd);
        if (!r.accepted) {
          --frame->pc;
          std::string what(ToString(cmd.kind));
          if (!cmd.name.empty()) what += " " + std::string(cmd.name);
          return Fail(c, what + " was refused: " + std::string(r.reason));
        }
        break;
      }
      case Op::kLog: {
        const auto& t = program_.logs[static_cast<std::size_t>(ins.a)];
        const int n = ins.b;
        text_.clear();
        for (int i = 0; i < n; ++i) {
          const Value& v = c.stack[static_cast<std::size_t>(c.sp - n + i)];
          if (i > 0) text_ += ' ';
          switch (t.types[static_cast<std::size_t>(i)]) {
            case ValueType::kNumber: text_ += FormatQuantity(v.number, t.dims[static_cast<std::size_t>(i)]); break;
            case ValueType::kBool: text_ += v.boolean ? "true" : "false"; break;
            case ValueType::kString: text_ += v.text; break;
          }
        }
        c.sp -= n;
        Command cmd;
        cmd.kind = CommandKind::kLog;
        cmd.text = text_;
        cmd.location = program_.locations[static_cast<std::size_t>(frame->pc - 1)];
        cmd.time_s = c.logical_s - start_s_;
        const SinkResult r = sink_.Submit(cmd);
        if (!r.accepted) {
          --frame->pc;
          return Fail(c, "log was refused: " + std::string(r.reason));
        }
        break;
      }
      case Op::kAssert: {
        const Value message = pop();
        const Value condition = pop();
        if (!condition.boolean) {
          std::string m = std::string(ins.a == 1 ? "requirement failed: " : "assertion failed: ") + std::string(message.text);
          if (ins.b >= 0 && locals[ins.b].number > 0) {
            // The [*] loop stopped at the first module that failed.
            m += " (module[" + Num(locals[ins.b].number) + "])";
          }
          --frame->pc;
          return Fail(c, m);
        }
        break;
      }
      case Op::kAbort:
        text_ = std::string(pop().text);
        return RunResult::kAbort;
      case Op::kResume:
        return RunResult::kResume;
      case Op::kEnd:
        --frame->pc;  // stay on the end, for location()
        return RunResult::kEnd;
    }
  }
}

}  // namespace snake::scripting
