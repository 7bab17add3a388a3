#include "snake/scripting/compiler.h"

#include <cmath>
#include <cstdio>
#include <algorithm>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <unordered_map>

#include "snake/scripting/parser.h"

// The static checker and the code generator are one walk over the tree: every check happens
// before any code exists for the daemon to run, and a mission with any diagnostic gets none.
namespace snake::scripting {
namespace {

using ast::Expr;
using ast::Stmt;

std::string Num(double v) { return FormatNumber(v); }

std::string Where(const SourceLocation& at) { return std::to_string(at.line) + ":" + std::to_string(at.column); }

/// What the checker knows of an expression. `valid` false is a poisoned value: an error was
/// already reported inside it, so nothing more is said about it (no cascades).
struct StaticType {
  ValueType type = ValueType::kNumber;
  Dim dim;
  bool valid = true;
  bool constant = false;  // numbers only: the value is known (loop caps, timeouts, ranges)
  double value = 0.0;
  std::optional<std::string_view> constant_text;            // a string literal
  const std::vector<std::string>* enum_values = nullptr;   // a string telemetry field
  std::string_view enum_field;                             // its path, for messages
  bool transient = false;  // event.reason / event.kind: views that change with the next event
};

/// Where an expression starts (a Binary node sits at its operator, for runtime errors; the
/// checker's "needs a number in s" errors point at the whole expression's start).
SourceLocation Start(const Expr& e) {
  if (const auto* b = std::get_if<ast::Binary>(&e.node)) return Start(*b->lhs);
  return e.location;
}

StaticType Poison() {
  StaticType t;
  t.valid = false;
  return t;
}
StaticType Number(Dim dim) {
  StaticType t;
  t.dim = dim;
  return t;
}
StaticType OfType(ValueType type) {
  StaticType t;
  t.type = type;
  return t;
}

std::string Describe(const StaticType& t) {
  switch (t.type) {
    case ValueType::kBool: return "a bool";
    case ValueType::kString: return "a string";
    case ValueType::kNumber: return t.dim.dimensionless() ? "a plain number" : "a number in " + ToString(t.dim);
  }
  return "?";
}

bool SameType(const StaticType& a, const StaticType& b) {
  return a.type == b.type && (a.type != ValueType::kNumber || a.dim == b.dim);
}

struct Variable {
  std::string_view name;
  SourceLocation location;
  bool global = false;
  int slot = 0;
  StaticType type;
};

/// What a run of statements does to the gait in force, for the checker's flow analysis: leaves it,
/// sets a known one (-1: none, after stop/release), or leaves it unknown.
struct GaitEffect {
  enum Kind : uint8_t { kUnchanged, kKnown, kUnknown } kind = kUnchanged;
  int gait = -1;
  friend bool operator==(const GaitEffect&, const GaitEffect&) = default;
};

GaitEffect Then(const GaitEffect& first, const GaitEffect& second) {
  return second.kind == GaitEffect::kUnchanged ? first : second;
}
GaitEffect Merge(const GaitEffect& a, const GaitEffect& b) {
  return a == b ? a : GaitEffect{GaitEffect::kUnknown, -1};
}

struct ProcedureInfo {
  const ast::Procedure* node = nullptr;
  GaitEffect effect;  // what calling it does to the gait in force
  int declaration = -1;  // index in ast::Mission::procedures
  int function = -1;
  std::vector<StaticType> params;
};

enum class Context : uint8_t { kBody, kProcedure, kAbortHandler, kTimeoutHandler, kFaultHandler };

/// The wildcard of a require/assert condition: `module[*]` binds this slot, for one group.
struct Wildcard {
  int slot = -1;
  int group = -1;
  bool used = false;
};

class Compiler {
 public:
  Compiler(const Schema& schema, const CompileOptions& options, Program& program,
           std::vector<Diagnostic>& diagnostics)
      : schema_(schema), options_(options), p_(program), diagnostics_(diagnostics) {}

  void CompileMission(const ast::Mission& mission);

 private:
  // --- diagnostics ---------------------------------------------------------------------------
  void Error(const SourceLocation& at, std::string message) {
    diagnostics_.push_back({Severity::kError, at, std::move(message)});
  }

  // --- code ----------------------------------------------------------------------------------
  int Emit(Op op, const SourceLocation& at, int32_t a = 0, int32_t b = 0, int32_t c = 0) {
    p_.code.push_back({op, a, b, c});
    p_.locations.push_back(at);
    Track(op, b, c);
    return static_cast<int>(p_.code.size()) - 1;
  }
  int Here() const { return static_cast<int>(p_.code.size()); }
  void PatchA(int at, int target) { p_.code[static_cast<std::size_t>(at)].a = target; }
  void PatchB(int at, int target) { p_.code[static_cast<std::size_t>(at)].b = target; }
  int Constant(Value v) {
    p_.constants.push_back(v);
    return static_cast<int>(p_.constants.size()) - 1;
  }
  int NumberConstant(double v) { return Constant(Value{ValueType::kNumber, v, false, {}}); }
  int StringId(std::string_view text) { return Constant(Value{ValueType::kString, 0, false, p_.Intern(text)}); }

  // The operand stack's depth as the code runs, so each function states the stack it needs.
  void Track(Op op, int32_t b, int32_t c) {
    int delta = 0;
    switch (op) {
      case Op::kConst: case Op::kLoadLocal: case Op::kLoadGlobal: case Op::kGaitName:
      case Op::kGaitParameter: case Op::kMissionValue: case Op::kCount: delta = 1; break;
      case Op::kTelemetry: delta = c == 1 ? 0 : 1; break;
      case Op::kStoreLocal: case Op::kStoreGlobal: case Op::kPop: case Op::kJumpIfFalse:
      case Op::kJumpIfTrue: case Op::kJumpIfFalseKeep: case Op::kJumpIfTrueKeep: case Op::kWait:
      case Op::kWaitStart: case Op::kLoopStart: case Op::kAbort: delta = -1; break;
      case Op::kAdd: case Op::kSubtract: case Op::kMultiply: case Op::kDivide: case Op::kModulo:
      case Op::kEqual: case Op::kNotEqual: case Op::kLess: case Op::kLessEqual: case Op::kGreater:
      case Op::kGreaterEqual: delta = -1; break;
      case Op::kBuiltin: delta = 1 - b; break;
      case Op::kCall: case Op::kCommand: case Op::kLog: delta = -b; break;
      case Op::kAssert: delta = -2; break;
      default: break;
    }
    depth_ += delta;
    if (depth_ > max_depth_) max_depth_ = depth_;
  }

  // --- scopes --------------------------------------------------------------------------------
  int NewSlot() { return next_slot_++; }
  const Variable* Lookup(std::string_view name) const {
    for (auto s = scopes_.rbegin(); s != scopes_.rend(); ++s)
      for (const auto& v : *s)
        if (v.name == name) return &v;
    for (const auto& v : globals_)
      if (v.name == name) return &v;
    return nullptr;
  }
  bool AtGlobalScope() const { return context_ == Context::kBody && scopes_.size() == 1; }

  void BeginFunction(std::string name, int param_count, Context context) {
    Function f;
    f.name = std::move(name);
    f.entry = Here();
    f.param_count = param_count;
    p_.functions.push_back(f);
    function_ = static_cast<int>(p_.functions.size()) - 1;
    context_ = context;
    next_slot_ = 0;
    depth_ = 0;
    max_depth_ = 0;
    scopes_.clear();
    scopes_.emplace_back();
    flow_gait_ = -1;
    flow_gait_known_ = context == Context::kBody;  // the body starts with no gait of its own
  }
  void EndFunction(const SourceLocation& at) {
    Emit(context_ == Context::kProcedure ? Op::kReturn : Op::kEnd, at);
    auto& f = p_.functions[static_cast<std::size_t>(function_)];
    f.local_count = next_slot_;
    f.stack_needed = next_slot_ + max_depth_ + 1;
  }

  // --- schema lookups ------------------------------------------------------------------------
  int FindGait(std::string_view name) const {
    for (std::size_t i = 0; i < schema_.gaits.size(); ++i)
      if (schema_.gaits[i].name == name) return static_cast<int>(i);
    return -1;
  }
  static const ParameterSpec* FindParameter(const std::vector<ParameterSpec>& list, std::string_view name) {
    for (const auto& spec : list)
      if (spec.name == name) return &spec;
    return nullptr;
  }
  static std::string Names(const std::vector<ParameterSpec>& list) {
    std::string out;
    for (const auto& spec : list) out += (out.empty() ? "" : ", ") + spec.name;
    return out.empty() ? "none" : out;
  }
  std::string GaitNames() const {
    std::string out;
    for (const auto& g : schema_.gaits) out += (out.empty() ? "" : ", ") + g.name;
    return out;
  }
  /// The parameter `name` of the gait in force here, or of any gait when the flow does not
  /// know which (then every gait that has it must agree on its unit, or the use is an error).
  std::optional<ParameterSpec> GaitParameter(std::string_view name, const SourceLocation& at, std::string_view what) {
    if (flow_gait_known_ && flow_gait_ >= 0) {
      const auto& gait = schema_.gaits[static_cast<std::size_t>(flow_gait_)];
      if (const auto* spec = FindParameter(gait.parameters, name)) return *spec;
      Error(at, std::string(what) + ": gait " + gait.name + " has no parameter '" + std::string(name) +
                    "'; its parameters are " + Names(gait.parameters));
      return std::nullopt;
    }
    std::optional<ParameterSpec> found;
    std::string first_gait;
    for (const auto& gait : schema_.gaits) {
      const auto* spec = FindParameter(gait.parameters, name);
      if (spec == nullptr) continue;
      if (!found) {
        found = *spec;
        first_gait = gait.name;
      } else if (!(found->dim == spec->dim)) {
        Error(at, std::string(what) + ": '" + std::string(name) + "' is in " + ToString(found->dim) + " in gait " +
                      first_gait + " but in " + ToString(spec->dim) + " in gait " + gait.name +
                      "; select a gait first in this block so the unit is known");
        return std::nullopt;
      } else {
        // Ranges differ between gaits: only the gait in force can bound the value (at run time).
        found->min = -std::numeric_limits<double>::infinity();
        found->max = std::numeric_limits<double>::infinity();
      }
    }
    if (!found) Error(at, std::string(what) + ": no gait has a parameter '" + std::string(name) + "'");
    return found;
  }

  /// Compiles `value` for gait parameter `name` (set, compliance rho): against the gait in force,
  /// or, where the flow does not know the gait, against every gait that has the parameter: the
  /// value must then be in one of their units, and the command carries its unit so that the
  /// sink checks it against the gait actually running. Returns the value's unit.
  std::optional<Dim> CompileGaitValue(std::string_view name, const SourceLocation& at, const std::string& what,
                                      const Expr& value, bool rho) {
    if (flow_gait_known_ && flow_gait_ >= 0) {
      const auto spec = GaitParameter(name, at, what);
      if (!spec) {
        CompileExpr(value);
        return std::nullopt;
      }
      const StaticType t = Expect(value, spec->dim, what);
      if (!rho) CheckRange(t, *spec, value.location, what);
      return spec->dim;
    }
    std::vector<Dim> candidates;
    std::string units;
    for (const auto& gait : schema_.gaits) {
      const auto* spec = FindParameter(gait.parameters, name);
      if (spec == nullptr) continue;
      if (std::find(candidates.begin(), candidates.end(), spec->dim) != candidates.end()) continue;
      candidates.push_back(spec->dim);
      units += (units.empty() ? "" : " or ") + ToString(spec->dim);
    }
    if (candidates.empty()) {
      Error(at, what + ": no gait has a parameter '" + std::string(name) + "'");
      CompileExpr(value);
      return std::nullopt;
    }
    if (candidates.size() == 1) {
      Expect(value, candidates[0], what);
      return candidates[0];
    }
    const StaticType t = CompileExpr(value);
    if (!t.valid) return std::nullopt;
    if (t.type != ValueType::kNumber || std::find(candidates.begin(), candidates.end(), t.dim) == candidates.end()) {
      Error(value.location, what + " needs a number in " + units + " (it depends on the gait), got " + Describe(t));
      return std::nullopt;
    }
    return t.dim;
  }

  // --- expressions ---------------------------------------------------------------------------
  StaticType CompileExpr(const Expr& e);
  StaticType CompilePath(const Expr& e, const ast::Path& path);
  StaticType CompileBinary(const Expr& e, const ast::Binary& b);
  StaticType CompileCall(const Expr& e, const ast::Call& call);
  /// Compiles `e` and reports an error unless it is a number in `dim` (context names the use).
  StaticType Expect(const Expr& e, Dim dim, std::string_view context);
  StaticType ExpectType(const Expr& e, ValueType type, std::string_view context);
  void CheckRange(const StaticType& t, const ParameterSpec& spec, const SourceLocation& at, std::string_view what);

  // --- statements ----------------------------------------------------------------------------
  /// Returns true when the statement never completes normally (abort, return, resume).
  bool CompileStmt(const Stmt& s);
  bool CompileBlock(const ast::Block& block);
  bool CompileStatements(const std::vector<ast::StmtPtr>& statements, bool top_level);
  void CompileNamedArgs(const std::vector<ast::NamedArg>& args, CommandTemplate& tmpl,
                        const std::function<std::optional<ParameterSpec>(const ast::NamedArg&)>& spec_of,
                        std::string_view what);
  void CompileAssert(const Stmt& s, const ast::Assert& a);
  /// "what: 'name' is given twice" when args[i] repeats an earlier argument's name.
  void CheckGivenOnce(const std::vector<ast::NamedArg>& args, std::size_t i, std::string_view what) {
    for (std::size_t j = 0; j < i; ++j)
      if (args[j].name == args[i].name)
        Error(args[i].location, std::string(what) + ": '" + std::string(args[i].name) + "' is given twice");
  }
  void EmitCommand(CommandTemplate tmpl, int pushed, const SourceLocation& at) {
    p_.commands.push_back(std::move(tmpl));
    Emit(Op::kCommand, at, static_cast<int32_t>(p_.commands.size()) - 1, pushed);
  }
  int CheckedCount(const StaticType& t, const SourceLocation& at, std::string_view what, int64_t minimum);

  void DeclareProcedures(const ast::Mission& mission);
  /// The gait effect of calling `name` (memoised; recursion and `return` make it unknown).
  GaitEffect ProcedureEffect(std::string_view name);
  GaitEffect BlockEffect(const std::vector<ast::StmtPtr>& statements);
  /// A loop body runs again after itself: unless it leaves the gait as it found it, the body is
  /// checked with the gait unknown.
  void LoopEntryFlow(const ast::Block& body) {
    const GaitEffect effect = BlockEffect(body.statements);
    const bool same = effect.kind == GaitEffect::kUnchanged ||
                      (effect.kind == GaitEffect::kKnown && flow_gait_known_ && effect.gait == flow_gait_);
    if (!same) flow_gait_known_ = false;
  }
  std::unordered_map<std::string_view, int> effect_state_;  // 1: in progress, 2: done
  void CompileProcedure(ProcedureInfo& info);
  void CompileHandlers(const ast::Mission& mission);

  const Schema& schema_;
  const CompileOptions& options_;
  Program& p_;
  std::vector<Diagnostic>& diagnostics_;

  std::unordered_map<std::string_view, ProcedureInfo> procedures_;
  std::vector<Variable> globals_;
  std::vector<std::vector<Variable>> scopes_;
  int function_ = 0;
  Context context_ = Context::kBody;
  int next_slot_ = 0;
  int depth_ = 0;
  int max_depth_ = 0;
  Wildcard* wildcard_ = nullptr;
  // The gait in force along the current path of the code (flow_gait_known_ false: unknown).
  int flow_gait_ = -1;
  bool flow_gait_known_ = false;
  std::vector<std::string> gait_name_values_;
  std::vector<int> call_sites_;  // kCall instructions, whose a is a procedure's declaration index
};

// ---------------------------------------------------------------------------------------------

StaticType Compiler::Expect(const Expr& e, Dim dim, std::string_view context) {
  StaticType t = CompileExpr(e);
  if (!t.valid) return t;
  if (t.type != ValueType::kNumber || !(t.dim == dim)) {
    std::string hint;
    if (t.type == ValueType::kNumber && t.dim.dimensionless() && !dim.dimensionless())
      hint = "; write the unit, e.g. " + (t.constant ? Num(t.value) : std::string("2")) +
             (dim == dims::kTime ? "s" : dim == dims::kAngle ? "rad" : "<unit>");
    Error(Start(e), std::string(context) + " needs a number in " + ToString(dim) + ", got " + Describe(t) + hint);
    return Poison();
  }
  return t;
}

StaticType Compiler::ExpectType(const Expr& e, ValueType type, std::string_view context) {
  StaticType t = CompileExpr(e);
  if (!t.valid) return t;
  if (t.type != type) {
    Error(Start(e), std::string(context) + " needs " + Describe(OfType(type)) + ", got " + Describe(t));
    return Poison();
  }
  return t;
}

void Compiler::CheckRange(const StaticType& t, const ParameterSpec& spec, const SourceLocation& at, std::string_view what) {
  if (!t.valid || !t.constant) return;
  if (t.value < spec.min || t.value > spec.max)
    Error(at, std::string(what) + " = " + FormatQuantity(t.value, spec.dim) + " is outside its range [" +
                  FormatQuantity(spec.min, spec.dim) + ", " + FormatQuantity(spec.max, spec.dim) + "]");
}

StaticType Compiler::CompileExpr(const Expr& e) {
  return std::visit(
      [&](const auto& node) -> StaticType {
        using T = std::decay_t<decltype(node)>;
        if constexpr (std::is_same_v<T, ast::NumberLiteral>) {
          std::string why;
          const auto unit = ParseUnit(node.unit, &why);
          if (!unit) {
            Error(e.location, why);
            return Poison();
          }
          StaticType t = Number(unit->dim);
          t.constant = true;
          t.value = node.value * unit->scale;
          if (!std::isfinite(t.value)) {
            Error(e.location, "number is too large");
            return Poison();
          }
          Emit(Op::kConst, e.location, NumberConstant(t.value));
          return t;
        } else if constexpr (std::is_same_v<T, ast::BoolLiteral>) {
          Emit(Op::kConst, e.location, Constant(Value{ValueType::kBool, 0, node.value, {}}));
          return OfType(ValueType::kBool);
        } else if constexpr (std::is_same_v<T, ast::StringLiteral>) {
          const int id = StringId(node.value);
          Emit(Op::kConst, e.location, id);
          StaticType t = OfType(ValueType::kString);
          t.constant_text = p_.constants[static_cast<std::size_t>(id)].text;
          return t;
        } else if constexpr (std::is_same_v<T, ast::Path>) {
          return CompilePath(e, node);
        } else if constexpr (std::is_same_v<T, ast::Unary>) {
          StaticType t = CompileExpr(*node.operand);
          if (!t.valid) return t;
          if (node.op == TokenKind::kNot) {
            if (t.type != ValueType::kBool) {
              Error(e.location, "'not' needs a bool, got " + Describe(t));
              return Poison();
            }
            Emit(Op::kNot, e.location);
            return OfType(ValueType::kBool);
          }
          if (t.type != ValueType::kNumber) {
            Error(e.location, "'-' needs a number, got " + Describe(t));
            return Poison();
          }
          Emit(Op::kNegate, e.location);
          t.value = -t.value;
          return t;
        } else if constexpr (std::is_same_v<T, ast::Binary>) {
          return CompileBinary(e, node);
        } else {
          return CompileCall(e, node);
        }
      },
      e.node);
}

StaticType Compiler::CompileBinary(const Expr& e, const ast::Binary& b) {
  const TokenKind op = b.op;
  if (op == TokenKind::kAnd || op == TokenKind::kOr) {
    const StaticType lhs = ExpectType(*b.lhs, ValueType::kBool, op == TokenKind::kAnd ? "'and'" : "'or'");
    const int jump = Emit(op == TokenKind::kAnd ? Op::kJumpIfFalseKeep : Op::kJumpIfTrueKeep, e.location);
    const StaticType rhs = ExpectType(*b.rhs, ValueType::kBool, op == TokenKind::kAnd ? "'and'" : "'or'");
    PatchA(jump, Here());
    if (!lhs.valid || !rhs.valid) return Poison();
    return OfType(ValueType::kBool);
  }
  const StaticType lhs = CompileExpr(*b.lhs);
  const StaticType rhs = CompileExpr(*b.rhs);
  if (!lhs.valid || !rhs.valid) return Poison();
  const std::string sym(ToString(op));
  auto numbers = [&]() {
    if (lhs.type == ValueType::kNumber && rhs.type == ValueType::kNumber) return true;
    Error(e.location, "'" + sym + "' needs numbers, got " + Describe(lhs) + " and " + Describe(rhs));
    return false;
  };
  switch (op) {
    case TokenKind::kPlus:
    case TokenKind::kMinus:
    case TokenKind::kPercent: {
      if (!numbers()) return Poison();
      if (!(lhs.dim == rhs.dim)) {
        Error(e.location, std::string(op == TokenKind::kPlus ? "cannot add " : op == TokenKind::kMinus ? "cannot subtract " : "cannot take the remainder of ") +
                              ToString(lhs.dim) + (op == TokenKind::kPlus ? " and " : op == TokenKind::kMinus ? " and " : " by ") + ToString(rhs.dim));
        return Poison();
      }
      Emit(op == TokenKind::kPlus ? Op::kAdd : op == TokenKind::kMinus ? Op::kSubtract : Op::kModulo, e.location);
      StaticType t = Number(lhs.dim);
      if (lhs.constant && rhs.constant && op != TokenKind::kPercent) {
        t.constant = true;
        t.value = op == TokenKind::kPlus ? lhs.value + rhs.value : lhs.value - rhs.value;
      }
      return t;
    }
    case TokenKind::kStar:
    case TokenKind::kSlash: {
      if (!numbers()) return Poison();
      Emit(op == TokenKind::kStar ? Op::kMultiply : Op::kDivide, e.location);
      StaticType t = Number(op == TokenKind::kStar ? lhs.dim * rhs.dim : lhs.dim / rhs.dim);
      if (!WithinPowers(lhs.dim) || !WithinPowers(rhs.dim) || !WithinPowers(t.dim)) {
        Error(e.location, "the unit's powers grow beyond " + std::to_string(kMaxPower));
        return Poison();
      }
      if (lhs.constant && rhs.constant && (op == TokenKind::kStar || rhs.value != 0.0)) {
        t.constant = true;
        t.value = op == TokenKind::kStar ? lhs.value * rhs.value : lhs.value / rhs.value;
      }
      if (op == TokenKind::kSlash && rhs.constant && rhs.value == 0.0) {
        Error(b.rhs->location, "division by zero");
        return Poison();
      }
      return t;
    }
    case TokenKind::kLess:
    case TokenKind::kLessEqual:
    case TokenKind::kGreater:
    case TokenKind::kGreaterEqual: {
      if (!numbers()) return Poison();
      if (!(lhs.dim == rhs.dim)) {
        Error(e.location, "cannot compare " + ToString(lhs.dim) + " with " + ToString(rhs.dim));
        return Poison();
      }
      Emit(op == TokenKind::kLess ? Op::kLess : op == TokenKind::kLessEqual ? Op::kLessEqual
           : op == TokenKind::kGreater ? Op::kGreater : Op::kGreaterEqual, e.location);
      return OfType(ValueType::kBool);
    }
    case TokenKind::kEqualEqual:
    case TokenKind::kBangEqual: {
      if (!SameType(lhs, rhs)) {
        Error(e.location, "cannot compare " + Describe(lhs) + " with " + Describe(rhs));
        return Poison();
      }
      // A string telemetry field compared with a literal: the literal must be one it can take.
      const StaticType* field = lhs.enum_values != nullptr ? &lhs : rhs.enum_values != nullptr ? &rhs : nullptr;
      const StaticType* literal = lhs.constant_text ? &lhs : rhs.constant_text ? &rhs : nullptr;
      if (field != nullptr && literal != nullptr) {
        bool known = false;
        std::string values;
        for (const auto& v : *field->enum_values) {
          known = known || v == *literal->constant_text;
          values += (values.empty() ? "" : ", ") + v;
        }
        if (!known) {
          Error(e.location, "\"" + std::string(*literal->constant_text) + "\" is not a value " +
                                std::string(field->enum_field) + " can take (" + values + ")");
          return Poison();
        }
      }
      Emit(op == TokenKind::kEqualEqual ? Op::kEqual : Op::kNotEqual, e.location);
      return OfType(ValueType::kBool);
    }
    default:
      Error(e.location, "unexpected operator '" + sym + "'");
      return Poison();
  }
}

StaticType Compiler::CompileCall(const Expr& e, const ast::Call& call) {
  struct Info {
    std::string_view name;
    Builtin id;
    int arity;
  };
  static constexpr Info kBuiltins[] = {
      {"abs", Builtin::kAbs, 1},   {"min", Builtin::kMin, 2},   {"max", Builtin::kMax, 2},
      {"clamp", Builtin::kClamp, 3}, {"sqrt", Builtin::kSqrt, 1}, {"sin", Builtin::kSin, 1},
      {"cos", Builtin::kCos, 1},   {"floor", Builtin::kFloor, 1}, {"round", Builtin::kRound, 1},
  };
  const Info* info = nullptr;
  for (const auto& b : kBuiltins)
    if (b.name == call.callee) info = &b;
  if (info == nullptr) {
    if (procedures_.count(call.callee) != 0)
      Error(e.location, "procedure '" + std::string(call.callee) + "' has no value; call it as a statement");
    else
      Error(e.location, "unknown function '" + std::string(call.callee) +
                            "'; functions are abs, min, max, clamp, sqrt, sin, cos, floor, round");
    return Poison();
  }
  if (static_cast<int>(call.args.size()) != info->arity) {
    Error(e.location, std::string(info->name) + "() takes " + std::to_string(info->arity) + " argument" +
                          (info->arity == 1 ? "" : "s") + ", got " + std::to_string(call.args.size()));
    return Poison();
  }
  std::vector<StaticType> args;
  bool ok = true;
  for (const auto& a : call.args) {
    args.push_back(CompileExpr(*a));
    ok = ok && args.back().valid;
  }
  if (!ok) return Poison();
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i].type != ValueType::kNumber) {
      Error(call.args[i]->location, std::string(info->name) + "() needs numbers, got " + Describe(args[i]));
      return Poison();
    }
    if (i > 0 && !(args[i].dim == args[0].dim)) {
      Error(call.args[i]->location, std::string(info->name) + "() needs its arguments in one unit, got " +
                                        ToString(args[0].dim) + " and " + ToString(args[i].dim));
      return Poison();
    }
  }
  Dim result = args[0].dim;
  switch (info->id) {
    case Builtin::kSqrt: {
      for (auto ex : args[0].dim.exponent)
        if (ex % 2 != 0) {
          Error(e.location, "sqrt() of " + ToString(args[0].dim) + " has no unit");
          return Poison();
        }
      for (auto& ex : result.exponent) ex = static_cast<int8_t>(ex / 2);
      break;
    }
    case Builtin::kSin:
    case Builtin::kCos:
      if (!(args[0].dim == dims::kAngle) && !args[0].dim.dimensionless()) {
        Error(e.location, std::string(info->name) + "() needs an angle, got " + Describe(args[0]));
        return Poison();
      }
      result = dims::kNone;
      break;
    case Builtin::kFloor:
    case Builtin::kRound:
      if (!args[0].dim.dimensionless()) {
        Error(e.location, std::string(info->name) + "() needs a plain number, got " + Describe(args[0]) +
                              "; divide by the unit first, e.g. round(t / 1s)");
        return Poison();
      }
      break;
    default: break;
  }
  Emit(Op::kBuiltin, e.location, static_cast<int32_t>(info->id), info->arity);
  return Number(result);
}

StaticType Compiler::CompilePath(const Expr& e, const ast::Path& path) {
  const auto& root = path.segments.front();
  const std::string full = [&] {
    std::string s;
    for (const auto& seg : path.segments) {
      s += (s.empty() ? "" : ".") + std::string(seg.name);
      if (seg.wildcard) s += "[*]";
      else if (seg.index) s += "[...]";
    }
    return s;
  }();
  auto no_index = [&](const ast::PathSegment& seg) {
    if (seg.index || seg.wildcard) {
      Error(seg.location, "'" + std::string(seg.name) + "' cannot be indexed");
      return false;
    }
    return true;
  };
  for (std::size_t i = 1; i < path.segments.size(); ++i)
    if (!no_index(path.segments[i])) return Poison();

  if (path.segments.size() == 1 && !root.index && !root.wildcard) {
    if (const Variable* v = Lookup(root.name)) {
      Emit(v->global ? Op::kLoadGlobal : Op::kLoadLocal, e.location, v->slot,
           v->global ? StringId(v->name) : 0);
      StaticType t = v->type;
      t.constant = false;
      t.constant_text.reset();  // the variable may have been assigned since
      t.enum_values = nullptr;
      return t;
    }
  }
  const std::string_view group = root.name;
  // The language's own groups.
  if (group == "gait" || group == "mission" || group == "event") {
    if (!no_index(root)) return Poison();
    if (path.segments.size() != 2) {
      Error(e.location, "'" + std::string(group) + "' is a group; name one of its fields, e.g. " +
                            (group == "gait" ? "gait.name" : group == "mission" ? "mission.elapsed" : "event.reason"));
      return Poison();
    }
    const std::string_view field = path.segments[1].name;
    const SourceLocation& at = path.segments[1].location;
    if (group == "gait") {
      if (field == "name") {
        Emit(Op::kGaitName, e.location);
        StaticType t = OfType(ValueType::kString);
        t.enum_field = "gait.name";
        t.enum_values = &gait_name_values_;  // the schema's gaits and none
        return t;
      }
      const auto spec = GaitParameter(field, at, "gait." + std::string(field));
      if (!spec) return Poison();
      Emit(Op::kGaitParameter, e.location, StringId(field));
      return Number(spec->dim);
    }
    if (group == "mission") {
      if (field == "elapsed") {
        Emit(Op::kMissionValue, e.location, static_cast<int32_t>(MissionValue::kElapsed));
        return Number(dims::kTime);
      }
      if (field == "name") {
        Emit(Op::kMissionValue, e.location, static_cast<int32_t>(MissionValue::kName));
        return OfType(ValueType::kString);
      }
      Error(at, "unknown field 'mission." + std::string(field) + "'; mission has elapsed, name");
      return Poison();
    }
    // event.*: set only while a handler runs.
    const bool in_handler = context_ == Context::kAbortHandler || context_ == Context::kTimeoutHandler ||
                            context_ == Context::kFaultHandler;
    if (field == "reason") {
      if (!in_handler) {
        Error(e.location, "event.reason is only set inside 'on abort', 'on timeout' and 'on fault' handlers");
        return Poison();
      }
      Emit(Op::kMissionValue, e.location, static_cast<int32_t>(MissionValue::kReason));
      StaticType t = OfType(ValueType::kString);
      t.transient = true;
      return t;
    }
    if (field == "module" || field == "kind") {
      if (context_ != Context::kFaultHandler) {
        Error(e.location, "event." + std::string(field) + " is only set inside an 'on fault' handler");
        return Poison();
      }
      Emit(Op::kMissionValue, e.location,
           static_cast<int32_t>(field == "module" ? MissionValue::kEventModule : MissionValue::kEventKind));
      if (field == "module") return Number(dims::kNone);
      StaticType t = OfType(ValueType::kString);
      t.transient = true;
      return t;
    }
    Error(at, "unknown field 'event." + std::string(field) + "'; event has reason, module, kind");
    return Poison();
  }
  int g = -1;
  for (std::size_t i = 0; i < schema_.telemetry.size(); ++i)
    if (schema_.telemetry[i].name == group) g = static_cast<int>(i);
  if (g < 0) {
    if (path.segments.size() == 1 && !root.index && !root.wildcard) {
      if (procedures_.count(group) != 0)
        Error(e.location, "'" + std::string(group) + "' is a procedure, not a value");
      else
        Error(e.location, "unknown name '" + std::string(group) + "'");
    } else {
      std::string groups = "gait, mission, event";
      for (const auto& tg : schema_.telemetry) groups += ", " + tg.name;
      Error(e.location, "unknown telemetry '" + full + "'; the groups are " + groups);
    }
    return Poison();
  }
  const auto& tg = schema_.telemetry[static_cast<std::size_t>(g)];
  if (path.segments.size() != 2) {
    std::string fields;
    for (const auto& f : tg.fields) fields += (fields.empty() ? "" : ", ") + f.name;
    Error(e.location, "'" + full + "' needs exactly one field of " + tg.name + ": " + fields);
    return Poison();
  }
  int f = -1;
  for (std::size_t i = 0; i < tg.fields.size(); ++i)
    if (tg.fields[i].name == path.segments[1].name) f = static_cast<int>(i);
  if (f < 0) {
    std::string fields;
    for (const auto& fd : tg.fields) fields += (fields.empty() ? "" : ", ") + fd.name;
    Error(path.segments[1].location, "unknown field '" + std::string(path.segments[1].name) + "' of " + tg.name +
                                         "; its fields are " + fields);
    return Poison();
  }
  const auto& field = tg.fields[static_cast<std::size_t>(f)];
  int indexed = 0;
  if (tg.indexed) {
    if (root.wildcard) {
      if (wildcard_ == nullptr) {
        Error(root.location, "'" + tg.name + "[*]' is only allowed in a require or assert condition");
        return Poison();
      }
      if (wildcard_->group >= 0 && wildcard_->group != g) {
        Error(root.location, "one condition can range over one group's [*] only");
        return Poison();
      }
      wildcard_->group = g;
      wildcard_->used = true;
      Emit(Op::kLoadLocal, root.location, wildcard_->slot);
    } else if (root.index) {
      const StaticType index = Expect(*root.index, dims::kNone, "a module number");
      if (!index.valid) return Poison();
      if (index.constant && (index.value < 1 || index.value != std::floor(index.value))) {
        Error(root.index->location, tg.name + " numbers start at 1; got " + Num(index.value));
        return Poison();
      }
    } else {
      Error(root.location, "'" + tg.name + "' needs a number: " + tg.name + "[1]." + field.name + ", or " +
                               tg.name + "[*] in a require/assert");
      return Poison();
    }
    indexed = 1;
  } else if (!no_index(root)) {
    return Poison();
  }
  Emit(Op::kTelemetry, e.location, g, f, indexed);
  StaticType t = field.type == ValueType::kNumber ? Number(field.dim) : OfType(field.type);
  if (field.type == ValueType::kString) {
    t.enum_values = &field.enum_values;
    t.enum_field = p_.Intern(tg.name + "." + field.name);
  }
  return t;
}

// ---------------------------------------------------------------------------------------------

int Compiler::CheckedCount(const StaticType& t, const SourceLocation& at, std::string_view what, int64_t minimum) {
  if (!t.valid || !t.constant) return 0;
  if (t.value != std::floor(t.value) || t.value < static_cast<double>(minimum) ||
      t.value > static_cast<double>(options_.max_loop_iterations)) {
    Error(at, std::string(what) + " must be a whole number in [" + std::to_string(minimum) + ", " +
                  std::to_string(options_.max_loop_iterations) + "], got " + Num(t.value));
  }
  return 0;
}

void Compiler::CompileNamedArgs(const std::vector<ast::NamedArg>& args, CommandTemplate& tmpl,
                                const std::function<std::optional<ParameterSpec>(const ast::NamedArg&)>& spec_of,
                                std::string_view what) {
  for (std::size_t i = 0; i < args.size(); ++i) {
    const auto& arg = args[i];
    CheckGivenOnce(args, i, what);
    const auto spec = spec_of(arg);
    if (!spec) {
      CompileExpr(*arg.value);  // still checked, for its own errors
      continue;
    }
    const StaticType t = Expect(*arg.value, spec->dim, std::string(what) + " " + std::string(arg.name));
    CheckRange(t, *spec, arg.value->location, std::string(what) + " " + std::string(arg.name));
    tmpl.arg_names.push_back(p_.Intern(arg.name));
    tmpl.arg_dims.push_back(spec->dim);
  }
}

void Compiler::CompileAssert(const Stmt& s, const ast::Assert& a) {
  const char* what = a.require ? "require" : "assert";
  Wildcard wildcard;
  wildcard.slot = NewSlot();
  Wildcard* saved = wildcard_;
  wildcard_ = &wildcard;
  // Compile the condition once to learn whether it ranges over [*]; the code is laid out as
  //   i = 1; L: if i > Count(group) -> pass; cond(i) or fail; i += 1; goto L
  // when it does, and as a plain condition otherwise.
  const int start = Here();
  const int depth_before = depth_;
  StaticType probe = ExpectType(*a.condition, ValueType::kBool, std::string("'") + what + "' condition");
  if (wildcard.used && probe.valid) {
    // Throw away the probe's code and emit the loop around a second copy.
    p_.code.resize(static_cast<std::size_t>(start));
    p_.locations.resize(static_cast<std::size_t>(start));
    depth_ = depth_before;
    const SourceLocation at = a.condition->location;
    Emit(Op::kConst, at, NumberConstant(1));
    Emit(Op::kStoreLocal, at, wildcard.slot);
    const int loop = Here();
    Emit(Op::kLoadLocal, at, wildcard.slot);
    Emit(Op::kCount, at, wildcard.group);
    Emit(Op::kLessEqual, at);
    const int to_pass = Emit(Op::kJumpIfFalse, at);
    const size_t diagnostics_before = diagnostics_.size();
    ExpectType(*a.condition, ValueType::kBool, "");
    diagnostics_.resize(diagnostics_before);  // already reported by the probe
    const int to_fail = Emit(Op::kJumpIfFalse, at);
    Emit(Op::kLoadLocal, at, wildcard.slot);
    Emit(Op::kConst, at, NumberConstant(1));
    Emit(Op::kAdd, at);
    Emit(Op::kStoreLocal, at, wildcard.slot);
    Emit(Op::kJump, at, loop);
    PatchA(to_pass, Here());
    // Every module passed: mark the slot 0 so the assert names no module.
    Emit(Op::kConst, at, NumberConstant(0));
    Emit(Op::kStoreLocal, at, wildcard.slot);
    Emit(Op::kConst, at, Constant(Value{ValueType::kBool, 0, true, {}}));
    const int to_end = Emit(Op::kJump, at);
    PatchA(to_fail, Here());
    Emit(Op::kConst, at, Constant(Value{ValueType::kBool, 0, false, {}}));
    depth_ -= 1;  // one of the two pushes reaches the join
    PatchA(to_end, Here());
  }
  wildcard_ = saved;
  const StaticType message = ExpectType(*a.message, ValueType::kString, std::string("'") + what + "' message");
  (void)message;
  Emit(Op::kAssert, s.location, a.require ? 1 : 0, wildcard.used ? wildcard.slot : -1);
}

bool Compiler::CompileBlock(const ast::Block& block) {
  scopes_.emplace_back();
  const bool ends = CompileStatements(block.statements, false);
  scopes_.pop_back();
  return ends;
}

bool Compiler::CompileStatements(const std::vector<ast::StmtPtr>& statements, bool top_level) {
  bool ended = false;
  bool reported = false;
  bool seen_other = false;
  std::string_view ender;
  for (const auto& s : statements) {
    const auto* as_assert = std::get_if<ast::Assert>(&s->node);
    const bool is_require = as_assert != nullptr && as_assert->require;
    if (is_require) {
      if (!top_level || context_ != Context::kBody)
        Error(s->location, "'require' is only allowed at the top of a mission, before its first statement");
      else if (options_.interactive)
        Error(s->location, "'require' is for mission files, not live commands; use 'assert'");
      else if (seen_other)
        Error(s->location, "'require' must come before the mission's first statement; move it up or use 'assert'");
    } else {
      seen_other = true;
    }
    if (ended && !reported) {
      Error(s->location, "unreachable code after " + std::string(ender));
      reported = true;
    }
    const bool ends = CompileStmt(*s);
    if (ends && !ended) {
      ended = true;
      ender = std::holds_alternative<ast::Abort>(s->node) ? "'abort'"
              : std::holds_alternative<ast::Return>(s->node) ? "'return'"
              : std::holds_alternative<ast::SimpleCommand>(s->node) ? "'resume'"
              : "an 'if' whose every branch ends";
    }
  }
  return ended;
}

bool Compiler::CompileStmt(const Stmt& s) {
  const SourceLocation at = s.location;
  return std::visit(
      [&](const auto& node) -> bool {
        using T = std::decay_t<decltype(node)>;
        if constexpr (std::is_same_v<T, ast::Let>) {
          const StaticType t = CompileExpr(*node.value);
          if (t.transient) {
            Error(node.value->location, "event.reason and event.kind cannot be stored in a variable (they change "
                                        "with the next event); log or compare them where they are read");
          }
          for (const auto& v : scopes_.back())
            if (v.name == node.name)
              Error(at, "'" + std::string(node.name) + "' is already declared in this block, at " + Where(v.location));
          if (procedures_.count(node.name) != 0) Error(at, "'" + std::string(node.name) + "' is a procedure's name");
          Variable v;
          v.name = node.name;
          v.location = at;
          v.type = t;
          if (AtGlobalScope()) {
            for (const auto& g : globals_)
              if (g.name == node.name)
                Error(at, "'" + std::string(node.name) + "' is already declared in this block, at " + Where(g.location));
            v.global = true;
            v.slot = static_cast<int>(globals_.size());
            globals_.push_back(v);
            p_.global_names.push_back(p_.Intern(node.name));
            Emit(Op::kStoreGlobal, at, v.slot);
          } else {
            v.slot = NewSlot();
            scopes_.back().push_back(v);
            Emit(Op::kStoreLocal, at, v.slot);
          }
          return false;
        } else if constexpr (std::is_same_v<T, ast::Assign>) {
          const Variable* v = Lookup(node.name);
          const StaticType t = CompileExpr(*node.value);
          if (t.transient) {
            Error(node.value->location, "event.reason and event.kind cannot be stored in a variable (they change "
                                        "with the next event); log or compare them where they are read");
          }
          if (v == nullptr) {
            Error(at, "unknown variable '" + std::string(node.name) + "'; declare it with 'let'");
            return false;
          }
          if (t.valid && v->type.valid && !SameType(t, v->type))
            Error(node.value->location, "'" + std::string(node.name) + "' holds " + Describe(v->type) + "; cannot assign " + Describe(t));
          Emit(v->global ? Op::kStoreGlobal : Op::kStoreLocal, at, v->slot);
          return false;
        } else if constexpr (std::is_same_v<T, ast::If>) {
          ExpectType(*node.condition, ValueType::kBool, "'if' condition");
          const int to_else = Emit(Op::kJumpIfFalse, at);
          const int gait_before = flow_gait_;
          const bool known_before = flow_gait_known_;
          const bool then_ends = CompileBlock(node.then_block);
          const int gait_then = flow_gait_;
          const bool known_then = flow_gait_known_;
          flow_gait_ = gait_before;
          flow_gait_known_ = known_before;
          bool else_ends = false;
          if (node.else_block) {
            const int to_end = Emit(Op::kJump, at);
            PatchA(to_else, Here());
            else_ends = CompileBlock(*node.else_block);
            PatchA(to_end, Here());
          } else {
            PatchA(to_else, Here());
          }
          // Both paths must agree on the gait for it to stay known after the if.
          if (then_ends) {
            // only the else path continues: keep its state
          } else if (else_ends) {
            flow_gait_ = gait_then;
            flow_gait_known_ = known_then;
          } else if (!(known_then && flow_gait_known_ && gait_then == flow_gait_)) {
            flow_gait_known_ = false;
          }
          return then_ends && else_ends;
        } else if constexpr (std::is_same_v<T, ast::Repeat>) {
          const StaticType count = Expect(*node.count, dims::kNone, "'repeat' count");
          CheckedCount(count, node.count->location, "'repeat' count", 0);
          const int slot = NewSlot();
          Emit(Op::kLoopStart, at, slot, static_cast<int32_t>(LoopKind::kRepeat));
          const int loop = Here();
          const int next = Emit(Op::kRepeatNext, at, slot);
          const bool known_before = flow_gait_known_;
          const int gait_before = flow_gait_;
          LoopEntryFlow(node.body);
          CompileBlock(node.body);
          if (!(flow_gait_known_ && known_before && flow_gait_ == gait_before)) flow_gait_known_ = false;
          Emit(Op::kJump, at, loop);
          PatchB(next, Here());
          return false;
        } else if constexpr (std::is_same_v<T, ast::While>) {
          const StaticType cap = Expect(*node.max_iterations, dims::kNone, "'while' iteration cap");
          CheckedCount(cap, node.max_iterations->location, "'while' iteration cap", 1);
          const int slot = NewSlot();
          NewSlot();  // slot + 1 keeps the cap, for the message when it is reached
          Emit(Op::kLoopStart, at, slot, static_cast<int32_t>(LoopKind::kWhile));
          const int loop = Here();
          ExpectType(*node.condition, ValueType::kBool, "'while' condition");
          const int exit = Emit(Op::kJumpIfFalse, at);
          p_.loop_descriptions.push_back("the while loop at " + Where(at));
          Emit(Op::kWhileGuard, at, slot, static_cast<int32_t>(p_.loop_descriptions.size()) - 1);
          const bool known_before = flow_gait_known_;
          const int gait_before = flow_gait_;
          LoopEntryFlow(node.body);
          CompileBlock(node.body);
          if (!(flow_gait_known_ && known_before && flow_gait_ == gait_before)) flow_gait_known_ = false;
          Emit(Op::kJump, at, loop);
          PatchA(exit, Here());
          return false;
        } else if constexpr (std::is_same_v<T, ast::CallStmt>) {
          const auto it = procedures_.find(node.callee);
          if (it == procedures_.end()) {
            for (const auto& a : node.args) CompileExpr(*a);
            Error(at, "unknown procedure '" + std::string(node.callee) + "'");
            return false;
          }
          const ProcedureInfo& proc = it->second;
          if (node.args.size() != proc.params.size()) {
            Error(at, "'" + std::string(node.callee) + "' takes " + std::to_string(proc.params.size()) + " argument" +
                          (proc.params.size() == 1 ? "" : "s") + ", got " + std::to_string(node.args.size()));
          }
          for (std::size_t i = 0; i < node.args.size(); ++i) {
            const StaticType t = CompileExpr(*node.args[i]);
            if (i < proc.params.size() && t.valid && proc.params[i].valid && !SameType(t, proc.params[i]))
              Error(node.args[i]->location, "argument " + std::to_string(i + 1) + " of '" + std::string(node.callee) +
                                                "' (" + std::string(proc.node->params[i]) + ") needs " +
                                                Describe(proc.params[i]) + ", got " + Describe(t));
          }
          call_sites_.push_back(Emit(Op::kCall, at, proc.declaration, static_cast<int32_t>(node.args.size())));
          switch (proc.effect.kind) {
            case GaitEffect::kUnchanged: break;
            case GaitEffect::kKnown:
              flow_gait_ = proc.effect.gait;
              flow_gait_known_ = true;
              break;
            case GaitEffect::kUnknown: flow_gait_known_ = false; break;
          }
          return false;
        } else if constexpr (std::is_same_v<T, ast::Return>) {
          if (context_ != Context::kProcedure) {
            Error(at, "'return' outside a procedure; use 'abort \"why\"' to end the mission");
            return false;
          }
          Emit(Op::kReturn, at);
          return true;
        } else if constexpr (std::is_same_v<T, ast::Wait>) {
          const StaticType d = Expect(*node.duration, dims::kTime, "'wait'");
          if (d.valid && d.constant && d.value < 0) Error(node.duration->location, "'wait' needs a duration >= 0, got " + FormatQuantity(d.value, dims::kTime));
          Emit(Op::kWait, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::WaitUntil>) {
          const StaticType d = Expect(*node.timeout, dims::kTime, "'wait until' timeout");
          if (d.valid && d.constant && d.value <= 0) Error(node.timeout->location, "'wait until' needs a timeout > 0, got " + FormatQuantity(d.value, dims::kTime));
          const int slot = NewSlot();
          Emit(Op::kWaitStart, at, slot);
          const int loop = Here();
          ExpectType(*node.condition, ValueType::kBool, "'wait until' condition");
          const int done = Emit(Op::kJumpIfTrue, at);
          const int check = Emit(Op::kWaitCheck, at, slot, 0, loop);
          // On timeout: the else clause.
          PatchB(check, Here());
          bool ends = false;
          if (node.abort_message) {
            ExpectType(*node.abort_message, ValueType::kString, "'else abort' message");
            Emit(Op::kAbort, at);
            ends = true;
          } else if (node.else_block) {
            const bool known_before = flow_gait_known_;
            const int gait_before = flow_gait_;
            ends = CompileBlock(*node.else_block);
            // After the statement the gait is the success path's (unchanged) or the else block's.
            if (ends) {
              flow_gait_known_ = known_before;
              flow_gait_ = gait_before;
            } else if (!(flow_gait_known_ && known_before && flow_gait_ == gait_before)) {
              flow_gait_known_ = false;
            }
          }
          PatchA(done, Here());
          (void)ends;  // the condition may hold: the statement can complete either way
          return false;
        } else if constexpr (std::is_same_v<T, ast::Gait>) {
          const int g = FindGait(node.name);
          CommandTemplate tmpl;
          tmpl.kind = CommandKind::kGait;
          tmpl.name = p_.Intern(node.name);
          if (g < 0) {
            Error(node.name_location, "unknown gait '" + std::string(node.name) + "'; gaits are " + GaitNames());
            for (const auto& a : node.args) CompileExpr(*a.value);
            return false;
          }
          const auto& gait = schema_.gaits[static_cast<std::size_t>(g)];
          CompileNamedArgs(node.args, tmpl, [&](const ast::NamedArg& arg) -> std::optional<ParameterSpec> {
            if (const auto* spec = FindParameter(gait.parameters, arg.name)) return *spec;
            Error(arg.location, "gait " + gait.name + " has no parameter '" + std::string(arg.name) +
                                    "'; its parameters are " + Names(gait.parameters));
            return std::nullopt;
          }, "gait " + gait.name);
          const int n = static_cast<int>(tmpl.arg_names.size());
          EmitCommand(std::move(tmpl), n, at);
          flow_gait_ = g;
          flow_gait_known_ = true;
          return false;
        } else if constexpr (std::is_same_v<T, ast::Set>) {
          CommandTemplate tmpl;
          tmpl.kind = CommandKind::kSet;
          tmpl.name = p_.Intern(node.parameter);
          tmpl.has_value = true;
          const auto dim = CompileGaitValue(node.parameter, node.parameter_location, "set " + std::string(node.parameter),
                                            *node.value, false);
          if (dim) tmpl.value_dim = *dim;
          int pushed = 1;
          if (node.over) {
            const StaticType d = Expect(*node.over, dims::kTime, "'over'");
            if (d.valid && d.constant && d.value < 0) Error(node.over->location, "'over' needs a duration >= 0");
            tmpl.has_over = true;
            ++pushed;
          }
          EmitCommand(std::move(tmpl), pushed, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::Compliance>) {
          CommandTemplate tmpl;
          tmpl.kind = node.on ? CommandKind::kComplianceOn : CommandKind::kComplianceOff;
          // rho has its parameter's unit; its bounds are the host's (it checks them when it runs).
          for (std::size_t i = 0; i < node.rho.size(); ++i) {
            const auto& arg = node.rho[i];
            CheckGivenOnce(node.rho, i, "compliance rho");
            const auto dim = CompileGaitValue(arg.name, arg.location, "compliance rho " + std::string(arg.name), *arg.value, true);
            tmpl.arg_names.push_back(p_.Intern(arg.name));
            tmpl.arg_dims.push_back(dim.value_or(Dim{}));
          }
          const int n = static_cast<int>(tmpl.arg_names.size());
          EmitCommand(std::move(tmpl), n, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::Motion>) {
          const MotionSpec* motion = nullptr;
          for (const auto& m : schema_.motions)
            if (m.name == node.name) motion = &m;
          if (motion == nullptr) {
            std::string names;
            for (const auto& m : schema_.motions) names += (names.empty() ? "" : ", ") + m.name;
            Error(node.name_location, "unknown motion '" + std::string(node.name) + "'; motions are " + (names.empty() ? "none" : names));
            for (const auto& a : node.args) CompileExpr(*a.value);
            return false;
          }
          CommandTemplate tmpl;
          tmpl.kind = CommandKind::kMotion;
          tmpl.name = p_.Intern(node.name);
          CompileNamedArgs(node.args, tmpl, [&](const ast::NamedArg& arg) -> std::optional<ParameterSpec> {
            if (const auto* spec = FindParameter(motion->arguments, arg.name)) return *spec;
            Error(arg.location, "motion " + motion->name + " has no argument '" + std::string(arg.name) +
                                    "'; its arguments are " + Names(motion->arguments));
            return std::nullopt;
          }, "motion " + motion->name);
          const int n = static_cast<int>(tmpl.arg_names.size());
          EmitCommand(std::move(tmpl), n, at);
          flow_gait_known_ = false;
          return false;
        } else if constexpr (std::is_same_v<T, ast::SimpleCommand>) {
          if (node.what == ast::Simple::kResume) {
            if (context_ != Context::kFaultHandler) {
              Error(at, "'resume' is only allowed in an 'on fault' handler");
              return false;
            }
            Emit(Op::kResume, at);
            return true;
          }
          CommandTemplate tmpl;
          tmpl.kind = node.what == ast::Simple::kHold ? CommandKind::kHold
                      : node.what == ast::Simple::kStop ? CommandKind::kStop : CommandKind::kRelease;
          EmitCommand(std::move(tmpl), 0, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::Gains>) {
          CommandTemplate tmpl;
          tmpl.kind = CommandKind::kGains;
          CompileNamedArgs(node.args, tmpl, [&](const ast::NamedArg& arg) -> std::optional<ParameterSpec> {
            if (const auto* spec = FindParameter(schema_.gains, arg.name)) return *spec;
            Error(arg.location, "unknown gain '" + std::string(arg.name) + "'; gains are " + Names(schema_.gains));
            return std::nullopt;
          }, "gains");
          const int n = static_cast<int>(tmpl.arg_names.size());
          EmitCommand(std::move(tmpl), n, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::Lifetime>) {
          const StaticType d = Expect(*node.duration, dims::kTime, "'lifetime'");
          if (d.valid && d.constant && d.value <= 0) Error(node.duration->location, "'lifetime' needs a duration > 0");
          CommandTemplate tmpl;
          tmpl.kind = CommandKind::kLifetime;
          tmpl.has_value = true;
          EmitCommand(std::move(tmpl), 1, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::Log>) {
          LogTemplate log;
          for (const auto& v : node.values) {
            const StaticType t = CompileExpr(*v);
            log.types.push_back(t.type);
            log.dims.push_back(t.dim);
          }
          p_.logs.push_back(std::move(log));
          Emit(Op::kLog, at, static_cast<int32_t>(p_.logs.size()) - 1, static_cast<int32_t>(node.values.size()));
          return false;
        } else if constexpr (std::is_same_v<T, ast::Mark>) {
          ExpectType(*node.label, ValueType::kString, "'mark' label");
          CommandTemplate tmpl;
          tmpl.kind = CommandKind::kMark;
          tmpl.has_text = true;
          EmitCommand(std::move(tmpl), 1, at);
          return false;
        } else if constexpr (std::is_same_v<T, ast::Assert>) {
          CompileAssert(s, node);
          return false;
        } else {
          static_assert(std::is_same_v<T, ast::Abort>);
          ExpectType(*node.message, ValueType::kString, "'abort' message");
          Emit(Op::kAbort, at);
          return true;
        }
      },
      s.node);
}

// ---------------------------------------------------------------------------------------------

void Compiler::DeclareProcedures(const ast::Mission& mission) {
  for (const auto& proc : mission.procedures) {
    if (procedures_.count(proc.name) != 0) {
      Error(proc.location, "procedure '" + std::string(proc.name) + "' is already declared");
      continue;
    }
    ProcedureInfo info;
    info.node = &proc;
    info.declaration = static_cast<int>(&proc - mission.procedures.data());
    for (std::size_t i = 0; i < proc.params.size(); ++i) {
      const std::string_view type = i < proc.param_types.size() ? proc.param_types[i] : std::string_view{};
      const SourceLocation at = i < proc.param_locations.size() ? proc.param_locations[i] : proc.location;
      for (std::size_t j = 0; j < i; ++j)
        if (proc.params[j] == proc.params[i]) Error(at, "parameter '" + std::string(proc.params[i]) + "' is given twice");
      if (type.empty()) info.params.push_back(Number(dims::kNone));
      else if (type == "bool") info.params.push_back(OfType(ValueType::kBool));
      else if (type == "string") info.params.push_back(OfType(ValueType::kString));
      else if (type == "number") info.params.push_back(Number(dims::kNone));
      else {
        std::string why;
        const auto unit = ParseUnit(type, &why);
        if (!unit) {
          Error(at, "parameter '" + std::string(proc.params[i]) + "': " + why + ", or bool, string, number");
          info.params.push_back(Poison());
        } else {
          info.params.push_back(Number(unit->dim));
        }
      }
    }
    procedures_.emplace(proc.name, std::move(info));
  }
  for (auto& [name, info] : procedures_) info.effect = ProcedureEffect(name);
}

GaitEffect Compiler::BlockEffect(const std::vector<ast::StmtPtr>& statements) {
  GaitEffect effect;
  const GaitEffect unknown{GaitEffect::kUnknown, -1};
  for (const auto& s : statements) {
    const GaitEffect step = std::visit(
        [&](const auto& node) -> GaitEffect {
          using T = std::decay_t<decltype(node)>;
          if constexpr (std::is_same_v<T, ast::Gait>) {
            const int g = FindGait(node.name);
            return g < 0 ? unknown : GaitEffect{GaitEffect::kKnown, g};
          } else if constexpr (std::is_same_v<T, ast::Motion>) {
            return unknown;
          } else if constexpr (std::is_same_v<T, ast::SimpleCommand>) {
            return node.what == ast::Simple::kStop || node.what == ast::Simple::kRelease
                       ? GaitEffect{GaitEffect::kKnown, -1} : GaitEffect{};
          } else if constexpr (std::is_same_v<T, ast::CallStmt>) {
            return ProcedureEffect(node.callee);
          } else if constexpr (std::is_same_v<T, ast::Return>) {
            return unknown;  // an early exit: the effect depends on the path taken
          } else if constexpr (std::is_same_v<T, ast::If>) {
            return Merge(BlockEffect(node.then_block.statements),
                         node.else_block ? BlockEffect(node.else_block->statements) : GaitEffect{});
          } else if constexpr (std::is_same_v<T, ast::Repeat> || std::is_same_v<T, ast::While>) {
            return Merge(GaitEffect{}, BlockEffect(node.body.statements));  // zero or more times
          } else if constexpr (std::is_same_v<T, ast::WaitUntil>) {
            return node.else_block ? Merge(GaitEffect{}, BlockEffect(node.else_block->statements)) : GaitEffect{};
          } else {
            return GaitEffect{};
          }
        },
        s->node);
    effect = Then(effect, step);
    if (effect.kind == GaitEffect::kUnknown && step.kind == GaitEffect::kUnknown) {
      // Later statements may still set a known gait: keep going.
    }
  }
  return effect;
}

bool ContainsReturn(const std::vector<ast::StmtPtr>& statements) {
  for (const auto& s : statements) {
    const bool found = std::visit(
        [](const auto& node) -> bool {
          using T = std::decay_t<decltype(node)>;
          if constexpr (std::is_same_v<T, ast::Return>) {
            return true;
          } else if constexpr (std::is_same_v<T, ast::If>) {
            return ContainsReturn(node.then_block.statements) ||
                   (node.else_block && ContainsReturn(node.else_block->statements));
          } else if constexpr (std::is_same_v<T, ast::Repeat> || std::is_same_v<T, ast::While>) {
            return ContainsReturn(node.body.statements);
          } else if constexpr (std::is_same_v<T, ast::WaitUntil>) {
            return node.else_block && ContainsReturn(node.else_block->statements);
          } else {
            return false;
          }
        },
        s->node);
    if (found) return true;
  }
  return false;
}

GaitEffect Compiler::ProcedureEffect(std::string_view name) {
  const auto it = procedures_.find(name);
  if (it == procedures_.end()) return GaitEffect{GaitEffect::kUnknown, -1};
  int& state = effect_state_[name];
  if (state == 1) return GaitEffect{GaitEffect::kUnknown, -1};  // recursion
  if (state == 2) return it->second.effect;
  state = 1;
  // An early `return` leaves with whatever gait was in force there: keep it simple and say the
  // effect is unknown whenever the procedure has one.
  it->second.effect = ContainsReturn(it->second.node->body.statements) ? GaitEffect{GaitEffect::kUnknown, -1}
                                                                        : BlockEffect(it->second.node->body.statements);
  state = 2;
  return it->second.effect;
}

void Compiler::CompileProcedure(ProcedureInfo& info) {
  const ast::Procedure& proc = *info.node;
  BeginFunction(std::string(proc.name), static_cast<int>(proc.params.size()), Context::kProcedure);
  info.function = function_;
  for (std::size_t i = 0; i < proc.params.size(); ++i) {
    Variable v;
    v.name = proc.params[i];
    v.slot = NewSlot();
    v.type = info.params[i];
    scopes_.back().push_back(v);
  }
  CompileBlock(proc.body);
  EndFunction(proc.body.end);
}

void Compiler::CompileHandlers(const ast::Mission& mission) {
  const bool has_timeout = mission.header && mission.header->timeout;
  for (const auto& h : mission.handlers) {
    std::string name = h.kind == ast::HandlerKind::kAbort ? "on abort"
                       : h.kind == ast::HandlerKind::kTimeout ? "on timeout" : "on fault";
    FaultHandler fault;
    if (h.kind == ast::HandlerKind::kAbort && p_.abort_handler >= 0) Error(h.location, "a mission has one 'on abort' handler");
    if (h.kind == ast::HandlerKind::kTimeout) {
      if (p_.timeout_handler >= 0) Error(h.location, "a mission has one 'on timeout' handler");
      if (!has_timeout) Error(h.location, "'on timeout' needs a mission time limit: mission \"name\" timeout 10min");
    }
    if (h.kind == ast::HandlerKind::kFault) {
      if (!h.fault_kind.empty()) {
        for (std::size_t i = 0; i < schema_.fault_kinds.size(); ++i)
          if (schema_.fault_kinds[i] == h.fault_kind) fault.kind = static_cast<int>(i);
        if (fault.kind < 0) {
          std::string kinds;
          for (const auto& k : schema_.fault_kinds) kinds += (kinds.empty() ? "" : ", ") + k;
          Error(h.fault_kind_location, "unknown fault kind '" + std::string(h.fault_kind) + "'; kinds are any, " + kinds);
        }
        name += " " + std::string(h.fault_kind);
      } else {
        name += " any";
      }
      if (h.fault_module) {
        // The selector is a constant module number (it is matched as events arrive).
        BeginFunction("", 0, Context::kBody);  // scratch: the constant's code is discarded
        const int start = Here();
        const StaticType t = Expect(*h.fault_module, dims::kNone, "a fault handler's module number");
        p_.code.resize(static_cast<std::size_t>(start));
        p_.locations.resize(static_cast<std::size_t>(start));
        p_.functions.pop_back();
        if (t.valid && (!t.constant || t.value < 1 || t.value != std::floor(t.value)))
          Error(h.fault_module->location, "a fault handler's module must be a constant module number >= 1");
        else if (t.valid)
          fault.module = static_cast<int>(t.value);
        name += " module[" + std::to_string(fault.module) + "]";
      }
      for (const auto& other : p_.fault_handlers)
        if (other.kind == fault.kind && other.module == fault.module) Error(h.location, "a second '" + name + "' handler");
    }
    const Context context = h.kind == ast::HandlerKind::kAbort ? Context::kAbortHandler
                            : h.kind == ast::HandlerKind::kTimeout ? Context::kTimeoutHandler : Context::kFaultHandler;
    BeginFunction(name, 0, context);
    CompileBlock(h.body);
    EndFunction(h.body.end);
    if (h.kind == ast::HandlerKind::kAbort && p_.abort_handler < 0) p_.abort_handler = function_;
    if (h.kind == ast::HandlerKind::kTimeout && p_.timeout_handler < 0) p_.timeout_handler = function_;
    if (h.kind == ast::HandlerKind::kFault) {
      fault.function = function_;
      p_.fault_handlers.push_back(fault);
    }
  }
}

void Compiler::CompileMission(const ast::Mission& mission) {
  p_.max_loop_iterations = options_.max_loop_iterations;
  for (const auto& g : schema_.gaits) gait_name_values_.push_back(g.name);
  gait_name_values_.push_back("none");
  for (const auto& k : schema_.fault_kinds) p_.fault_kinds.push_back(p_.Intern(k));
  for (const auto& g : schema_.gaits) p_.gait_names.push_back(p_.Intern(g.name));
  p_.gait_names.push_back(p_.Intern("none"));
  for (const auto& tg : schema_.telemetry) {
    p_.telemetry_groups.push_back(p_.Intern(tg.name));
    auto& fields = p_.telemetry.emplace_back();
    for (const auto& f : tg.fields) {
      auto& info = fields.emplace_back();
      info.path = p_.Intern(tg.name + "." + f.name);
      info.type = f.type;
      info.dim = f.dim;
      for (const auto& v : f.enum_values) info.enum_values.push_back(p_.Intern(v));
    }
  }
  if (mission.header) {
    if (options_.interactive) Error(mission.header->location, "a mission header is for mission files, not live commands");
    p_.name = mission.header->name;
    if (mission.header->timeout) {
      BeginFunction("", 0, Context::kBody);
      const StaticType t = Expect(*mission.header->timeout, dims::kTime, "the mission timeout");
      p_.code.clear();
      p_.locations.clear();
      p_.functions.clear();
      if (t.valid && (!t.constant || t.value <= 0))
        Error(mission.header->timeout->location, "the mission timeout must be a constant duration > 0");
      else if (t.valid)
        p_.timeout_s = t.value;
    }
  }
  DeclareProcedures(mission);
  BeginFunction("", 0, Context::kBody);
  CompileStatements(mission.body, true);
  EndFunction(mission.body.empty() ? SourceLocation{} : mission.body.back()->location);
  for (auto& proc : mission.procedures) {
    auto it = procedures_.find(proc.name);
    if (it != procedures_.end() && it->second.node == &proc) CompileProcedure(it->second);
  }
  CompileHandlers(mission);
  // Calls were emitted before their callees had function indices: patch them now.
  std::vector<int> function_of(mission.procedures.size(), -1);
  for (const auto& [name, info] : procedures_)
    if (info.declaration >= 0) function_of[static_cast<std::size_t>(info.declaration)] = info.function;
  for (int site : call_sites_) {
    auto& ins = p_.code[static_cast<std::size_t>(site)];
    ins.a = function_of[static_cast<std::size_t>(ins.a)];
  }
}

}  // namespace

CompileResult Compile(const SourceFile& file, const Schema& schema, const CompileOptions& options) {
  CompileResult result;
  ParseResult parsed = Parse(file.text);
  result.diagnostics = std::move(parsed.errors);
  // The parser leaves out every statement with a syntax error, so checking the rest would report
  // cascades (a `let` that did not parse makes its variable "unknown"): syntax errors first.
  if (!result.diagnostics.empty()) return result;
  auto program = std::make_unique<Program>();
  Compiler compiler(schema, options, *program, result.diagnostics);
  compiler.CompileMission(parsed.mission);
  if (result.diagnostics.empty()) result.program = std::move(program);
  return result;
}

}  // namespace snake::scripting
