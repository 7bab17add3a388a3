// The mission language's parser (scripting/LANGUAGE.md, "Grammar"): the trees it builds, every
// syntax error's message and place, recovery without cascades, and the nesting limit.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "snake/scripting/ast.h"
#include "snake/scripting/parser.h"

namespace snake::scripting {
namespace {

// The example at the top of LANGUAGE.md, verbatim (LanguageMdExampleIsThisOne checks it).
constexpr std::string_view kExample = R"(// demo.mission: slither, then roll, with compliance on.
mission "demo" timeout 2min

require chain.count == 16, "16 modules present"
require module[*].temperature < 60degC, "all modules below 60 degC"
require estimate.healthy, "the estimator is healthy"

on abort {
  stop
  log "demo aborted:", event.reason
}

proc slither(amplitude: rad, seconds: s) {
  gait slithering amplitude = amplitude, temporal_frequency = 0.5Hz
  wait seconds
}

slither(0.6rad, 5s)
set amplitude = 0.9rad over 2s
wait until gait.amplitude > 0.85rad timeout 5s else abort "amplitude did not rise"
compliance on amplitude = 0.1rad
repeat 3 {
  mark "lap"
  wait 1s
}
stop
)";

/// An expression as an S-expression: (+ 1 (* 2 3)), (- x), a.b[1].c, module[*], f(x y).
std::string Show(const ast::Expr& expr);

std::string ShowPath(const ast::Path& path) {
  std::string out;
  for (const ast::PathSegment& segment : path.segments) {
    if (!out.empty()) out += '.';
    out += segment.name;
    if (segment.wildcard) out += "[*]";
    if (segment.index) out += "[" + Show(*segment.index) + "]";
  }
  return out;
}

std::string Show(const ast::Expr& expr) {
  struct Visitor {
    std::string operator()(const ast::NumberLiteral& n) const {
      std::ostringstream out;
      out << n.value << n.unit;
      return out.str();
    }
    std::string operator()(const ast::BoolLiteral& b) const { return b.value ? "true" : "false"; }
    std::string operator()(const ast::StringLiteral& s) const { return "\"" + s.value + "\""; }
    std::string operator()(const ast::Path& p) const { return ShowPath(p); }
    std::string operator()(const ast::Unary& u) const {
      return "(" + std::string(ToString(u.op)) + " " + Show(*u.operand) + ")";
    }
    std::string operator()(const ast::Binary& b) const {
      return "(" + std::string(ToString(b.op)) + " " + Show(*b.lhs) + " " + Show(*b.rhs) + ")";
    }
    std::string operator()(const ast::Call& c) const {
      std::string out = std::string(c.callee) + "(";
      for (std::size_t i = 0; i < c.args.size(); ++i) out += (i ? " " : "") + Show(*c.args[i]);
      return out + ")";
    }
  };
  return std::visit(Visitor{}, expr.node);
}

std::string ErrorsOf(const ParseResult& result) {
  std::string out;
  for (const Diagnostic& d : result.errors) {
    out += std::to_string(d.location.line) + ":" + std::to_string(d.location.column) + ": " +
           d.message + "\n";
  }
  return out;
}

ParseResult ParseClean(std::string_view source) {
  ParseResult result = Parse(source);
  EXPECT_TRUE(result.errors.empty()) << ErrorsOf(result);
  return result;
}

/// The single statement of a one-statement mission.
template <typename Node>
const Node& OnlyStatement(const ParseResult& result) {
  static const Node kEmpty{};
  if (result.mission.body.size() != 1) {
    ADD_FAILURE() << "expected one statement, got " << result.mission.body.size();
    return kEmpty;
  }
  const Node* node = std::get_if<Node>(&result.mission.body[0]->node);
  if (node == nullptr) {
    ADD_FAILURE() << "the statement has another kind";
    return kEmpty;
  }
  return *node;
}

/// The value of `let x = <expr>`, shown.
std::string ShowLet(std::string_view source) {
  const ParseResult result = ParseClean(source);
  const ast::Let& let = OnlyStatement<ast::Let>(result);
  return let.value ? Show(*let.value) : "<null>";
}

void ExpectLocation(const SourceLocation& at, int line, int column) {
  EXPECT_EQ(at.line, line);
  EXPECT_EQ(at.column, column);
}

/// Exactly one error, with this message at this place.
void ExpectOneError(std::string_view source, int line, int column, std::string_view message) {
  const ParseResult result = Parse(source);
  ASSERT_EQ(result.errors.size(), 1U) << "in:\n" << source << "\ngot:\n" << ErrorsOf(result);
  EXPECT_EQ(result.errors[0].message, message) << "in:\n" << source;
  EXPECT_EQ(result.errors[0].location.line, line) << result.errors[0].message;
  EXPECT_EQ(result.errors[0].location.column, column) << result.errors[0].message;
}

// ---------------------------------------------------------------------------------------------
// The example mission.

TEST(ParserTest, LanguageMdExampleIsThisOne) {
  std::ifstream file(SNAKE_LANGUAGE_MD);
  ASSERT_TRUE(file) << SNAKE_LANGUAGE_MD;
  std::stringstream text;
  text << file.rdbuf();
  const std::string doc = text.str();
  const std::string fence = "```mission\n";
  const std::size_t start = doc.find(fence);
  ASSERT_NE(start, std::string::npos);
  const std::size_t end = doc.find("```", start + fence.size());
  ASSERT_NE(end, std::string::npos);
  EXPECT_EQ(doc.substr(start + fence.size(), end - start - fence.size()), kExample);
}

TEST(ParserTest, ExampleMissionParsesWithoutErrors) {
  const ParseResult result = ParseClean(kExample);
  const ast::Mission& m = result.mission;
  EXPECT_EQ(m.procedures.size(), 1U);
  EXPECT_EQ(m.handlers.size(), 1U);
  EXPECT_EQ(m.body.size(), 9U);  // 3 require, call, set, wait until, compliance, repeat, stop
}

TEST(ParserTest, ExampleMissionHeader) {
  const ParseResult result = ParseClean(kExample);
  ASSERT_TRUE(result.mission.header.has_value());
  const ast::Header& header = *result.mission.header;
  EXPECT_EQ(header.name, "demo");
  ExpectLocation(header.location, 2, 1);
  ASSERT_NE(header.timeout, nullptr);
  EXPECT_EQ(Show(*header.timeout), "2min");
  ExpectLocation(header.timeout->location, 2, 24);
}

TEST(ParserTest, ExampleMissionRequires) {
  const ParseResult result = ParseClean(kExample);
  const auto& body = result.mission.body;
  ASSERT_GE(body.size(), 3U);
  for (int i = 0; i < 3; ++i) {
    const auto* require = std::get_if<ast::Assert>(&body[static_cast<std::size_t>(i)]->node);
    ASSERT_NE(require, nullptr) << i;
    EXPECT_TRUE(require->require);
    ExpectLocation(body[static_cast<std::size_t>(i)]->location, 4 + i, 1);
  }
  const auto& first = std::get<ast::Assert>(body[0]->node);
  EXPECT_EQ(Show(*first.condition), "(== chain.count 16)");
  ExpectLocation(first.condition->location, 4, 21);  // a Binary is at its operator
  EXPECT_EQ(Show(*first.message), "\"16 modules present\"");

  // The wildcard path: module[*].temperature < 60degC.
  const auto& second = std::get<ast::Assert>(body[1]->node);
  EXPECT_EQ(Show(*second.condition), "(< module[*].temperature 60degC)");
  ExpectLocation(second.condition->location, 5, 31);
  const auto& compare = std::get<ast::Binary>(second.condition->node);
  const auto& path = std::get<ast::Path>(compare.lhs->node);
  ASSERT_EQ(path.segments.size(), 2U);
  EXPECT_EQ(path.segments[0].name, "module");
  EXPECT_TRUE(path.segments[0].wildcard);
  EXPECT_EQ(path.segments[0].index, nullptr);
  ExpectLocation(path.segments[0].location, 5, 9);
  EXPECT_EQ(path.segments[1].name, "temperature");
  ExpectLocation(path.segments[1].location, 5, 19);
  const auto& limit = std::get<ast::NumberLiteral>(compare.rhs->node);
  EXPECT_DOUBLE_EQ(limit.value, 60.0);
  EXPECT_EQ(limit.unit, "degC");
  ExpectLocation(compare.rhs->location, 5, 33);
}

TEST(ParserTest, ExampleMissionHandlerAndProcedure) {
  const ParseResult result = ParseClean(kExample);
  ASSERT_EQ(result.mission.handlers.size(), 1U);
  const ast::Handler& handler = result.mission.handlers[0];
  EXPECT_EQ(handler.kind, ast::HandlerKind::kAbort);
  ExpectLocation(handler.location, 8, 1);
  ExpectLocation(handler.body.location, 8, 10);
  ExpectLocation(handler.body.end, 11, 1);
  ASSERT_EQ(handler.body.statements.size(), 2U);
  EXPECT_EQ(std::get<ast::SimpleCommand>(handler.body.statements[0]->node).what,
            ast::Simple::kStop);
  ExpectLocation(handler.body.statements[0]->location, 9, 3);
  const auto& log = std::get<ast::Log>(handler.body.statements[1]->node);
  ASSERT_EQ(log.values.size(), 2U);
  EXPECT_EQ(Show(*log.values[0]), "\"demo aborted:\"");
  EXPECT_EQ(Show(*log.values[1]), "event.reason");
  ExpectLocation(log.values[1]->location, 10, 24);

  ASSERT_EQ(result.mission.procedures.size(), 1U);
  const ast::Procedure& proc = result.mission.procedures[0];
  EXPECT_EQ(proc.name, "slither");
  ExpectLocation(proc.location, 13, 6);
  ASSERT_EQ(proc.params.size(), 2U);
  EXPECT_EQ(proc.params[0], "amplitude");
  EXPECT_EQ(proc.params[1], "seconds");
  ASSERT_EQ(proc.param_locations.size(), 2U);
  ExpectLocation(proc.param_locations[0], 13, 14);
  ExpectLocation(proc.param_locations[1], 13, 30);
  ASSERT_EQ(proc.param_types.size(), 2U);
  EXPECT_EQ(proc.param_types[0], "rad");
  EXPECT_EQ(proc.param_types[1], "s");
  ASSERT_EQ(proc.body.statements.size(), 2U);
  const auto& gait = std::get<ast::Gait>(proc.body.statements[0]->node);
  EXPECT_EQ(gait.name, "slithering");
  ExpectLocation(gait.name_location, 14, 8);
  ASSERT_EQ(gait.args.size(), 2U);
  EXPECT_EQ(gait.args[0].name, "amplitude");
  ExpectLocation(gait.args[0].location, 14, 19);
  EXPECT_EQ(Show(*gait.args[0].value), "amplitude");
  EXPECT_EQ(gait.args[1].name, "temporal_frequency");
  ExpectLocation(gait.args[1].location, 14, 42);
  EXPECT_EQ(Show(*gait.args[1].value), "0.5Hz");
  ExpectLocation(gait.args[1].value->location, 14, 63);
  const auto& wait = std::get<ast::Wait>(proc.body.statements[1]->node);
  EXPECT_EQ(Show(*wait.duration), "seconds");
}

TEST(ParserTest, ExampleMissionBody) {
  const ParseResult result = ParseClean(kExample);
  const auto& body = result.mission.body;
  ASSERT_EQ(body.size(), 9U);

  const auto& call = std::get<ast::CallStmt>(body[3]->node);
  EXPECT_EQ(call.callee, "slither");
  ExpectLocation(body[3]->location, 18, 1);
  ASSERT_EQ(call.args.size(), 2U);
  EXPECT_EQ(Show(*call.args[0]), "0.6rad");
  EXPECT_EQ(Show(*call.args[1]), "5s");
  ExpectLocation(call.args[1]->location, 18, 17);

  const auto& set = std::get<ast::Set>(body[4]->node);
  EXPECT_EQ(set.parameter, "amplitude");
  ExpectLocation(set.parameter_location, 19, 5);
  EXPECT_EQ(Show(*set.value), "0.9rad");
  ASSERT_NE(set.over, nullptr);
  EXPECT_EQ(Show(*set.over), "2s");

  const auto& wait = std::get<ast::WaitUntil>(body[5]->node);
  ExpectLocation(body[5]->location, 20, 1);
  EXPECT_EQ(Show(*wait.condition), "(> gait.amplitude 0.85rad)");  // `gait` heads a path
  ExpectLocation(wait.condition->location, 20, 27);
  EXPECT_EQ(Show(*wait.timeout), "5s");
  ASSERT_NE(wait.abort_message, nullptr);
  EXPECT_EQ(Show(*wait.abort_message), "\"amplitude did not rise\"");
  ExpectLocation(wait.abort_message->location, 20, 59);
  EXPECT_FALSE(wait.else_block.has_value());

  const auto& compliance = std::get<ast::Compliance>(body[6]->node);
  EXPECT_TRUE(compliance.on);
  ASSERT_EQ(compliance.rho.size(), 1U);
  EXPECT_EQ(compliance.rho[0].name, "amplitude");
  ExpectLocation(compliance.rho[0].location, 21, 15);
  EXPECT_EQ(Show(*compliance.rho[0].value), "0.1rad");

  const auto& repeat = std::get<ast::Repeat>(body[7]->node);
  EXPECT_EQ(Show(*repeat.count), "3");
  ASSERT_EQ(repeat.body.statements.size(), 2U);
  EXPECT_EQ(Show(*std::get<ast::Mark>(repeat.body.statements[0]->node).label), "\"lap\"");
  EXPECT_EQ(Show(*std::get<ast::Wait>(repeat.body.statements[1]->node).duration), "1s");
  ExpectLocation(repeat.body.end, 25, 1);

  EXPECT_EQ(std::get<ast::SimpleCommand>(body[8]->node).what, ast::Simple::kStop);
  ExpectLocation(body[8]->location, 26, 1);
}

// ---------------------------------------------------------------------------------------------
// Expressions.

TEST(ParserTest, PrecedenceFollowsTheGrammar) {
  EXPECT_EQ(ShowLet("let x = 1 + 2 * 3"), "(+ 1 (* 2 3))");
  EXPECT_EQ(ShowLet("let x = (1 + 2) * 3"), "(* (+ 1 2) 3)");
  EXPECT_EQ(ShowLet("let x = a - b - c"), "(- (- a b) c)");  // left-associative
  EXPECT_EQ(ShowLet("let x = a / b % c * d"), "(* (% (/ a b) c) d)");
  EXPECT_EQ(ShowLet("let x = -a * b"), "(* (- a) b)");
  EXPECT_EQ(ShowLet("let x = - -a"), "(- (- a))");
  EXPECT_EQ(ShowLet("let x = a + b < c * d"), "(< (+ a b) (* c d))");
  EXPECT_EQ(ShowLet("let x = not a == b"), "(not (== a b))");
  EXPECT_EQ(ShowLet("let x = not not a"), "(not (not a))");
  EXPECT_EQ(ShowLet("let x = a or b and c"), "(or a (and b c))");
  EXPECT_EQ(ShowLet("let x = a and b or c and d"), "(or (and a b) (and c d))");
  EXPECT_EQ(ShowLet("let x = not a and b"), "(and (not a) b)");
  EXPECT_EQ(ShowLet("let x = a != b or c >= d"), "(or (!= a b) (>= c d))");
  EXPECT_EQ(ShowLet("let x = a <= b and c > d"), "(and (<= a b) (> c d))");
  EXPECT_EQ(ShowLet("let x = 4rad / t"), "(/ 4rad t)");
}

TEST(ParserTest, ExpressionLocationsAreFirstTokensAndOperators) {
  const ParseResult result = ParseClean("let x = -a + f(b)\n");
  const ast::Let& let = OnlyStatement<ast::Let>(result);
  ASSERT_NE(let.value, nullptr);
  ExpectLocation(let.value->location, 1, 12);  // the '+'
  const auto& sum = std::get<ast::Binary>(let.value->node);
  ExpectLocation(sum.lhs->location, 1, 9);  // the '-'
  ExpectLocation(std::get<ast::Unary>(sum.lhs->node).operand->location, 1, 10);
  ExpectLocation(sum.rhs->location, 1, 14);  // the callee
  const auto& call = std::get<ast::Call>(sum.rhs->node);
  EXPECT_EQ(call.callee, "f");
  ExpectLocation(call.args[0]->location, 1, 16);
  ExpectLocation(result.mission.body[0]->location, 1, 1);
}

TEST(ParserTest, LiteralsPathsAndCalls) {
  EXPECT_EQ(ShowLet("let x = true"), "true");
  EXPECT_EQ(ShowLet("let x = false"), "false");
  EXPECT_EQ(ShowLet("let x = module[3].temperature"), "module[3].temperature");
  EXPECT_EQ(ShowLet("let x = module[i + 1].joint[0]"), "module[(+ i 1)].joint[0]");
  EXPECT_EQ(ShowLet("let x = min(a, abs(b), 2s)"), "min(a abs(b) 2s)");
  EXPECT_EQ(ShowLet("let x = now()"), "now()");
  // Keywords name path segments after a dot, and head a path before one.
  EXPECT_EQ(ShowLet("let x = event.timeout"), "event.timeout");
  EXPECT_EQ(ShowLet("let x = mission.elapsed + gait.amplitude"),
            "(+ mission.elapsed gait.amplitude)");
}

TEST(ParserTest, WildcardIndex) {
  const ParseResult result = ParseClean("assert module[*].temperature < 60degC, \"hot\"");
  const ast::Assert& assert_node = OnlyStatement<ast::Assert>(result);
  EXPECT_FALSE(assert_node.require);
  EXPECT_EQ(Show(*assert_node.condition), "(< module[*].temperature 60degC)");
  EXPECT_EQ(ShowLet("let x = a.b[*].c[*]"), "a.b[*].c[*]");  // the checker restricts where
}

TEST(ParserTest, StringEscapesAreDecoded) {
  const ParseResult result = ParseClean(R"(mark "a\"b\\c\nd\te")");
  const ast::Mark& mark = OnlyStatement<ast::Mark>(result);
  EXPECT_EQ(std::get<ast::StringLiteral>(mark.label->node).value, "a\"b\\c\nd\te");
}

TEST(ParserTest, NumberKeepsDigitsValueAndUnitView) {
  const std::string source = "wait 0.1Nm*s/rad";
  const ParseResult result = ParseClean(source);
  const ast::Wait& wait = OnlyStatement<ast::Wait>(result);
  const auto& number = std::get<ast::NumberLiteral>(wait.duration->node);
  EXPECT_DOUBLE_EQ(number.value, 0.1);
  EXPECT_EQ(number.unit, "Nm*s/rad");
  // A view into the source, not a copy.
  EXPECT_EQ(number.unit.data(), source.data() + 8);
}

TEST(ParserTest, ArgumentsMaySpanLines) {
  const ParseResult result = ParseClean("slither(\n  0.6rad,\n  5s\n)\nstop\n");
  ASSERT_EQ(result.mission.body.size(), 2U);
  EXPECT_EQ(std::get<ast::CallStmt>(result.mission.body[0]->node).args.size(), 2U);
}

// ---------------------------------------------------------------------------------------------
// Statements.

TEST(ParserTest, EveryStatementKind) {
  const ParseResult result = ParseClean(R"(let x = 1
x = x + 1
f(x)
return
wait 2s
wait until x > 1 timeout 1s else { stop }
gait rolling
motion torque_tracking torque = 1Nm, duration = 2s
set amplitude = 1rad
compliance off
compliance on
hold; stop; release; resume
gains kp = 8Nm/rad, kd = 0.1Nm*s/rad
lifetime 10min
log "x =", x
mark "lap"
assert x > 0, "positive"
require true, "always"
abort "done"
while x < 10 max 100 { x = x + 1 }
)");
  const auto& body = result.mission.body;
  ASSERT_EQ(body.size(), 23U);
  std::size_t i = 0;
  EXPECT_TRUE(std::holds_alternative<ast::Let>(body[i++]->node));
  EXPECT_EQ(std::get<ast::Assign>(body[i++]->node).name, "x");
  EXPECT_EQ(std::get<ast::CallStmt>(body[i++]->node).callee, "f");
  EXPECT_TRUE(std::holds_alternative<ast::Return>(body[i++]->node));
  EXPECT_TRUE(std::holds_alternative<ast::Wait>(body[i++]->node));
  {
    const auto& wait = std::get<ast::WaitUntil>(body[i++]->node);
    EXPECT_EQ(wait.abort_message, nullptr);
    ASSERT_TRUE(wait.else_block.has_value());
    EXPECT_EQ(wait.else_block->statements.size(), 1U);
  }
  {
    const auto& gait = std::get<ast::Gait>(body[i++]->node);
    EXPECT_EQ(gait.name, "rolling");
    EXPECT_TRUE(gait.args.empty());
  }
  EXPECT_EQ(std::get<ast::Motion>(body[i++]->node).args.size(), 2U);
  EXPECT_EQ(std::get<ast::Set>(body[i++]->node).over, nullptr);
  EXPECT_FALSE(std::get<ast::Compliance>(body[i++]->node).on);
  {
    const auto& on = std::get<ast::Compliance>(body[i++]->node);
    EXPECT_TRUE(on.on);
    EXPECT_TRUE(on.rho.empty());
  }
  EXPECT_EQ(std::get<ast::SimpleCommand>(body[i++]->node).what, ast::Simple::kHold);
  EXPECT_EQ(std::get<ast::SimpleCommand>(body[i++]->node).what, ast::Simple::kStop);
  EXPECT_EQ(std::get<ast::SimpleCommand>(body[i++]->node).what, ast::Simple::kRelease);
  EXPECT_EQ(std::get<ast::SimpleCommand>(body[i++]->node).what, ast::Simple::kResume);
  EXPECT_EQ(std::get<ast::Gains>(body[i++]->node).args.size(), 2U);
  EXPECT_TRUE(std::holds_alternative<ast::Lifetime>(body[i++]->node));
  EXPECT_EQ(std::get<ast::Log>(body[i++]->node).values.size(), 2U);
  EXPECT_TRUE(std::holds_alternative<ast::Mark>(body[i++]->node));
  EXPECT_FALSE(std::get<ast::Assert>(body[i++]->node).require);
  EXPECT_TRUE(std::get<ast::Assert>(body[i++]->node).require);
  EXPECT_TRUE(std::holds_alternative<ast::Abort>(body[i++]->node));
  {
    const auto& loop = std::get<ast::While>(body[i++]->node);
    EXPECT_EQ(Show(*loop.condition), "(< x 10)");
    EXPECT_EQ(Show(*loop.max_iterations), "100");
    EXPECT_EQ(loop.body.statements.size(), 1U);
  }
  ExpectLocation(body[12]->location, 12, 7);  // `stop` after `hold;`
}

TEST(ParserTest, ElseIfChainsNestAsElseBlocksHoldingOneIf) {
  const ParseResult result =
      ParseClean("if a { stop } else if b { hold } else if c {\n  release\n} else { resume }\n");
  const ast::If& top = OnlyStatement<ast::If>(result);
  EXPECT_EQ(Show(*top.condition), "a");
  ASSERT_EQ(top.then_block.statements.size(), 1U);
  ASSERT_TRUE(top.else_block.has_value());
  ASSERT_EQ(top.else_block->statements.size(), 1U);
  ExpectLocation(top.else_block->location, 1, 20);  // the `if` of `else if`
  const auto& second = std::get<ast::If>(top.else_block->statements[0]->node);
  ExpectLocation(top.else_block->statements[0]->location, 1, 20);
  EXPECT_EQ(Show(*second.condition), "b");
  ASSERT_TRUE(second.else_block.has_value());
  const auto& third = std::get<ast::If>(second.else_block->statements[0]->node);
  EXPECT_EQ(Show(*third.condition), "c");
  ASSERT_TRUE(third.else_block.has_value());
  EXPECT_EQ(std::get<ast::SimpleCommand>(third.else_block->statements[0]->node).what,
            ast::Simple::kResume);
  ExpectLocation(third.then_block.end, 3, 1);
}

TEST(ParserTest, IfWithoutElse) {
  const ParseResult result = ParseClean("if x > 1 {\n  stop\n}\nhold\n");
  ASSERT_EQ(result.mission.body.size(), 2U);
  EXPECT_FALSE(std::get<ast::If>(result.mission.body[0]->node).else_block.has_value());
}

TEST(ParserTest, HandlersOfEveryKind) {
  const ParseResult result = ParseClean(R"(on abort { stop }
on timeout { hold }
on fault any { stop }
on fault overheat { stop }
on fault overheat module[i + 1] { stop }
on fault any module[3] {
  release
}
)");
  const auto& handlers = result.mission.handlers;
  ASSERT_EQ(handlers.size(), 6U);
  EXPECT_EQ(handlers[0].kind, ast::HandlerKind::kAbort);
  EXPECT_EQ(handlers[1].kind, ast::HandlerKind::kTimeout);
  EXPECT_EQ(handlers[2].kind, ast::HandlerKind::kFault);
  EXPECT_EQ(handlers[2].fault_kind, "");
  EXPECT_EQ(handlers[2].fault_module, nullptr);
  EXPECT_EQ(handlers[3].fault_kind, "overheat");
  ExpectLocation(handlers[3].fault_kind_location, 4, 10);
  ASSERT_NE(handlers[4].fault_module, nullptr);
  EXPECT_EQ(Show(*handlers[4].fault_module), "(+ i 1)");
  EXPECT_EQ(handlers[5].fault_kind, "");
  EXPECT_EQ(Show(*handlers[5].fault_module), "3");
  EXPECT_EQ(handlers[5].body.statements.size(), 1U);
  EXPECT_TRUE(result.mission.body.empty());
}

TEST(ParserTest, PromptLineWithoutHeader) {
  const ParseResult result = ParseClean("set amplitude = 0.9rad over 2s");
  EXPECT_FALSE(result.mission.header.has_value());
  EXPECT_EQ(result.mission.body.size(), 1U);
}

TEST(ParserTest, HeaderAfterBlankLinesAndWithoutTimeout) {
  const ParseResult result = ParseClean("\n// comment\n\nmission \"a\\tb\"\nstop\n");
  ASSERT_TRUE(result.mission.header.has_value());
  EXPECT_EQ(result.mission.header->name, "a\tb");
  EXPECT_EQ(result.mission.header->timeout, nullptr);
  ExpectLocation(result.mission.header->location, 4, 1);
}

TEST(ParserTest, EmptyMissions) {
  for (std::string_view source : {"", "\n", "// nothing\n\n", "   "}) {
    const ParseResult result = ParseClean(source);
    EXPECT_TRUE(result.mission.body.empty());
  }
}

TEST(ParserTest, StatementsEndAtSemicolonsBraceAndEof) {
  const ParseResult result = ParseClean("repeat 2 { hold; wait 1s }; stop");
  ASSERT_EQ(result.mission.body.size(), 2U);
  EXPECT_EQ(std::get<ast::Repeat>(result.mission.body[0]->node).body.statements.size(), 2U);
}

// ---------------------------------------------------------------------------------------------
// Syntax errors: message and place.

TEST(ParserTest, MissingTimeoutInWaitUntilIsASyntaxError) {
  ExpectOneError("wait until x > 1 else abort \"m\"\n", 1, 18,
                 "'wait until' needs 'timeout <duration>', found the keyword 'else'");
  ExpectOneError("stop\nwait until ready\nstop\n", 2, 17,
                 "'wait until' needs 'timeout <duration>', found end of line");
  ExpectOneError("wait until ready", 1, 17,
                 "'wait until' needs 'timeout <duration>', found end of file");
}

TEST(ParserTest, WaitUntilNeedsAnElse) {
  ExpectOneError("wait until x timeout 5s\n", 1, 24,
                 "'wait until ... timeout' needs an 'else abort \"...\"' or 'else { ... }', "
                 "found end of line");
  ExpectOneError("wait until x timeout 5s else stop\n", 1, 30,
                 "'wait until ... timeout' needs an 'else abort \"...\"' or 'else { ... }', "
                 "found the keyword 'stop'");
}

TEST(ParserTest, WhileNeedsAnIterationCap) {
  ExpectOneError("while x < 3 {\n  x = x + 1\n}\n", 1, 13,
                 "'while' needs an iteration cap: 'while <cond> max <N> { ... }', found '{'");
}

TEST(ParserTest, RepeatNeedsABrace) {
  ExpectOneError("repeat 3 x {\n  stop\n}\n", 1, 10,
                 "expected '{' after the repeat count, found 'x'");
  ExpectOneError("repeat 3\n{ stop }\n", 1, 9,
                 "expected '{' after the repeat count, found end of line");
}

TEST(ParserTest, ComparisonsDoNotChain) {
  ExpectOneError("let x = a < b < c", 1, 15, "comparisons do not chain; use 'and'");
  ExpectOneError("assert 1 == 1 == 1, \"m\"", 1, 15, "comparisons do not chain; use 'and'");
}

TEST(ParserTest, ErrorMessagesNameWhatWasExpectedAndFound) {
  ExpectOneError("stop 5", 1, 6, "expected end of statement after the 'stop' statement, found '5'");
  ExpectOneError("x = 1 2", 1, 7,
                 "expected end of statement after the assignment to 'x', found '2'");
  ExpectOneError("repeat 2 { stop } wait 1s", 1, 19,
                 "expected end of statement after the 'repeat' statement, found the keyword 'wait'");
  ExpectOneError("wait until a timeout 1s else abort \"m\" x", 1, 40,
                 "expected end of statement after the 'wait until' statement, found 'x'");
  ExpectOneError("let = 3", 1, 5, "expected a name after 'let', found '='");
  ExpectOneError("let repeat = 3", 1, 5,
                 "expected a name after 'let', found the keyword 'repeat'");
  ExpectOneError("let x 3", 1, 7, "expected '=' after 'let x', found '3'");
  ExpectOneError("x + 1", 1, 3, "expected '=' or '(' after 'x', found '+'");
  ExpectOneError("wait", 1, 5, "expected an expression after 'wait', found end of file");
  ExpectOneError("let x = 1 +\n", 1, 12, "expected an expression after '+', found end of line");
  ExpectOneError("let x = stop", 1, 9,
                 "expected an expression after '=', found the keyword 'stop'");
  ExpectOneError("let x = (1 + 2", 1, 15,
                 "expected ')' to close the '(' at 1:9, found end of file");
  ExpectOneError("f(1 2)", 1, 5,
                 "expected ',' or ')' after the argument (the '(' is at 1:2), found '2'");
  ExpectOneError("let x = a.", 1, 11, "expected a name after '.', found end of file");
  ExpectOneError("let x = a[1", 1, 12, "expected ']' after the index, found end of file");
  ExpectOneError("let x = a[*", 1, 12, "expected ']' after '[*', found end of file");
  ExpectOneError("if x { stop", 1, 12,
                 "expected '}' to close the block opened at 1:6, found end of file");
  ExpectOneError("if x stop", 1, 6, "expected '{' after the 'if' condition, found the keyword 'stop'");
  ExpectOneError("if x { stop } else stop", 1, 20,
                 "expected '{' or 'if' after 'else', found the keyword 'stop'");
  ExpectOneError("while x max 3 stop", 1, 15,
                 "expected '{' after the 'while' iteration cap, found the keyword 'stop'");
  ExpectOneError("proc f(a b) { }", 1, 10, "expected ',' or ')' after parameter 'a', found 'b'");
  ExpectOneError("proc (a) { }", 1, 6, "expected a procedure name after 'proc', found '('");
  ExpectOneError("proc f() stop", 1, 10,
                 "expected '{' to start the body of proc 'f', found the keyword 'stop'");
  ExpectOneError("on start { }", 1, 4,
                 "expected 'abort', 'timeout' or 'fault' after 'on', found 'start'");
  ExpectOneError("on fault { }", 1, 10,
                 "expected a fault kind or 'any' after 'on fault', found '{'");
  ExpectOneError("on fault module[1] { }", 1, 10,
                 "'on fault' needs a fault kind or 'any' before 'module[...]'");
  ExpectOneError("on abort stop", 1, 10, "expected '{' after 'on abort', found the keyword 'stop'");
  ExpectOneError("mission demo", 1, 9,
                 "expected the mission's name as a string after 'mission', found 'demo'");
  ExpectOneError("stop\nmission \"late\"\n", 2, 1,
                 "the 'mission \"name\"' header must come before everything else");
  ExpectOneError("compliance maybe", 1, 12,
                 "expected 'on' or 'off' after 'compliance', found 'maybe'");
  ExpectOneError("gait 3", 1, 6, "expected a gait name after 'gait', found '3'");
  ExpectOneError("gait rolling amplitude 1", 1, 24, "expected '=' after 'amplitude', found '1'");
  ExpectOneError("gains", 1, 6, "expected a parameter name after 'gains', found end of file");
  ExpectOneError("gains kp = 1,", 1, 14,
                 "expected a parameter name after ',', found end of file");
  ExpectOneError("set = 1", 1, 5, "expected a parameter name after 'set', found '='");
  ExpectOneError("require x \"m\"", 1, 11,
                 "expected ',' and a message after the 'require' condition, found \"m\"");
  ExpectOneError("}", 1, 1, "unexpected '}' with no open block");
  ExpectOneError("if x { stop }\nelse { hold }\n", 2, 1,
                 "'else' must follow the '}' of an 'if' block on the same line");
  ExpectOneError(")", 1, 1, "expected a statement, found ')'");
  ExpectOneError("5s", 1, 1, "expected a statement, found '5s'");
}

TEST(ParserTest, LexerErrorsAreReportedOnceAtTheirPlace) {
  ExpectOneError("let x = 5 @", 1, 11, "unexpected character '@'");
  ExpectOneError("log \"a\\qb\"", 1, 7,
                 "unknown escape '\\q' in string (known: \\\" \\\\ \\n \\t)");
  ExpectOneError("log \"abc\nstop\n", 1, 5, "unterminated string (a string ends on its line)");
  ExpectOneError("wait 8Nm/\nstop", 1, 6, "unit ends in '/' with no unit name after it");
  ExpectOneError("if a && b { stop }", 1, 6, "unexpected character '&' (use 'and')");
}

TEST(ParserTest, ALexerErrorOpeningTheLineAfterAnErrorIsReported) {
  struct Case {
    std::string_view source;
    int second_error_line;
  };
  for (const Case& c : {Case{"let x = )\n@ stop\nhold\n", 2}, Case{"}@\nhold\n", 1},
                        Case{"repeat 3\n@\nhold\n", 2}, Case{"let x = )\n\"\\q\"\n", 2}}) {
    const ParseResult result = Parse(c.source);
    ASSERT_EQ(result.errors.size(), 2U) << c.source << "\n" << ErrorsOf(result);
    EXPECT_EQ(result.errors[1].location.line, c.second_error_line) << c.source;
  }
  // Another statement's error after it is found too.
  const ParseResult result = Parse("}\nlet = 1\n");
  ASSERT_EQ(result.errors.size(), 2U) << ErrorsOf(result);
}

TEST(ParserTest, ProcAndHandlersOnlyAtTopLevel) {
  const ParseResult result = Parse(R"(repeat 2 {
  proc inner() {
    wait
  }
  on abort { stop }
}
stop
)");
  // The misplaced declarations are reported, and so is the error inside the misplaced proc.
  ASSERT_EQ(result.errors.size(), 3U) << ErrorsOf(result);
  EXPECT_EQ(result.errors[0].message, "'proc' is only allowed at the top level, not inside a block");
  ExpectLocation(result.errors[0].location, 2, 3);
  EXPECT_EQ(result.errors[1].message, "expected an expression after 'wait', found end of line");
  ExpectLocation(result.errors[1].location, 3, 9);
  EXPECT_EQ(result.errors[2].message,
            "'on' handlers are only allowed at the top level, not inside a block");
  ExpectLocation(result.errors[2].location, 5, 3);
  EXPECT_TRUE(result.mission.procedures.empty());
  EXPECT_TRUE(result.mission.handlers.empty());
}

// ---------------------------------------------------------------------------------------------
// Recovery.

TEST(ParserTest, EverySyntaxErrorOfAFileIsReportedOnce) {
  const ParseResult result = Parse(R"(mission "errors" timeout 10min
require chain.count == , "count"
let ok = 1
wait until ready else abort "no timeout"
repeat 3 x {
  wait 1s 2s
  gait
}
while ok { stop }
let y = a < b < c
proc p( { stop }
stop
)");
  const std::vector<std::pair<int, int>> expected_places = {
      {2, 24}, {4, 18}, {5, 10}, {6, 11}, {7, 7}, {9, 10}, {10, 15}, {11, 9}};
  ASSERT_EQ(result.errors.size(), expected_places.size()) << ErrorsOf(result);
  for (std::size_t i = 0; i < expected_places.size(); ++i) {
    EXPECT_EQ(result.errors[i].location.line, expected_places[i].first) << ErrorsOf(result);
    EXPECT_EQ(result.errors[i].location.column, expected_places[i].second) << ErrorsOf(result);
  }
  EXPECT_EQ(result.errors[1].message,
            "'wait until' needs 'timeout <duration>', found the keyword 'else'");
  EXPECT_EQ(result.errors[2].message, "expected '{' after the repeat count, found 'x'");
  EXPECT_EQ(result.errors[5].message,
            "'while' needs an iteration cap: 'while <cond> max <N> { ... }', found '{'");
  EXPECT_EQ(result.errors[6].message, "comparisons do not chain; use 'and'");
}

TEST(ParserTest, RecoveryDoesNotCascade) {
  // An unclosed parenthesis: the statements after it are not reported too.
  ExpectOneError("slither(0.6rad, 5s\nset amplitude = 1rad\nwait 1s\nstop\n", 2, 1,
                 "expected ',' or ')' after the argument (the '(' is at 1:8), found the keyword 'set'");
  // A broken condition: the block is still parsed, its `}` is not stray, the else is kept.
  ExpectOneError("if x == { stop } else { hold }\nstop\n", 1, 9,
                 "expected an expression after '==', found '{'");
  // An unclosed parenthesis inside a block does not swallow the block's `}`.
  ExpectOneError("repeat 3 {\n  log (1 +\n}\nstop\n", 3, 1,
                 "expected an expression after '+', found '}'");
  // A broken header with the block on the next lines: the block's contents are skipped with it.
  ExpectOneError("while x\n{\n  stop\n}\nstop\n", 1, 8,
                 "'while' needs an iteration cap: 'while <cond> max <N> { ... }', found end of line");
  // A bad character in the middle of an expression is one error.
  ExpectOneError("let x = 1 + @ + 2\nstop\n", 1, 13, "unexpected character '@'");
  // Errors inside a block with a broken header are still found, once each.
  const ParseResult result = Parse("repeat x y {\n  wait\n  stop 1\n}\nstop\n");
  ASSERT_EQ(result.errors.size(), 3U) << ErrorsOf(result);
  ExpectLocation(result.errors[0].location, 1, 10);
  ExpectLocation(result.errors[1].location, 2, 7);
  ExpectLocation(result.errors[2].location, 3, 8);
}

TEST(ParserTest, UnclosedBlocksAreOneError) {
  const ParseResult result = Parse("repeat 1 {\n  repeat 2 {\n    if x {\n      stop\n");
  ASSERT_EQ(result.errors.size(), 1U) << ErrorsOf(result);
  EXPECT_EQ(result.errors[0].message,
            "expected '}' to close the block opened at 3:10, found end of file");
}

// ---------------------------------------------------------------------------------------------
// Nesting limit.

std::string Repeated(std::string_view piece, int times) {
  std::string out;
  for (int i = 0; i < times; ++i) out += piece;
  return out;
}

const std::string kTooDeep = "nesting deeper than 64 levels of blocks or expressions";

TEST(ParserTest, NestingJustBelowTheLimitParses) {
  // Each parenthesis, call, index and unary operator is one level, and so is each block.
  ParseClean("let x = " + Repeated("(", kMaxNesting) + "1" + Repeated(")", kMaxNesting));
  ParseClean("repeat 1 { let x = " + Repeated("(", kMaxNesting - 1) + "1" +
             Repeated(")", kMaxNesting - 1) + " }");
  ParseClean("let x = " + Repeated("-", kMaxNesting) + "1");
  // Each block is one level.
  ParseClean(Repeated("repeat 1 {\n", kMaxNesting) + "stop\n" + Repeated("}\n", kMaxNesting));
  ParseClean("let x = " + Repeated("1 + ", kMaxNesting - 1) + "1");
}

TEST(ParserTest, DeepParenthesesAreOneErrorNotAStackOverflow) {
  // Reported at the parenthesis that is one too many.
  ExpectOneError("let x = " + Repeated("(", kMaxNesting + 1) + "1" +
                     Repeated(")", kMaxNesting + 1),
                 1, 8 + kMaxNesting + 1, kTooDeep);
  ExpectOneError("repeat 1 { let x = " + Repeated("(", kMaxNesting) + "1" +
                     Repeated(")", kMaxNesting) + " }",
                 1, 19 + kMaxNesting, kTooDeep);
  // No closing parentheses, and far deeper than the limit.
  const ParseResult result = Parse("let x = " + Repeated("(", 200000));
  ASSERT_EQ(result.errors.size(), 1U) << ErrorsOf(result);
  EXPECT_EQ(result.errors[0].message, kTooDeep);
  const ParseResult calls = Parse("let x = " + Repeated("f(", 200000));
  ASSERT_EQ(calls.errors.size(), 1U) << ErrorsOf(calls);
  const ParseResult indexes = Parse("let x = " + Repeated("a[", 200000));
  ASSERT_EQ(indexes.errors.size(), 1U) << ErrorsOf(indexes);
}

TEST(ParserTest, DeepBlocksAreOneError) {
  const std::string deep =
      Repeated("repeat 1 {\n", 1000) + "stop\n" + Repeated("}\n", 1000) + "hold\n";
  const ParseResult result = Parse(deep);
  ASSERT_EQ(result.errors.size(), 1U) << ErrorsOf(result);
  EXPECT_EQ(result.errors[0].message, kTooDeep);
  ExpectLocation(result.errors[0].location, kMaxNesting + 1, 10);
  // The statement after the deep one is still parsed.
  ASSERT_EQ(result.mission.body.size(), 1U);
  EXPECT_TRUE(std::holds_alternative<ast::SimpleCommand>(result.mission.body[0]->node));

  const ParseResult braces = Parse(Repeated("{", 200000));
  EXPECT_EQ(braces.errors.size(), 1U) << ErrorsOf(braces);
  const ParseResult unclosed = Parse(Repeated("if x {", 200000));
  EXPECT_EQ(unclosed.errors.size(), 1U) << ErrorsOf(unclosed);
}

TEST(ParserTest, LongOperatorChainsAreCappedLikeNesting) {
  // No recursion in the parser, but the tree would be as deep as the chain is long (and the
  // checker and the destructors recurse over it).
  const ParseResult sum = Parse("let x = " + Repeated("1 + ", 200000) + "1\nstop\n");
  ASSERT_EQ(sum.errors.size(), 1U) << ErrorsOf(sum);
  EXPECT_EQ(sum.errors[0].message, kTooDeep);
  EXPECT_EQ(sum.mission.body.size(), 1U);  // `stop`
  EXPECT_EQ(Parse("let x = " + Repeated("not ", 200000) + "a").errors.size(), 1U);
  EXPECT_EQ(Parse("let x = " + Repeated("-", 200000) + "a").errors.size(), 1U);
  EXPECT_EQ(Parse("let x = a" + Repeated(" and a", 200000)).errors.size(), 1U);
}

TEST(ParserTest, LongElseIfChainsAreCapped) {
  std::string chain = "if a { stop }";
  for (int i = 0; i < 5000; ++i) chain += " else if a { stop }";
  const ParseResult result = Parse(chain + "\nhold\n");
  ASSERT_EQ(result.errors.size(), 1U) << ErrorsOf(result);
  EXPECT_EQ(result.errors[0].message, kTooDeep);
  ParseClean("if a { stop }" + Repeated(" else if a { stop }", 30));
}

// ---------------------------------------------------------------------------------------------
// Robustness.

void ExpectLocationsInside(std::string_view source, const ParseResult& result) {
  for (const Diagnostic& d : result.errors) {
    ASSERT_LE(d.location.offset, source.size());
    ASSERT_GE(d.location.line, 1);
    ASSERT_GE(d.location.column, 1);
    ASSERT_FALSE(d.message.empty());
    ASSERT_EQ(d.message.find('\n'), std::string::npos) << d.message;
  }
}

TEST(ParserTest, EveryPrefixOfTheExampleParsesWithoutCrashing) {
  for (std::size_t n = 0; n <= kExample.size(); ++n) {
    const std::string prefix(kExample.substr(0, n));
    const ParseResult result = Parse(prefix);
    ASSERT_NO_FATAL_FAILURE(ExpectLocationsInside(prefix, result)) << n;
  }
}

TEST(ParserTest, EverySuffixOfTheExampleParsesWithoutCrashing) {
  for (std::size_t n = 0; n <= kExample.size(); ++n) {
    const std::string suffix(kExample.substr(n));
    const ParseResult result = Parse(suffix);
    ASSERT_NO_FATAL_FAILURE(ExpectLocationsInside(suffix, result)) << n;
  }
}

TEST(ParserTest, ArbitraryBytesParseWithoutCrashing) {
  constexpr std::string_view kPieces[] = {
      "(", ")", "{", "}", "[", "]", "*", ",", ".", ";", "\n", " ", "=", "<", "-", "not ",
      "wait ", "until ", "timeout ", "else ", "abort ", "if ", "repeat ", "while ", "max ",
      "proc ", "on ", "fault ", "module", "x", "1s", "\"s\"", "gait ", "compliance ", "off",
      "let ", "mission ", "@", "\"", "and ", "or ", "f(", "\0"};
  uint32_t state = 987654321;
  const auto next = [&state] {
    state = state * 1664525U + 1013904223U;
    return state >> 8;
  };
  for (int round = 0; round < 3000; ++round) {
    std::string text;
    const uint32_t pieces = next() % 40;
    for (uint32_t i = 0; i < pieces; ++i) {
      const std::string_view piece = kPieces[next() % std::size(kPieces)];
      text += piece.empty() ? std::string_view("\0", 1) : piece;
    }
    const ParseResult result = Parse(text);
    ASSERT_NO_FATAL_FAILURE(ExpectLocationsInside(text, result)) << "round " << round;
  }
}

}  // namespace
}  // namespace snake::scripting
