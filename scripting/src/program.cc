#include "snake/scripting/program.h"

#include <cstdio>

namespace snake::scripting {
namespace {

std::string_view OpName(Op op) {
  switch (op) {
    case Op::kConst: return "CONST";
    case Op::kLoadLocal: return "LOAD_LOCAL";
    case Op::kStoreLocal: return "STORE_LOCAL";
    case Op::kLoadGlobal: return "LOAD_GLOBAL";
    case Op::kStoreGlobal: return "STORE_GLOBAL";
    case Op::kPop: return "POP";
    case Op::kTelemetry: return "TELEMETRY";
    case Op::kGaitParameter: return "GAIT_PARAMETER";
    case Op::kGaitName: return "GAIT_NAME";
    case Op::kMissionValue: return "MISSION_VALUE";
    case Op::kCount: return "COUNT";
    case Op::kNegate: return "NEGATE";
    case Op::kNot: return "NOT";
    case Op::kAdd: return "ADD";
    case Op::kSubtract: return "SUBTRACT";
    case Op::kMultiply: return "MULTIPLY";
    case Op::kDivide: return "DIVIDE";
    case Op::kModulo: return "MODULO";
    case Op::kEqual: return "EQUAL";
    case Op::kNotEqual: return "NOT_EQUAL";
    case Op::kLess: return "LESS";
    case Op::kLessEqual: return "LESS_EQUAL";
    case Op::kGreater: return "GREATER";
    case Op::kGreaterEqual: return "GREATER_EQUAL";
    case Op::kBuiltin: return "BUILTIN";
    case Op::kJump: return "JUMP";
    case Op::kJumpIfFalse: return "JUMP_IF_FALSE";
    case Op::kJumpIfTrue: return "JUMP_IF_TRUE";
    case Op::kJumpIfFalseKeep: return "JUMP_IF_FALSE_KEEP";
    case Op::kJumpIfTrueKeep: return "JUMP_IF_TRUE_KEEP";
    case Op::kCall: return "CALL";
    case Op::kReturn: return "RETURN";
    case Op::kWait: return "WAIT";
    case Op::kWaitStart: return "WAIT_START";
    case Op::kWaitCheck: return "WAIT_CHECK";
    case Op::kLoopStart: return "LOOP_START";
    case Op::kRepeatNext: return "REPEAT_NEXT";
    case Op::kWhileGuard: return "WHILE_GUARD";
    case Op::kCommand: return "COMMAND";
    case Op::kLog: return "LOG";
    case Op::kAssert: return "ASSERT";
    case Op::kAbort: return "ABORT";
    case Op::kResume: return "RESUME";
    case Op::kEnd: return "END";
  }
  return "?";
}

}  // namespace

std::string Disassemble(const Program& program) {
  std::string out;
  char line[160];
  for (std::size_t f = 0; f < program.functions.size(); ++f) {
    const auto& fn = program.functions[f];
    std::snprintf(line, sizeof line, "== %s (entry %d, %d params, %d locals, stack %d) ==\n",
                  fn.name.empty() ? "mission body" : fn.name.c_str(), fn.entry, fn.param_count, fn.local_count,
                  fn.stack_needed);
    out += line;
  }
  for (std::size_t i = 0; i < program.code.size(); ++i) {
    const auto& ins = program.code[i];
    const auto& at = program.locations[i];
    std::snprintf(line, sizeof line, "%04zu %4d:%-3d %-18s %d %d %d", i, at.line, at.column,
                  std::string(OpName(ins.op)).c_str(), ins.a, ins.b, ins.c);
    out += line;
    if (ins.op == Op::kConst) {
      const auto& v = program.constants[static_cast<std::size_t>(ins.a)];
      if (v.type == ValueType::kNumber) std::snprintf(line, sizeof line, "  ; %g", v.number);
      else if (v.type == ValueType::kBool) std::snprintf(line, sizeof line, "  ; %s", v.boolean ? "true" : "false");
      else std::snprintf(line, sizeof line, "  ; \"%.*s\"", static_cast<int>(v.text.size()), v.text.data());
      out += line;
    }
    if (ins.op == Op::kCommand) {
      const auto& t = program.commands[static_cast<std::size_t>(ins.a)];
      out.append("  ; ").append(ToString(t.kind));
      if (!t.name.empty()) out.append(" ").append(t.name);
    }
    out += '\n';
  }
  return out;
}

}  // namespace snake::scripting
