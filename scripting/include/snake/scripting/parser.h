#pragma once

#include <string_view>
#include <vector>

#include "snake/scripting/ast.h"
#include "snake/scripting/diagnostics.h"
#include "snake/scripting/token.h"

namespace snake::scripting {

/// The lexer (clox's scanner): tokens are views into `source`, which must outlive them.
/// Never throws; bad characters, unterminated strings and malformed numbers come back as
/// TokenKind::kError tokens carrying a message, and lexing continues after them.
class Lexer {
 public:
  explicit Lexer(std::string_view source);
  Token Next();

 private:
  Token Scan();
  Token ScanNumber(std::size_t start, SourceLocation at);
  Token ScanString(std::size_t start, SourceLocation at);
  Token ScanWord(std::size_t start, SourceLocation at);
  void SkipBlanks(bool across_newlines);
  [[nodiscard]] char Peek(std::size_t ahead = 0) const;
  void Advance();
  [[nodiscard]] Token Make(TokenKind kind, std::size_t start, SourceLocation at) const;
  [[nodiscard]] Token MakeError(std::string_view message, std::size_t start,
                                SourceLocation at) const;

  std::string_view source_;
  std::size_t pos_ = 0;
  int line_ = 1;
  int column_ = 1;
  int nesting_ = 0;  // ( and [ depth: newlines inside do not end statements
  TokenKind previous_kind_ = TokenKind::kNewline;  // `off` is a keyword only after `compliance`
};

struct ParseResult {
  ast::Mission mission;
  std::vector<Diagnostic> errors;  // empty on success; all syntax errors of the file otherwise
};

/// Parses a whole mission with panic-mode recovery (one run reports every syntax error).
/// Never throws on any input; nesting deeper than kMaxNesting is an error, not a stack overflow.
ParseResult Parse(std::string_view source);

inline constexpr int kMaxNesting = 64;

}  // namespace snake::scripting
