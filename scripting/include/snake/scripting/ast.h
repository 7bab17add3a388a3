#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "snake/scripting/token.h"

// The syntax tree the parser builds and the checker/compiler consumes (scripting/LANGUAGE.md has
// the grammar). Names and unit texts are views into the source, which must outlive the tree.
namespace snake::scripting::ast {

struct Expr;
using ExprPtr = std::unique_ptr<Expr>;

struct NumberLiteral {
  double value = 0.0;      // the digits' value, before the unit's scale
  std::string_view unit;   // as written ("", "ms", "Nm/rad"); resolved by the checker
};
struct BoolLiteral {
  bool value = false;
};
struct StringLiteral {
  std::string value;  // escapes decoded
};
/// One segment of a dotted path: `module[3]` is {name "module", index 3}; `[*]` sets wildcard.
struct PathSegment {
  std::string_view name;
  SourceLocation location;
  ExprPtr index;          // null when there is no [ ]
  bool wildcard = false;  // [*]
};
/// A bare name (`x`) is a path of one segment without an index; the checker decides whether it
/// is a variable, a parameter or a telemetry path.
struct Path {
  std::vector<PathSegment> segments;  // never empty
};
struct Unary {
  TokenKind op = TokenKind::kMinus;  // kMinus or kNot
  ExprPtr operand;
};
struct Binary {
  TokenKind op = TokenKind::kPlus;  // + - * / % == != < <= > >= and or
  ExprPtr lhs;
  ExprPtr rhs;
};
/// A built-in function call in an expression: abs(x), min(a, b), ...
struct Call {
  std::string_view callee;
  std::vector<ExprPtr> args;
};

struct Expr {
  SourceLocation location;  // of the first token (for Binary: the operator)
  std::variant<NumberLiteral, BoolLiteral, StringLiteral, Path, Unary, Binary, Call> node;
};

/// `name = expr` in gait, compliance, motion and gains statements.
struct NamedArg {
  std::string_view name;
  SourceLocation location;
  ExprPtr value;
};

struct Stmt;
using StmtPtr = std::unique_ptr<Stmt>;
struct Block {
  SourceLocation location;  // of "{"
  std::vector<StmtPtr> statements;
  SourceLocation end;       // of "}"
};

struct Let {
  std::string_view name;
  ExprPtr value;
};
struct Assign {
  std::string_view name;
  ExprPtr value;
};
struct If {
  ExprPtr condition;
  Block then_block;
  std::optional<Block> else_block;  // `else if` is an else block holding one If
};
struct Repeat {
  ExprPtr count;
  Block body;
};
struct While {
  ExprPtr condition;
  ExprPtr max_iterations;  // mandatory cap
  Block body;
};
/// A procedure call as a statement: `slither(0.6rad, 5s)`.
struct CallStmt {
  std::string_view callee;
  std::vector<ExprPtr> args;
};
struct Return {};
struct Wait {
  ExprPtr duration;
};
/// `wait until cond timeout d else abort "msg"` or `... else { ... }`: exactly one of
/// abort_message and else_block is set.
struct WaitUntil {
  ExprPtr condition;
  ExprPtr timeout;
  ExprPtr abort_message;
  std::optional<Block> else_block;
};
struct Gait {
  std::string_view name;
  SourceLocation name_location;
  std::vector<NamedArg> args;
};
struct Set {
  std::string_view parameter;
  SourceLocation parameter_location;
  ExprPtr value;
  ExprPtr over;  // null: immediate
};
struct Compliance {
  bool on = true;
  std::vector<NamedArg> rho;  // only with on
};
struct Motion {
  std::string_view name;
  SourceLocation name_location;
  std::vector<NamedArg> args;
};
enum class Simple : uint8_t { kHold, kStop, kRelease, kResume };
struct SimpleCommand {
  Simple what = Simple::kStop;
};
struct Gains {
  std::vector<NamedArg> args;
};
struct Lifetime {
  ExprPtr duration;
};
struct Log {
  std::vector<ExprPtr> values;
};
struct Mark {
  ExprPtr label;
};
/// assert and require share a shape; require is only allowed before the first other statement.
struct Assert {
  bool require = false;
  ExprPtr condition;
  ExprPtr message;
};
struct Abort {
  ExprPtr message;
};

struct Stmt {
  SourceLocation location;  // of the first token
  std::variant<Let, Assign, If, Repeat, While, CallStmt, Return, Wait, WaitUntil, Gait, Set,
               Compliance, Motion, SimpleCommand, Gains, Lifetime, Log, Mark, Assert, Abort>
      node;
};

struct Procedure {
  std::string_view name;
  SourceLocation location;  // of the name
  std::vector<std::string_view> params;
  std::vector<SourceLocation> param_locations;
  /// Per parameter: its type as written after ':' ("rad", "Nm/rad", "bool", "string"), or an
  /// empty view for a dimensionless number (`proc f(n, angle: rad)`).
  std::vector<std::string_view> param_types;
  Block body;
};

enum class HandlerKind : uint8_t { kAbort, kTimeout, kFault };
struct Handler {
  HandlerKind kind = HandlerKind::kAbort;
  SourceLocation location;  // of "on"
  // kFault only: the kind selected (empty view for `any`) and an optional module index.
  std::string_view fault_kind;
  SourceLocation fault_kind_location;
  ExprPtr fault_module;
  Block body;
};

struct Header {
  std::string name;
  SourceLocation location;
  ExprPtr timeout;  // null: no mission time limit
};

/// A whole mission (or one line typed at the prompt: a mission with no header).
struct Mission {
  std::optional<Header> header;
  std::vector<Procedure> procedures;
  std::vector<Handler> handlers;
  std::vector<StmtPtr> body;  // top-level statements in source order (require included)
};

}  // namespace snake::scripting::ast
