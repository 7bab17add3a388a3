// The mission language's parser (scripting/LANGUAGE.md, "Grammar"): recursive descent for
// statements, one function per precedence level for expressions, clox-style panic mode.
//
// Error handling: the first error of a statement sets panic_, which silences the errors that
// follow from it; the statement is dropped and Synchronize() skips to the next statement. Block
// statements (if, repeat, while, proc, on, wait until ... else { }) whose header is broken
// still parse their block, so errors inside it are reported and its `}` does not look stray.
#include <algorithm>
#include <initializer_list>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "snake/scripting/ast.h"
#include "snake/scripting/parser.h"
#include "snake/scripting/token.h"

namespace snake::scripting {

namespace {

using ast::ExprPtr;
using ast::StmtPtr;

/// An expression and the height of its tree (operator levels above the leaves: 0 for `1` or
/// `a.b`, 1 for `-a` or `f(x)`): capped like the parser's recursion, since the checker, the
/// compiler and the destructors recurse over the tree.
struct Parsed {
  ExprPtr expr;
  int height = 0;
  explicit operator bool() const { return expr != nullptr; }
};

bool IsComparison(TokenKind kind) {
  switch (kind) {
    case TokenKind::kEqualEqual:
    case TokenKind::kBangEqual:
    case TokenKind::kLess:
    case TokenKind::kLessEqual:
    case TokenKind::kGreater:
    case TokenKind::kGreaterEqual: return true;
    default: return false;
  }
}

bool IsKeyword(TokenKind kind) {
  return kind >= TokenKind::kMission && kind <= TokenKind::kFalse;
}

/// Tokens that begin a statement (or a top-level declaration): where Synchronize() resumes.
bool StartsStatement(TokenKind kind) {
  switch (kind) {
    case TokenKind::kMission:
    case TokenKind::kRequire:
    case TokenKind::kAssert:
    case TokenKind::kLet:
    case TokenKind::kIf:
    case TokenKind::kRepeat:
    case TokenKind::kWhile:
    case TokenKind::kProc:
    case TokenKind::kReturn:
    case TokenKind::kWait:
    case TokenKind::kAbort:
    case TokenKind::kOn:
    case TokenKind::kResume:
    case TokenKind::kGait:
    case TokenKind::kSet:
    case TokenKind::kCompliance:
    case TokenKind::kMotion:
    case TokenKind::kHold:
    case TokenKind::kStop:
    case TokenKind::kRelease:
    case TokenKind::kGains:
    case TokenKind::kLifetime:
    case TokenKind::kLog:
    case TokenKind::kMark: return true;
    default: return false;
  }
}

/// How a token is named in a message: 'x', "a string", end of line, end of file. Long lexemes
/// are cut and control bytes replaced, so a message stays one short line.
std::string Describe(const Token& token, bool mark_keywords = true) {
  switch (token.kind) {
    case TokenKind::kNewline: return "end of line";
    case TokenKind::kEof: return "end of file";
    default: break;
  }
  constexpr std::size_t kLongest = 32;
  std::string text;
  for (const char c : token.lexeme.substr(0, kLongest)) {
    const auto byte = static_cast<unsigned char>(c);
    text += (byte < 0x20 || byte == 0x7f) ? '?' : c;
  }
  if (token.lexeme.size() > kLongest) text += "...";
  if (token.kind == TokenKind::kString) return text;  // it has its own quotes
  if (mark_keywords && (IsKeyword(token.kind) || token.kind == TokenKind::kOff)) {
    return "the keyword '" + text + "'";
  }
  return "'" + text + "'";
}

std::string Where(const SourceLocation& at) {
  return std::to_string(at.line) + ":" + std::to_string(at.column);
}

std::string DecodeString(std::string_view lexeme) {
  // The lexer has checked the quotes and the escapes.
  if (lexeme.size() >= 2) lexeme = lexeme.substr(1, lexeme.size() - 2);
  std::string out;
  out.reserve(lexeme.size());
  for (std::size_t i = 0; i < lexeme.size(); ++i) {
    if (lexeme[i] != '\\' || i + 1 == lexeme.size()) {
      out += lexeme[i];
      continue;
    }
    const char escaped = lexeme[++i];
    switch (escaped) {
      case 'n': out += '\n'; break;
      case 't': out += '\t'; break;
      default: out += escaped; break;  // \" and \\ .
    }
  }
  return out;
}

class Parser {
 public:
  explicit Parser(std::string_view source) : lexer_(source) { Advance(); }

  ParseResult Run();

 private:
  /// Counts one level of blocks or expression recursion; past kMaxNesting it reports an error
  /// instead of letting the C++ stack grow without bound.
  class NestingGuard {
   public:
    explicit NestingGuard(Parser& parser) : parser_(parser) {
      ok_ = ++parser_.depth_ <= kMaxNesting;
      if (!ok_) parser_.ErrorAtCurrent(TooDeepMessage());
    }
    ~NestingGuard() { --parser_.depth_; }
    NestingGuard(const NestingGuard&) = delete;
    NestingGuard& operator=(const NestingGuard&) = delete;
    [[nodiscard]] bool ok() const { return ok_; }

   private:
    Parser& parser_;
    bool ok_ = false;
  };

  static std::string TooDeepMessage() {
    return "nesting deeper than " + std::to_string(kMaxNesting) +
           " levels of blocks or expressions";
  }

  // Tokens.
  void Advance();
  [[nodiscard]] bool Check(TokenKind kind) const { return current_.kind == kind; }
  bool Match(TokenKind kind);
  bool Expect(TokenKind kind, std::string_view expected);
  bool ExpectName(std::string_view expected);
  void SkipNewlines();
  [[nodiscard]] bool AtStatementBoundary() const;

  // Errors.
  void ErrorAt(const Token& token, std::string message);
  void ErrorAtCurrent(std::string message) { ErrorAt(current_, std::move(message)); }
  /// An error after which parsing goes on as if the construct were right (proc inside a
  /// block, a late mission header): the errors inside it are still worth reporting.
  void ReportAndContinue(const Token& token, std::string message);
  void Synchronize();

  // Top level and statements.
  void ParseHeader(bool misplaced);
  void ParseProcedure(bool misplaced);
  void ParseHandler(bool misplaced);
  void ParseStatementInto(std::vector<StmtPtr>& out, bool top_level);
  StmtPtr ParseStatement(bool top_level);
  bool ExpectEnd(std::string_view after);

  enum class BodyResult : uint8_t { kOk, kRecovered, kFailed };
  BodyResult ParseBody(bool header_ok, std::string_view expected_brace, ast::Block& out);
  bool ParseBlock(ast::Block& out);

  StmtPtr MakeStmt(const Token& first, auto node);
  StmtPtr ParseLet(const Token& first);
  StmtPtr ParseAssignOrCall(const Token& first);
  StmtPtr ParseIf(const Token& first);
  StmtPtr ParseRepeat(const Token& first);
  StmtPtr ParseWhile(const Token& first);
  StmtPtr ParseWait(const Token& first);
  StmtPtr ParseGaitOrMotion(const Token& first);
  StmtPtr ParseSet(const Token& first);
  StmtPtr ParseCompliance(const Token& first);
  StmtPtr ParseGains(const Token& first);
  StmtPtr ParseLog(const Token& first);
  StmtPtr ParseAssert(const Token& first);
  StmtPtr ParseSingleExpression(const Token& first);
  bool ParseNamedArgs(std::vector<ast::NamedArg>& out, std::string_view after);

  // Expressions, lowest precedence first.
  Parsed ParseExpression();
  Parsed ParseOr();
  Parsed ParseAnd();
  Parsed ParseNot();
  Parsed ParseCompare();
  Parsed ParseSum();
  Parsed ParseProduct();
  Parsed ParseUnary();
  Parsed ParsePrimary();
  Parsed ParsePath(const Token& first);
  bool ParseIndex(ast::PathSegment& segment, int& height);
  bool ParseArguments(std::vector<ExprPtr>& out, int& height, const Token& open);
  Parsed ParseLeftAssociative(Parsed (Parser::*operand)(), std::initializer_list<TokenKind> ops);
  Parsed Finish(SourceLocation at, auto node, int height, const Token& blame);

  Lexer lexer_;
  Token current_;
  Token previous_;
  std::vector<Diagnostic> errors_;
  ast::Mission mission_;
  bool panic_ = false;
  int depth_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Tokens and errors.

void Parser::Advance() {
  previous_ = current_;
  for (;;) {
    current_ = lexer_.Next();
    if (current_.kind != TokenKind::kError) return;
    ErrorAt(current_, std::string(current_.error));
  }
}

bool Parser::Match(TokenKind kind) {
  if (!Check(kind)) return false;
  Advance();
  return true;
}

bool Parser::Expect(TokenKind kind, std::string_view expected) {
  if (Match(kind)) return true;
  ErrorAtCurrent("expected " + std::string(expected) + ", found " + Describe(current_));
  return false;
}

bool Parser::ExpectName(std::string_view expected) {
  if (Expect(TokenKind::kName, expected)) return true;
  // A keyword where a name belongs was meant as a name: skip it, or Synchronize() would stop
  // at it and parse it as the next statement.
  if (IsKeyword(current_.kind)) Advance();
  return false;
}

void Parser::SkipNewlines() {
  while (Check(TokenKind::kNewline)) Advance();
}

bool Parser::AtStatementBoundary() const {
  return Check(TokenKind::kNewline) || Check(TokenKind::kSemicolon) ||
         Check(TokenKind::kRightBrace) || Check(TokenKind::kEof);
}

void Parser::ErrorAt(const Token& token, std::string message) {
  if (panic_) return;
  panic_ = true;
  errors_.push_back({Severity::kError, token.location, std::move(message)});
}

void Parser::ReportAndContinue(const Token& token, std::string message) {
  ErrorAt(token, std::move(message));
  panic_ = false;
}

void Parser::Synchronize() {
  // Skip to the end of the broken statement: a newline or `;` (consumed), the `}` of the
  // enclosing block, or a keyword that starts a statement. A `{ ... }` group met on the way is
  // skipped whole, so its `}` does not end the enclosing block.
  int braces = 0;
  while (!Check(TokenKind::kEof)) {
    switch (current_.kind) {
      case TokenKind::kNewline:
      case TokenKind::kSemicolon:
        if (braces == 0) {
          // Panic ends before the next token is read: a bad character opening the next line is
          // a new error, not an echo.
          panic_ = false;
          Advance();
          return;
        }
        break;
      case TokenKind::kLeftBrace: ++braces; break;
      case TokenKind::kRightBrace:
        if (braces == 0) {
          panic_ = false;
          return;
        }
        --braces;
        break;
      default:
        // The `if` of an `else if` belongs to the broken statement.
        if (braces == 0 && StartsStatement(current_.kind) && previous_.kind != TokenKind::kElse) {
          panic_ = false;
          return;
        }
        break;
    }
    Advance();
  }
  // At the end of the file panic_ stays set: an unclosed block reported now would only be an
  // echo of the error that made us skip to here.
}

// ---------------------------------------------------------------------------------------------
// Top level.

ParseResult Parser::Run() {
  SkipNewlines();
  if (Check(TokenKind::kMission)) {
    ParseHeader(/*misplaced=*/false);
    if (panic_) Synchronize();
  }
  for (;;) {
    SkipNewlines();
    if (Check(TokenKind::kEof)) break;
    if (Check(TokenKind::kRightBrace)) {
      ErrorAtCurrent("unexpected '}' with no open block");
      panic_ = false;
      Advance();
      continue;
    }
    ParseStatementInto(mission_.body, /*top_level=*/true);
  }
  return {std::move(mission_), std::move(errors_)};
}

void Parser::ParseHeader(bool misplaced) {
  const Token first = current_;
  if (misplaced) {
    ReportAndContinue(first, "the 'mission \"name\"' header must come before everything else");
  }
  Advance();
  const std::size_t errors_before = errors_.size();
  ast::Header header;
  header.location = first.location;
  if (!Check(TokenKind::kString)) {
    ErrorAtCurrent("expected the mission's name as a string after 'mission', found " +
                   Describe(current_));
    return;
  }
  header.name = DecodeString(current_.lexeme);
  Advance();
  if (Match(TokenKind::kTimeout)) {
    Parsed timeout = ParseExpression();
    if (!timeout) return;
    header.timeout = std::move(timeout.expr);
  }
  if (!ExpectEnd("the mission header")) return;
  if (!misplaced && errors_.size() == errors_before) mission_.header = std::move(header);
}

void Parser::ParseProcedure(bool misplaced) {
  const Token first = current_;
  if (misplaced) {
    ReportAndContinue(first, "'proc' is only allowed at the top level, not inside a block");
  }
  Advance();
  const std::size_t errors_before = errors_.size();
  ast::Procedure proc;
  bool header_ok = false;
  const Token name = current_;
  if (ExpectName("a procedure name after 'proc'")) {
    proc.name = name.lexeme;
    proc.location = name.location;
    header_ok = Expect(TokenKind::kLeftParen, "'(' after 'proc " + std::string(name.lexeme) + "'");
    if (header_ok && !Match(TokenKind::kRightParen)) {
      for (bool first_param = true;; first_param = false) {
        const Token param = current_;
        if (!ExpectName(first_param ? "a parameter name or ')'" : "a parameter name after ','")) {
          header_ok = false;
          break;
        }
        proc.params.push_back(param.lexeme);
        proc.param_locations.push_back(param.location);
        // An optional type: `name: rad`, `name: Nm/rad`, `name: bool` (the checker resolves it).
        std::string_view type;
        if (Match(TokenKind::kColon)) {
          const Token type_start = current_;
          if (!ExpectName("a unit, 'bool', 'string' or 'number' after ':'")) {
            header_ok = false;
            break;
          }
          Token last = type_start;
          while (Check(TokenKind::kStar) || Check(TokenKind::kSlash)) {
            Advance();
            last = current_;
            if (!ExpectName("a unit name after '*' or '/'")) {
              header_ok = false;
              break;
            }
          }
          if (!header_ok) break;
          type = std::string_view(type_start.lexeme.data(),
                                  static_cast<std::size_t>(last.lexeme.data() + last.lexeme.size() - type_start.lexeme.data()));
        }
        proc.param_types.push_back(type);
        if (Match(TokenKind::kComma)) continue;
        header_ok = Expect(TokenKind::kRightParen,
                           "',' or ')' after parameter '" + std::string(param.lexeme) + "'");
        break;
      }
    }
  }
  const std::string expected_brace =
      "'{' to start the body of proc '" + std::string(proc.name) + "'";
  if (ParseBody(header_ok, expected_brace, proc.body) == BodyResult::kFailed) return;
  if (!ExpectEnd("proc '" + std::string(proc.name) + "'")) return;
  if (!misplaced && errors_.size() == errors_before) mission_.procedures.push_back(std::move(proc));
}

void Parser::ParseHandler(bool misplaced) {
  const Token first = current_;
  if (misplaced) {
    ReportAndContinue(first, "'on' handlers are only allowed at the top level, not inside a block");
  }
  Advance();
  const std::size_t errors_before = errors_.size();
  ast::Handler handler;
  handler.location = first.location;
  bool header_ok = true;
  std::string what;
  if (Match(TokenKind::kAbort)) {
    handler.kind = ast::HandlerKind::kAbort;
    what = "'on abort'";
  } else if (Match(TokenKind::kTimeout)) {
    handler.kind = ast::HandlerKind::kTimeout;
    what = "'on timeout'";
  } else if (Match(TokenKind::kFault)) {
    handler.kind = ast::HandlerKind::kFault;
    what = "the 'on fault' selector";
    const Token kind = current_;
    if (Match(TokenKind::kAny) || Match(TokenKind::kName)) {
      handler.fault_kind = kind.kind == TokenKind::kAny ? std::string_view{} : kind.lexeme;
      handler.fault_kind_location = kind.location;
      if (kind.kind == TokenKind::kName && kind.lexeme == "module" &&
          Check(TokenKind::kLeftBracket)) {
        ErrorAt(kind, "'on fault' needs a fault kind or 'any' before 'module[...]'");
        header_ok = false;
      } else if (Check(TokenKind::kName) && current_.lexeme == "module") {
        Advance();
        if (Expect(TokenKind::kLeftBracket, "'[' after 'module'")) {
          Parsed module = ParseExpression();
          header_ok = module && Expect(TokenKind::kRightBracket, "']' after the module index");
          handler.fault_module = std::move(module.expr);
        } else {
          header_ok = false;
        }
      }
    } else {
      ErrorAtCurrent("expected a fault kind or 'any' after 'on fault', found " +
                     Describe(current_));
      header_ok = false;
    }
  } else {
    ErrorAtCurrent("expected 'abort', 'timeout' or 'fault' after 'on', found " +
                   Describe(current_));
    header_ok = false;
    what = "'on'";
  }
  if (ParseBody(header_ok, "'{' after " + what, handler.body) == BodyResult::kFailed) return;
  if (!ExpectEnd("the handler")) return;
  if (!misplaced && errors_.size() == errors_before) mission_.handlers.push_back(std::move(handler));
}

void Parser::ParseStatementInto(std::vector<StmtPtr>& out, bool top_level) {
  const Token before = current_;
  StmtPtr statement = ParseStatement(top_level);
  if (statement) out.push_back(std::move(statement));
  if (panic_) Synchronize();
  // Every round must consume something, whatever the input.
  if (current_.location.offset == before.location.offset && current_.kind == before.kind &&
      !Check(TokenKind::kEof) && !Check(TokenKind::kRightBrace)) {
    Advance();
  }
}

StmtPtr Parser::ParseStatement(bool top_level) {
  // proc, on and mission add to mission_ themselves (or report that they are misplaced).
  const Token first = current_;
  switch (first.kind) {
    case TokenKind::kProc:
      ParseProcedure(/*misplaced=*/!top_level);
      return nullptr;
    case TokenKind::kOn:
      ParseHandler(/*misplaced=*/!top_level);
      return nullptr;
    case TokenKind::kMission:
      ParseHeader(/*misplaced=*/true);
      return nullptr;
    case TokenKind::kElse:
      ErrorAtCurrent("'else' must follow the '}' of an 'if' block on the same line");
      return nullptr;
    default: break;
  }

  const std::size_t errors_before = errors_.size();
  StmtPtr statement;
  std::string after;
  switch (first.kind) {
    case TokenKind::kLet: statement = ParseLet(first); break;
    case TokenKind::kName: statement = ParseAssignOrCall(first); break;
    case TokenKind::kIf: statement = ParseIf(first); break;
    case TokenKind::kRepeat: statement = ParseRepeat(first); break;
    case TokenKind::kWhile: statement = ParseWhile(first); break;
    case TokenKind::kWait: statement = ParseWait(first); break;
    case TokenKind::kGait:
    case TokenKind::kMotion: statement = ParseGaitOrMotion(first); break;
    case TokenKind::kSet: statement = ParseSet(first); break;
    case TokenKind::kCompliance: statement = ParseCompliance(first); break;
    case TokenKind::kGains: statement = ParseGains(first); break;
    case TokenKind::kLog: statement = ParseLog(first); break;
    case TokenKind::kAssert:
    case TokenKind::kRequire: statement = ParseAssert(first); break;
    case TokenKind::kLifetime:
    case TokenKind::kMark:
    case TokenKind::kAbort: statement = ParseSingleExpression(first); break;
    case TokenKind::kReturn:
      Advance();
      statement = MakeStmt(first, ast::Return{});
      break;
    case TokenKind::kHold:
    case TokenKind::kStop:
    case TokenKind::kRelease:
    case TokenKind::kResume: {
      Advance();
      ast::Simple what = ast::Simple::kStop;
      if (first.kind == TokenKind::kHold) what = ast::Simple::kHold;
      if (first.kind == TokenKind::kRelease) what = ast::Simple::kRelease;
      if (first.kind == TokenKind::kResume) what = ast::Simple::kResume;
      statement = MakeStmt(first, ast::SimpleCommand{what});
      break;
    }
    default:
      ErrorAtCurrent("expected a statement, found " + Describe(current_));
      return nullptr;
  }
  if (panic_) return nullptr;

  if (first.kind == TokenKind::kName) {
    const bool is_call = statement && std::holds_alternative<ast::CallStmt>(statement->node);
    after = (is_call ? "the call to '" : "the assignment to '") + std::string(first.lexeme) + "'";
  } else if (first.kind == TokenKind::kWait && statement &&
             std::holds_alternative<ast::WaitUntil>(statement->node)) {
    after = "the 'wait until' statement";
  } else {
    after = "the '" + std::string(first.lexeme) + "' statement";
  }
  if (!ExpectEnd(after)) return nullptr;
  // A statement whose header was broken but whose block was parsed (for its errors) is dropped.
  if (errors_.size() != errors_before) return nullptr;
  return statement;
}

bool Parser::ExpectEnd(std::string_view after) {
  if (Match(TokenKind::kNewline) || Match(TokenKind::kSemicolon)) return true;
  // Only ParseBody's recovery consumes a newline inside a statement; it was the end.
  if (previous_.kind == TokenKind::kNewline) return true;
  if (Check(TokenKind::kRightBrace) || Check(TokenKind::kEof)) return true;
  ErrorAtCurrent("expected end of statement after " + std::string(after) + ", found " +
                 Describe(current_));
  return false;
}

Parser::BodyResult Parser::ParseBody(bool header_ok, std::string_view expected_brace,
                                     ast::Block& out) {
  if (header_ok && !Check(TokenKind::kLeftBrace)) {
    ErrorAtCurrent("expected " + std::string(expected_brace) + ", found " + Describe(current_));
    header_ok = false;
  }
  if (!header_ok) {
    // The header's error is reported; look for the block on this line or at the start of the
    // next one (a misplaced `{`) and parse it anyway.
    while (!Check(TokenKind::kLeftBrace) && !AtStatementBoundary()) Advance();
    if (Check(TokenKind::kNewline)) {
      // Without a block the newline ended the broken statement: resume at the next one
      // (ExpectEnd accepts the consumed newline).
      panic_ = false;
      Advance();
      if (!Check(TokenKind::kLeftBrace)) return BodyResult::kFailed;
    }
    if (!Check(TokenKind::kLeftBrace)) return BodyResult::kFailed;
    panic_ = false;
  }
  if (!ParseBlock(out)) return BodyResult::kFailed;
  return header_ok ? BodyResult::kOk : BodyResult::kRecovered;
}

bool Parser::ParseBlock(ast::Block& out) {
  const NestingGuard guard(*this);
  if (!guard.ok()) return false;
  const Token open = current_;
  out.location = open.location;
  Advance();  // `{`, checked by the caller
  for (;;) {
    SkipNewlines();
    if (Check(TokenKind::kRightBrace)) {
      out.end = current_.location;
      Advance();
      return true;
    }
    if (Check(TokenKind::kEof)) {
      ErrorAtCurrent("expected '}' to close the block opened at " + Where(open.location) +
                     ", found end of file");
      return false;
    }
    ParseStatementInto(out.statements, /*top_level=*/false);
  }
}

// ---------------------------------------------------------------------------------------------
// Statements.

StmtPtr Parser::MakeStmt(const Token& first, auto node) {
  auto statement = std::make_unique<ast::Stmt>();
  statement->location = first.location;
  statement->node = std::move(node);
  return statement;
}

StmtPtr Parser::ParseLet(const Token& first) {
  Advance();
  const Token name = current_;
  if (!ExpectName("a name after 'let'")) return nullptr;
  if (!Expect(TokenKind::kEqual, "'=' after 'let " + std::string(name.lexeme) + "'")) {
    return nullptr;
  }
  Parsed value = ParseExpression();
  if (!value) return nullptr;
  return MakeStmt(first, ast::Let{name.lexeme, std::move(value.expr)});
}

StmtPtr Parser::ParseAssignOrCall(const Token& first) {
  Advance();
  if (Match(TokenKind::kEqual)) {
    Parsed value = ParseExpression();
    if (!value) return nullptr;
    return MakeStmt(first, ast::Assign{first.lexeme, std::move(value.expr)});
  }
  if (Check(TokenKind::kLeftParen)) {
    const NestingGuard guard(*this);
    if (!guard.ok()) return nullptr;
    const Token open = current_;
    Advance();
    ast::CallStmt call{first.lexeme, {}};
    int height = 0;
    if (!ParseArguments(call.args, height, open)) return nullptr;
    return MakeStmt(first, std::move(call));
  }
  ErrorAtCurrent("expected '=' or '(' after '" + std::string(first.lexeme) + "', found " +
                 Describe(current_));
  return nullptr;
}

StmtPtr Parser::ParseIf(const Token& first) {
  Advance();
  bool ok = true;
  ast::If node;
  Parsed condition = ParseExpression();
  node.condition = std::move(condition.expr);
  switch (ParseBody(node.condition != nullptr, "'{' after the 'if' condition", node.then_block)) {
    case BodyResult::kFailed: return nullptr;
    case BodyResult::kRecovered: ok = false; break;
    case BodyResult::kOk: break;
  }
  if (Match(TokenKind::kElse)) {
    if (Check(TokenKind::kIf)) {
      // `else if` is an else block holding one If; it nests like a block.
      const NestingGuard guard(*this);
      if (!guard.ok()) return nullptr;
      const Token inner_first = current_;
      const std::size_t errors_before = errors_.size();
      StmtPtr inner = ParseIf(inner_first);
      if (panic_) return nullptr;
      if (!inner || errors_.size() != errors_before) {
        ok = false;
      } else {
        const auto& inner_if = std::get<ast::If>(inner->node);
        ast::Block else_block;
        else_block.location = inner_first.location;
        else_block.end = inner_if.else_block ? inner_if.else_block->end : inner_if.then_block.end;
        else_block.statements.push_back(std::move(inner));
        node.else_block = std::move(else_block);
      }
    } else {
      ast::Block else_block;
      switch (ParseBody(true, "'{' or 'if' after 'else'", else_block)) {
        case BodyResult::kFailed: return nullptr;
        case BodyResult::kRecovered: ok = false; break;
        case BodyResult::kOk: node.else_block = std::move(else_block); break;
      }
    }
  }
  if (!ok) return nullptr;
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseRepeat(const Token& first) {
  Advance();
  ast::Repeat node;
  Parsed count = ParseExpression();
  node.count = std::move(count.expr);
  if (ParseBody(node.count != nullptr, "'{' after the repeat count", node.body) !=
      BodyResult::kOk) {
    return nullptr;
  }
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseWhile(const Token& first) {
  Advance();
  ast::While node;
  Parsed condition = ParseExpression();
  node.condition = std::move(condition.expr);
  bool header_ok = node.condition != nullptr;
  if (header_ok) {
    if (Match(TokenKind::kMax)) {
      Parsed cap = ParseExpression();
      node.max_iterations = std::move(cap.expr);
      header_ok = node.max_iterations != nullptr;
    } else {
      // The cap is mandatory: a mission must not be able to loop forever.
      ErrorAtCurrent("'while' needs an iteration cap: 'while <cond> max <N> { ... }', found " +
                     Describe(current_));
      header_ok = false;
    }
  }
  if (ParseBody(header_ok, "'{' after the 'while' iteration cap", node.body) != BodyResult::kOk) {
    return nullptr;
  }
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseWait(const Token& first) {
  Advance();
  if (!Match(TokenKind::kUntil)) {
    Parsed duration = ParseExpression();
    if (!duration) return nullptr;
    return MakeStmt(first, ast::Wait{std::move(duration.expr)});
  }

  // A wait for a condition always has a timeout and says what happens when it expires: this is
  // a safety rule, so its absence is a syntax error.
  static constexpr std::string_view kNeedsElse =
      "'wait until ... timeout' needs an 'else abort \"...\"' or 'else { ... }'";
  ast::WaitUntil node;
  Parsed condition = ParseExpression();
  node.condition = std::move(condition.expr);
  bool header_ok = node.condition != nullptr;
  if (header_ok && !Match(TokenKind::kTimeout)) {
    ErrorAtCurrent("'wait until' needs 'timeout <duration>', found " + Describe(current_));
    header_ok = false;
  }
  if (header_ok) {
    Parsed timeout = ParseExpression();
    node.timeout = std::move(timeout.expr);
    header_ok = node.timeout != nullptr;
  }
  if (header_ok && !Match(TokenKind::kElse)) {
    ErrorAtCurrent(std::string(kNeedsElse) + ", found " + Describe(current_));
    header_ok = false;
  }
  if (header_ok && Match(TokenKind::kAbort)) {
    Parsed message = ParseExpression();
    if (!message) return nullptr;
    node.abort_message = std::move(message.expr);
    return MakeStmt(first, std::move(node));
  }
  if (header_ok && !Check(TokenKind::kLeftBrace)) {
    ErrorAtCurrent(std::string(kNeedsElse) + ", found " + Describe(current_));
    header_ok = false;
  }
  // A broken header still parses an `else { ... }` found on the line, for its errors.
  ast::Block else_block;
  if (ParseBody(header_ok, "'{'", else_block) != BodyResult::kOk) return nullptr;
  node.else_block = std::move(else_block);
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseGaitOrMotion(const Token& first) {
  Advance();
  const bool is_gait = first.kind == TokenKind::kGait;
  const Token name = current_;
  if (!ExpectName(is_gait ? "a gait name after 'gait'" : "a motion name after 'motion'")) {
    return nullptr;
  }
  std::vector<ast::NamedArg> args;
  if (Check(TokenKind::kName) &&
      !ParseNamedArgs(args, "'" + std::string(first.lexeme) + " " + std::string(name.lexeme) + "'")) {
    return nullptr;
  }
  if (is_gait) return MakeStmt(first, ast::Gait{name.lexeme, name.location, std::move(args)});
  return MakeStmt(first, ast::Motion{name.lexeme, name.location, std::move(args)});
}

StmtPtr Parser::ParseSet(const Token& first) {
  Advance();
  const Token name = current_;
  if (!ExpectName("a parameter name after 'set'")) return nullptr;
  if (!Expect(TokenKind::kEqual, "'=' after 'set " + std::string(name.lexeme) + "'")) {
    return nullptr;
  }
  ast::Set node;
  node.parameter = name.lexeme;
  node.parameter_location = name.location;
  Parsed value = ParseExpression();
  if (!value) return nullptr;
  node.value = std::move(value.expr);
  if (Match(TokenKind::kOver)) {
    Parsed over = ParseExpression();
    if (!over) return nullptr;
    node.over = std::move(over.expr);
  }
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseCompliance(const Token& first) {
  Advance();
  ast::Compliance node;
  if (Match(TokenKind::kOff)) {
    node.on = false;
  } else if (Match(TokenKind::kOn)) {
    node.on = true;
    if (Check(TokenKind::kName) && !ParseNamedArgs(node.rho, "'compliance on'")) return nullptr;
  } else {
    ErrorAtCurrent("expected 'on' or 'off' after 'compliance', found " + Describe(current_));
    return nullptr;
  }
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseGains(const Token& first) {
  Advance();
  ast::Gains node;
  if (!ParseNamedArgs(node.args, "'gains'")) return nullptr;
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseLog(const Token& first) {
  Advance();
  ast::Log node;
  do {
    Parsed value = ParseExpression();
    if (!value) return nullptr;
    node.values.push_back(std::move(value.expr));
  } while (Match(TokenKind::kComma));
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseAssert(const Token& first) {
  Advance();
  ast::Assert node;
  node.require = first.kind == TokenKind::kRequire;
  Parsed condition = ParseExpression();
  if (!condition) return nullptr;
  node.condition = std::move(condition.expr);
  if (!Expect(TokenKind::kComma,
              "',' and a message after the '" + std::string(first.lexeme) + "' condition")) {
    return nullptr;
  }
  Parsed message = ParseExpression();
  if (!message) return nullptr;
  node.message = std::move(message.expr);
  return MakeStmt(first, std::move(node));
}

StmtPtr Parser::ParseSingleExpression(const Token& first) {
  Advance();
  Parsed value = ParseExpression();
  if (!value) return nullptr;
  switch (first.kind) {
    case TokenKind::kLifetime: return MakeStmt(first, ast::Lifetime{std::move(value.expr)});
    case TokenKind::kMark: return MakeStmt(first, ast::Mark{std::move(value.expr)});
    default: return MakeStmt(first, ast::Abort{std::move(value.expr)});
  }
}

bool Parser::ParseNamedArgs(std::vector<ast::NamedArg>& out, std::string_view after) {
  std::string expected = "a parameter name after " + std::string(after);
  for (;;) {
    const Token name = current_;
    if (!ExpectName(expected)) return false;
    if (!Expect(TokenKind::kEqual, "'=' after '" + std::string(name.lexeme) + "'")) return false;
    Parsed value = ParseExpression();
    if (!value) return false;
    out.push_back({name.lexeme, name.location, std::move(value.expr)});
    if (!Match(TokenKind::kComma)) return true;
    expected = "a parameter name after ','";
  }
}

// ---------------------------------------------------------------------------------------------
// Expressions.

Parsed Parser::Finish(SourceLocation at, auto node, int height, const Token& blame) {
  if (height > kMaxNesting) {
    ErrorAt(blame, TooDeepMessage());
    return {};
  }
  auto expr = std::make_unique<ast::Expr>();
  expr->location = at;
  expr->node = std::move(node);
  return {std::move(expr), height};
}

Parsed Parser::ParseExpression() { return ParseOr(); }

Parsed Parser::ParseLeftAssociative(Parsed (Parser::*operand)(),
                                    std::initializer_list<TokenKind> ops) {
  Parsed lhs = (this->*operand)();
  if (!lhs) return {};
  while (std::find(ops.begin(), ops.end(), current_.kind) != ops.end()) {
    const Token op = current_;
    Advance();
    Parsed rhs = (this->*operand)();
    if (!rhs) return {};
    const int height = 1 + std::max(lhs.height, rhs.height);
    lhs = Finish(op.location, ast::Binary{op.kind, std::move(lhs.expr), std::move(rhs.expr)},
                 height, op);
    if (!lhs) return {};
  }
  return lhs;
}

Parsed Parser::ParseOr() { return ParseLeftAssociative(&Parser::ParseAnd, {TokenKind::kOr}); }

Parsed Parser::ParseAnd() { return ParseLeftAssociative(&Parser::ParseNot, {TokenKind::kAnd}); }

Parsed Parser::ParseNot() {
  if (!Check(TokenKind::kNot)) return ParseCompare();
  const NestingGuard guard(*this);
  if (!guard.ok()) return {};
  const Token op = current_;
  Advance();
  Parsed operand = ParseNot();
  if (!operand) return {};
  const int height = operand.height + 1;
  return Finish(op.location, ast::Unary{op.kind, std::move(operand.expr)}, height, op);
}

Parsed Parser::ParseCompare() {
  Parsed lhs = ParseSum();
  if (!lhs || !IsComparison(current_.kind)) return lhs;
  const Token op = current_;
  Advance();
  Parsed rhs = ParseSum();
  if (!rhs) return {};
  if (IsComparison(current_.kind)) {
    ErrorAtCurrent("comparisons do not chain; use 'and'");
    return {};
  }
  const int height = 1 + std::max(lhs.height, rhs.height);
  return Finish(op.location, ast::Binary{op.kind, std::move(lhs.expr), std::move(rhs.expr)},
                height, op);
}

Parsed Parser::ParseSum() {
  return ParseLeftAssociative(&Parser::ParseProduct, {TokenKind::kPlus, TokenKind::kMinus});
}

Parsed Parser::ParseProduct() {
  return ParseLeftAssociative(&Parser::ParseUnary,
                              {TokenKind::kStar, TokenKind::kSlash, TokenKind::kPercent});
}

Parsed Parser::ParseUnary() {
  if (!Check(TokenKind::kMinus)) return ParsePrimary();
  const NestingGuard guard(*this);
  if (!guard.ok()) return {};
  const Token op = current_;
  Advance();
  Parsed operand = ParseUnary();
  if (!operand) return {};
  const int height = operand.height + 1;
  return Finish(op.location, ast::Unary{op.kind, std::move(operand.expr)}, height, op);
}

Parsed Parser::ParsePrimary() {
  const Token first = current_;
  switch (first.kind) {
    case TokenKind::kNumber:
      Advance();
      return Finish(first.location, ast::NumberLiteral{first.number, first.unit}, 0, first);
    case TokenKind::kString:
      Advance();
      return Finish(first.location, ast::StringLiteral{DecodeString(first.lexeme)}, 0, first);
    case TokenKind::kTrue:
    case TokenKind::kFalse:
      Advance();
      return Finish(first.location, ast::BoolLiteral{first.kind == TokenKind::kTrue}, 0, first);
    case TokenKind::kLeftParen: {
      const NestingGuard guard(*this);
      if (!guard.ok()) return {};
      Advance();
      Parsed inner = ParseExpression();
      if (!inner) return {};
      if (!Expect(TokenKind::kRightParen, "')' to close the '(' at " + Where(first.location))) {
        return {};
      }
      return inner;
    }
    case TokenKind::kMax:
    case TokenKind::kName: {
      Advance();
      // `max` is the while loop's cap keyword and also the built-in max(a, b).
      if (first.kind == TokenKind::kMax && !Check(TokenKind::kLeftParen)) {
        ErrorAt(first, "expected an expression, found the keyword 'max'; the function is max(a, b)");
        return {};
      }
      if (!Check(TokenKind::kLeftParen)) return ParsePath(first);
      const NestingGuard guard(*this);
      if (!guard.ok()) return {};
      const Token open = current_;
      Advance();
      ast::Call call{first.lexeme, {}};
      int height = -1;  // no arguments: a leaf
      if (!ParseArguments(call.args, height, open)) return {};
      return Finish(first.location, std::move(call), height + 1, first);
    }
    default: break;
  }
  // A keyword directly followed by '.' heads a path: `gait.amplitude`, `mission.elapsed`.
  if (IsKeyword(first.kind) || first.kind == TokenKind::kOff) {
    const Token before = previous_;
    Advance();
    if (Check(TokenKind::kDot)) return ParsePath(first);
    ErrorAt(first, "expected an expression after " + Describe(before, false) + ", found " +
                       Describe(first));
    return {};
  }
  ErrorAtCurrent("expected an expression after " + Describe(previous_, false) + ", found " +
                 Describe(current_));
  return {};
}

Parsed Parser::ParsePath(const Token& first) {
  // `first` (a name, or a keyword before a dot) is consumed.
  ast::Path path;
  int height = -1;  // no index: a leaf
  ast::PathSegment head;
  head.name = first.lexeme;
  head.location = first.location;
  if (Check(TokenKind::kLeftBracket) && !ParseIndex(head, height)) return {};
  path.segments.push_back(std::move(head));
  while (Match(TokenKind::kDot)) {
    // Any keyword may name a segment after a dot (`event.timeout`): telemetry names are not
    // restricted by the language's keywords.
    const Token name = current_;
    if (name.kind != TokenKind::kName && !IsKeyword(name.kind) && name.kind != TokenKind::kOff) {
      ErrorAtCurrent("expected a name after '.', found " + Describe(current_));
      return {};
    }
    Advance();
    ast::PathSegment segment;
    segment.name = name.lexeme;
    segment.location = name.location;
    if (Check(TokenKind::kLeftBracket) && !ParseIndex(segment, height)) return {};
    path.segments.push_back(std::move(segment));
  }
  return Finish(first.location, std::move(path), height + 1, first);
}

bool Parser::ParseIndex(ast::PathSegment& segment, int& height) {
  const NestingGuard guard(*this);
  if (!guard.ok()) return false;
  Advance();  // `[`
  if (Match(TokenKind::kStar)) {
    segment.wildcard = true;
    return Expect(TokenKind::kRightBracket, "']' after '[*'");
  }
  Parsed index = ParseExpression();
  if (!index) return false;
  height = std::max(height, index.height);
  segment.index = std::move(index.expr);
  return Expect(TokenKind::kRightBracket, "']' after the index");
}

bool Parser::ParseArguments(std::vector<ExprPtr>& out, int& height, const Token& open) {
  // `(` is consumed.
  if (Match(TokenKind::kRightParen)) return true;
  for (;;) {
    Parsed argument = ParseExpression();
    if (!argument) return false;
    height = std::max(height, argument.height);
    out.push_back(std::move(argument.expr));
    if (Match(TokenKind::kComma)) continue;
    return Expect(TokenKind::kRightParen,
                  "',' or ')' after the argument (the '(' is at " + Where(open.location) + ")");
  }
}

}  // namespace

ParseResult Parse(std::string_view source) {
  Parser parser(source);
  return parser.Run();
}

}  // namespace snake::scripting
