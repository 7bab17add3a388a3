#pragma once

#include <cstdint>
#include <deque>
#include <string>
#include <string_view>
#include <vector>

#include "snake/scripting/host.h"
#include "snake/scripting/schema.h"
#include "snake/scripting/token.h"
#include "snake/scripting/units.h"

// A checked, compiled mission: bytecode for a small stack machine (clox's chunk), so that the
// interpreter can stop anywhere (a wait, the end of its step budget) and resume on a later tick.
namespace snake::scripting {

/// A run-time value. Units are checked statically, so a number carries none; strings view the
/// program's own storage (constants, the schema's enum values it copied) or the interpreter's.
struct Value {
  ValueType type = ValueType::kNumber;
  double number = 0.0;
  bool boolean = false;
  std::string_view text;
};

enum class Op : uint8_t {
  kConst,          // a: constant
  kLoadLocal,      // a: slot in the frame
  kStoreLocal,     // a: slot (pops)
  kLoadGlobal,     // a: global (an unset one is a runtime error naming it: b = name string)
  kStoreGlobal,    // a: global (pops)
  kPop,
  kTelemetry,      // a: group, b: field, c: 1 when the module number is on the stack
  kGaitParameter,  // a: string (the parameter's name)
  kGaitName,
  kMissionValue,   // a: MissionValue
  kCount,          // a: group; pushes Count(group)
  kNegate, kNot, kAdd, kSubtract, kMultiply, kDivide, kModulo,
  kEqual, kNotEqual, kLess, kLessEqual, kGreater, kGreaterEqual,
  kBuiltin,        // a: Builtin
  kJump,           // a: target
  kJumpIfFalse,    // a: target (pops)
  kJumpIfTrue,     // a: target (pops)
  kJumpIfFalseKeep,  // a: target (pops only when not jumping): `and`
  kJumpIfTrueKeep,   // `or`
  kCall,           // a: function
  kReturn,
  kWait,           // pops a duration
  kWaitStart,      // a: slot; pops the timeout and stores the deadline there
  kWaitCheck,      // a: slot, b: target on timeout, c: loop target (yields until the next tick)
  kLoopStart,      // a: slot, b: LoopKind; pops the count or cap and checks it
  kRepeatNext,     // a: slot, b: exit target
  kWhileGuard,     // a: slot, b: the while's LoopInfo (a cap reached is a runtime error)
  kCommand,        // a: CommandTemplate (its arguments are on the stack)
  kLog,            // a: LogTemplate
  kAssert,         // a: 1 for require, b: module slot of a [*] condition or -1 (pops message, condition)
  kAbort,          // pops the message
  kResume,
  kEnd,            // end of the mission body or a handler
};

enum class MissionValue : uint8_t { kElapsed, kReason, kEventModule, kEventKind, kName };
enum class Builtin : uint8_t { kAbs, kMin, kMax, kClamp, kSqrt, kSin, kCos, kFloor, kRound };
enum class LoopKind : uint8_t { kRepeat, kWhile };

struct Instruction {
  Op op = Op::kEnd;
  int32_t a = 0;
  int32_t b = 0;
  int32_t c = 0;
};

struct CommandTemplate {
  CommandKind kind = CommandKind::kStop;
  std::string_view name;                   // program string
  std::vector<std::string_view> arg_names; // its arguments, pushed in this order
  std::vector<Dim> arg_dims;               // and their units
  Dim value_dim;                           // kSet: the value's unit
  bool has_value = false;                  // kSet, kLifetime: one value (after the args)
  bool has_over = false;                   // kSet ... over: the ramp time (last)
  bool has_text = false;                   // kLog, kMark: the text
};

struct LogTemplate {
  std::vector<ValueType> types;  // per argument
  std::vector<Dim> dims;
};

struct Function {
  std::string name;  // "" for the mission body; "on abort", "on fault any", or the procedure
  int entry = 0;
  int param_count = 0;
  int local_count = 0;   // slots, parameters included
  int stack_needed = 0;  // locals plus the deepest expression
};

struct FaultHandler {
  int function = -1;
  int kind = -1;    // index into fault_kinds, or -1 for `any`
  int module = 0;   // module number, or 0 for every module
};

struct Program {
  std::string name;  // from the header, or ""
  double timeout_s = 0.0;  // 0: none
  int64_t max_loop_iterations = 1'000'000;  // CompileOptions'; computed counts are checked against it
  std::vector<Instruction> code;
  std::vector<SourceLocation> locations;  // one per instruction
  std::vector<Value> constants;
  std::deque<std::string> strings;  // stable storage for every view in the program
  std::vector<Function> functions;  // [0] is the mission body
  std::vector<CommandTemplate> commands;
  std::vector<LogTemplate> logs;
  std::vector<std::string_view> global_names;
  int abort_handler = -1;
  int timeout_handler = -1;
  std::vector<FaultHandler> fault_handlers;
  std::vector<std::string_view> fault_kinds;  // the schema's, copied
  /// The schema's telemetry, per [group][field], as the interpreter needs it.
  struct TelemetryFieldInfo {
    std::string_view path;  // "module.temperature"
    ValueType type = ValueType::kNumber;
    Dim dim;
    std::vector<std::string_view> enum_values;
  };
  std::vector<std::vector<TelemetryFieldInfo>> telemetry;
  std::vector<std::string_view> telemetry_groups;
  std::vector<std::string_view> gait_names;
  std::vector<std::string> loop_descriptions;  // "while at 12:3 (max 100)"

  std::string_view Intern(std::string_view text) {
    strings.emplace_back(text);
    return strings.back();
  }
};

/// A readable listing of the bytecode (clox's debug.c), for tests and `snakectl check --dump`.
std::string Disassemble(const Program& program);

}  // namespace snake::scripting
