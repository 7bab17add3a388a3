#pragma once

#include <cstdint>
#include <string_view>

namespace snake::scripting {

/// Where a token or node starts in the source: 1-based line and column (columns count bytes).
struct SourceLocation {
  uint32_t offset = 0;  // byte offset into the source
  int line = 1;
  int column = 1;
};

enum class TokenKind : uint8_t {
  // Single- and double-character punctuation.
  kLeftParen, kRightParen, kLeftBrace, kRightBrace, kLeftBracket, kRightBracket,
  kComma, kDot, kSemicolon, kColon, kPlus, kMinus, kStar, kSlash, kPercent,
  kEqual, kEqualEqual, kBangEqual, kLess, kLessEqual, kGreater, kGreaterEqual,
  // Literals and names.
  kNumber,  // lexeme is the whole literal, unit included ("150ms")
  kString,  // lexeme includes the quotes; escapes are not yet decoded
  kName,
  // Keywords.
  kMission, kTimeout, kRequire, kAssert, kLet, kIf, kElse, kRepeat, kWhile, kMax, kProc,
  kReturn, kWait, kUntil, kAbort, kOn, kOff, kFault, kAny, kResume, kGait, kSet, kOver,
  kCompliance, kMotion, kHold, kStop, kRelease, kGains, kLifetime, kLog, kMark,
  kAnd, kOr, kNot, kTrue, kFalse,
  // Structure.
  kNewline,
  kEof,
  kError,  // lexeme is the offending text; message() of the lexer says why
};

std::string_view ToString(TokenKind kind);

/// A token is a view into the source buffer (clox's Token), never a copy: the source must
/// outlive every token, node and diagnostic that refers to it.
struct Token {
  TokenKind kind = TokenKind::kEof;
  std::string_view lexeme;
  SourceLocation location;
  /// For kNumber: the value of the digits (without the unit), and the unit text as written
  /// ("" for a plain number, "Nm/rad" for "8Nm/rad"). For kError: the message.
  double number = 0.0;
  std::string_view unit;
  std::string_view error;
};

}  // namespace snake::scripting
