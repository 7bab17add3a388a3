// The mission language's lexer (scripting/LANGUAGE.md, "Lexical structure"). Tokens are views
// into the source; error messages are views into constant tables, so a token never owns memory.
#include <array>
#include <charconv>
#include <cstddef>
#include <string_view>
#include <system_error>

#include "snake/scripting/parser.h"
#include "snake/scripting/token.h"

namespace snake::scripting {

namespace {

constexpr bool IsDigit(char c) { return c >= '0' && c <= '9'; }
constexpr bool IsLetter(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_';
}
constexpr bool IsNameChar(char c) { return IsLetter(c) || IsDigit(c); }
constexpr bool IsAscii(char c) { return static_cast<unsigned char>(c) < 0x80; }

struct Keyword {
  std::string_view text;
  TokenKind kind;
};
// `off` is missing on purpose: it is a keyword only right after `compliance` (ScanWord).
constexpr std::array kKeywords{
    Keyword{"mission", TokenKind::kMission},   Keyword{"timeout", TokenKind::kTimeout},
    Keyword{"require", TokenKind::kRequire},   Keyword{"assert", TokenKind::kAssert},
    Keyword{"let", TokenKind::kLet},           Keyword{"if", TokenKind::kIf},
    Keyword{"else", TokenKind::kElse},         Keyword{"repeat", TokenKind::kRepeat},
    Keyword{"while", TokenKind::kWhile},       Keyword{"max", TokenKind::kMax},
    Keyword{"proc", TokenKind::kProc},         Keyword{"return", TokenKind::kReturn},
    Keyword{"wait", TokenKind::kWait},         Keyword{"until", TokenKind::kUntil},
    Keyword{"abort", TokenKind::kAbort},       Keyword{"on", TokenKind::kOn},
    Keyword{"fault", TokenKind::kFault},       Keyword{"any", TokenKind::kAny},
    Keyword{"resume", TokenKind::kResume},     Keyword{"gait", TokenKind::kGait},
    Keyword{"set", TokenKind::kSet},           Keyword{"over", TokenKind::kOver},
    Keyword{"compliance", TokenKind::kCompliance}, Keyword{"motion", TokenKind::kMotion},
    Keyword{"hold", TokenKind::kHold},         Keyword{"stop", TokenKind::kStop},
    Keyword{"release", TokenKind::kRelease},   Keyword{"gains", TokenKind::kGains},
    Keyword{"lifetime", TokenKind::kLifetime}, Keyword{"log", TokenKind::kLog},
    Keyword{"mark", TokenKind::kMark},         Keyword{"and", TokenKind::kAnd},
    Keyword{"or", TokenKind::kOr},             Keyword{"not", TokenKind::kNot},
    Keyword{"true", TokenKind::kTrue},         Keyword{"false", TokenKind::kFalse},
};

/// Keywords that can appear inside ( ) or [ ] of a valid mission: every other keyword there
/// means a bracket was left open (see Lexer::ScanWord).
constexpr bool CanBeInsideBrackets(TokenKind kind) {
  return kind == TokenKind::kAnd || kind == TokenKind::kOr || kind == TokenKind::kNot ||
         kind == TokenKind::kTrue || kind == TokenKind::kFalse;
}

/// One message per byte value ("unexpected character '@'", "... byte 0x00"), built at compile
/// time so that Token::error can be a view without the lexer owning storage.
struct ByteMessages {
  static constexpr std::size_t kWidth = 96;
  std::array<std::array<char, kWidth>, 256> text{};
  std::array<std::size_t, 256> size{};

  [[nodiscard]] constexpr std::string_view operator[](unsigned char byte) const {
    return {text[byte].data(), size[byte]};
  }
};

enum class ByteStyle : uint8_t { kCharacter, kEscape };

constexpr ByteMessages MakeByteMessages(std::string_view before, ByteStyle style,
                                        std::string_view after) {
  constexpr std::string_view kHex = "0123456789ABCDEF";
  ByteMessages messages{};
  for (std::size_t byte = 0; byte < 256; ++byte) {
    auto& out = messages.text[byte];
    std::size_t n = 0;
    const auto put = [&](std::string_view piece) {
      for (const char c : piece) out[n++] = c;
    };
    put(before);
    const bool printable = byte >= 0x20 && byte < 0x7f;
    if (printable) {
      put(style == ByteStyle::kEscape ? "'\\" : "'");
      out[n++] = static_cast<char>(byte);
      put("'");
    } else {
      put(style == ByteStyle::kEscape ? "'\\' followed by byte 0x" : "byte 0x");
      out[n++] = kHex[byte >> 4];
      out[n++] = kHex[byte & 0xF];
    }
    put(after);
    messages.size[byte] = n;
  }
  return messages;
}

constexpr ByteMessages kUnexpectedCharacter =
    MakeByteMessages("unexpected character ", ByteStyle::kCharacter, "");
constexpr ByteMessages kUnknownEscape = MakeByteMessages(
    "unknown escape ", ByteStyle::kEscape, " in string (known: \\\" \\\\ \\n \\t)");

std::string_view UnexpectedCharacterMessage(char c) {
  switch (c) {
    case '!': return "unexpected character '!' (use 'not', or '!=' for not equal)";
    case '&': return "unexpected character '&' (use 'and')";
    case '|': return "unexpected character '|' (use 'or')";
    case '\'': return "unexpected character ''' (strings use double quotes)";
    case '#': return "unexpected character '#' (comments start with '//')";
    default: return kUnexpectedCharacter[static_cast<unsigned char>(c)];
  }
}

}  // namespace

Lexer::Lexer(std::string_view source) : source_(source) {}

char Lexer::Peek(std::size_t ahead) const {
  // Past the end reads as NUL; callers that care about real NUL bytes check pos_ themselves.
  return pos_ + ahead < source_.size() ? source_[pos_ + ahead] : '\0';
}

void Lexer::Advance() {
  if (pos_ >= source_.size()) return;
  if (source_[pos_] == '\n') {
    ++line_;
    column_ = 1;
  } else {
    ++column_;
  }
  ++pos_;
}

Token Lexer::Make(TokenKind kind, std::size_t start, SourceLocation at) const {
  Token token;
  token.kind = kind;
  token.lexeme = source_.substr(start, pos_ - start);
  token.location = at;
  return token;
}

Token Lexer::MakeError(std::string_view message, std::size_t start, SourceLocation at) const {
  Token token = Make(TokenKind::kError, start, at);
  token.error = message;
  return token;
}

void Lexer::SkipBlanks(bool across_newlines) {
  while (pos_ < source_.size()) {
    const char c = source_[pos_];
    if (c == ' ' || c == '\t' || c == '\r') {
      Advance();
    } else if (c == '/' && Peek(1) == '/') {
      while (pos_ < source_.size() && source_[pos_] != '\n') Advance();
    } else if (c == '\n' && (across_newlines || nesting_ > 0)) {
      Advance();
    } else {
      return;
    }
  }
}

Token Lexer::Next() {
  Token token = Scan();
  previous_kind_ = token.kind;
  return token;
}

Token Lexer::Scan() {
  SkipBlanks(/*across_newlines=*/false);
  const std::size_t start = pos_;
  const SourceLocation at{static_cast<uint32_t>(start), line_, column_};
  if (pos_ >= source_.size()) return Make(TokenKind::kEof, start, at);

  const char c = source_[pos_];
  if (IsDigit(c) || (c == '.' && IsDigit(Peek(1)))) return ScanNumber(start, at);
  if (IsLetter(c)) return ScanWord(start, at);
  if (c == '"') return ScanString(start, at);
  if (!IsAscii(c)) {
    // One token for a whole run (a UTF-8 character is several bytes), not one error per byte.
    while (pos_ < source_.size() && !IsAscii(source_[pos_])) Advance();
    return MakeError("non-ASCII text outside a string (names and operators are ASCII)", start,
                     at);
  }

  Advance();
  const auto one_or_two = [&](TokenKind single, TokenKind with_equal) {
    if (Peek() != '=' || pos_ >= source_.size()) return Make(single, start, at);
    Advance();
    return Make(with_equal, start, at);
  };
  switch (c) {
    case '\n': {
      // Blank lines and comment lines after it add nothing: one newline token for the run.
      Token newline = Make(TokenKind::kNewline, start, at);
      SkipBlanks(/*across_newlines=*/true);
      return newline;
    }
    case '(':
    case '[':
      ++nesting_;
      return Make(c == '(' ? TokenKind::kLeftParen : TokenKind::kLeftBracket, start, at);
    case ')':
    case ']':
      if (nesting_ > 0) --nesting_;
      return Make(c == ')' ? TokenKind::kRightParen : TokenKind::kRightBracket, start, at);
    case '{':
    case '}':
      // Braces never appear inside ( ) or [ ]: an open bracket before one was a typo, and
      // forgetting it keeps the lines after it separate statements (no cascade of errors).
      nesting_ = 0;
      return Make(c == '{' ? TokenKind::kLeftBrace : TokenKind::kRightBrace, start, at);
    case ',': return Make(TokenKind::kComma, start, at);
    case ':': return Make(TokenKind::kColon, start, at);
    case '.': return Make(TokenKind::kDot, start, at);
    case ';': return Make(TokenKind::kSemicolon, start, at);
    case '+': return Make(TokenKind::kPlus, start, at);
    case '-': return Make(TokenKind::kMinus, start, at);
    case '*': return Make(TokenKind::kStar, start, at);
    case '/': return Make(TokenKind::kSlash, start, at);
    case '%': return Make(TokenKind::kPercent, start, at);
    case '=': return one_or_two(TokenKind::kEqual, TokenKind::kEqualEqual);
    case '<': return one_or_two(TokenKind::kLess, TokenKind::kLessEqual);
    case '>': return one_or_two(TokenKind::kGreater, TokenKind::kGreaterEqual);
    case '!':
      if (Peek() == '=' && pos_ < source_.size()) {
        Advance();
        return Make(TokenKind::kBangEqual, start, at);
      }
      return MakeError(UnexpectedCharacterMessage(c), start, at);
    default: return MakeError(UnexpectedCharacterMessage(c), start, at);
  }
}

Token Lexer::ScanNumber(std::size_t start, SourceLocation at) {
  while (IsDigit(Peek())) Advance();
  if (Peek() == '.' && IsDigit(Peek(1))) {
    Advance();
    while (IsDigit(Peek())) Advance();
  }
  // `e` is an exponent only with digits after it (`1e-3`); otherwise it starts a unit (`2em`).
  if (Peek() == 'e' || Peek() == 'E') {
    const bool sign = Peek(1) == '+' || Peek(1) == '-';
    if (IsDigit(Peek(sign ? 2 : 1))) {
      Advance();
      if (sign) Advance();
      while (IsDigit(Peek())) Advance();
    }
  }
  const std::size_t digits_end = pos_;

  if (IsLetter(Peek())) {
    for (;;) {
      while (IsLetter(Peek())) Advance();
      const char joiner = Peek();
      if (joiner != '*' && joiner != '/') break;
      if (joiner == '/' && Peek(1) == '/') break;  // a comment right after the unit
      Advance();
      if (!IsLetter(Peek())) {
        return MakeError(joiner == '*' ? "unit ends in '*' with no unit name after it"
                                       : "unit ends in '/' with no unit name after it",
                         start, at);
      }
    }
    if (IsDigit(Peek())) {
      while (IsNameChar(Peek())) Advance();
      return MakeError("digits after a unit (a unit is letters joined by '*' or '/')", start, at);
    }
  }

  double value = 0.0;
  const char* first = source_.data() + start;
  const char* last = source_.data() + digits_end;
  const auto [end, error] = std::from_chars(first, last, value);
  if (error != std::errc{} || end != last) return MakeError("number out of range", start, at);

  Token token = Make(TokenKind::kNumber, start, at);
  token.number = value;
  token.unit = source_.substr(digits_end, pos_ - digits_end);
  return token;
}

Token Lexer::ScanString(std::size_t start, SourceLocation at) {
  Advance();  // the opening quote
  std::size_t bad_escape = std::string_view::npos;
  while (pos_ < source_.size() && source_[pos_] != '"' && source_[pos_] != '\n') {
    if (source_[pos_] == '\\') {
      if (pos_ + 1 >= source_.size() || source_[pos_ + 1] == '\n') {
        Advance();
        break;
      }
      const char escaped = source_[pos_ + 1];
      const bool known = escaped == '"' || escaped == '\\' || escaped == 'n' || escaped == 't';
      if (!known && bad_escape == std::string_view::npos) bad_escape = pos_;
      Advance();
      Advance();
      continue;
    }
    Advance();
  }
  if (pos_ >= source_.size() || source_[pos_] != '"') {
    return MakeError("unterminated string (a string ends on its line)", start, at);
  }
  Advance();  // the closing quote
  if (bad_escape != std::string_view::npos) {
    // Point at the escape itself; the string is on one line, so its column follows from the
    // offset.
    Token token;
    token.kind = TokenKind::kError;
    token.lexeme = source_.substr(bad_escape, 2);
    token.location = {static_cast<uint32_t>(bad_escape), at.line,
                      at.column + static_cast<int>(bad_escape - start)};
    token.error = kUnknownEscape[static_cast<unsigned char>(source_[bad_escape + 1])];
    return token;
  }
  return Make(TokenKind::kString, start, at);
}

Token Lexer::ScanWord(std::size_t start, SourceLocation at) {
  while (IsNameChar(Peek())) Advance();
  const std::string_view word = source_.substr(start, pos_ - start);
  TokenKind kind = TokenKind::kName;
  if (word == "off" && previous_kind_ == TokenKind::kCompliance) kind = TokenKind::kOff;
  for (const Keyword& keyword : kKeywords) {
    if (keyword.text == word) kind = keyword.kind;
  }
  // A statement keyword cannot be inside ( ) or [ ]: a bracket was left open. Forget it so the
  // following lines stay separate statements. A keyword in a path (`gait.amplitude`,
  // `event.timeout`) is next to a dot and does not count.
  const bool in_path = previous_kind_ == TokenKind::kDot || Peek() == '.';
  // `max(` is the built-in function max(a, b), which may sit inside brackets.
  const bool max_call = kind == TokenKind::kMax && Peek() == '(';
  if (kind != TokenKind::kName && !CanBeInsideBrackets(kind) && !in_path && !max_call) nesting_ = 0;
  return Make(kind, start, at);
}

std::string_view ToString(TokenKind kind) {
  switch (kind) {
    case TokenKind::kLeftParen: return "(";
    case TokenKind::kRightParen: return ")";
    case TokenKind::kLeftBrace: return "{";
    case TokenKind::kRightBrace: return "}";
    case TokenKind::kLeftBracket: return "[";
    case TokenKind::kRightBracket: return "]";
    case TokenKind::kComma: return ",";
    case TokenKind::kColon: return ":";
    case TokenKind::kDot: return ".";
    case TokenKind::kSemicolon: return ";";
    case TokenKind::kPlus: return "+";
    case TokenKind::kMinus: return "-";
    case TokenKind::kStar: return "*";
    case TokenKind::kSlash: return "/";
    case TokenKind::kPercent: return "%";
    case TokenKind::kEqual: return "=";
    case TokenKind::kEqualEqual: return "==";
    case TokenKind::kBangEqual: return "!=";
    case TokenKind::kLess: return "<";
    case TokenKind::kLessEqual: return "<=";
    case TokenKind::kGreater: return ">";
    case TokenKind::kGreaterEqual: return ">=";
    case TokenKind::kNumber: return "number";
    case TokenKind::kString: return "string";
    case TokenKind::kName: return "name";
    case TokenKind::kMission: return "mission";
    case TokenKind::kTimeout: return "timeout";
    case TokenKind::kRequire: return "require";
    case TokenKind::kAssert: return "assert";
    case TokenKind::kLet: return "let";
    case TokenKind::kIf: return "if";
    case TokenKind::kElse: return "else";
    case TokenKind::kRepeat: return "repeat";
    case TokenKind::kWhile: return "while";
    case TokenKind::kMax: return "max";
    case TokenKind::kProc: return "proc";
    case TokenKind::kReturn: return "return";
    case TokenKind::kWait: return "wait";
    case TokenKind::kUntil: return "until";
    case TokenKind::kAbort: return "abort";
    case TokenKind::kOn: return "on";
    case TokenKind::kOff: return "off";
    case TokenKind::kFault: return "fault";
    case TokenKind::kAny: return "any";
    case TokenKind::kResume: return "resume";
    case TokenKind::kGait: return "gait";
    case TokenKind::kSet: return "set";
    case TokenKind::kOver: return "over";
    case TokenKind::kCompliance: return "compliance";
    case TokenKind::kMotion: return "motion";
    case TokenKind::kHold: return "hold";
    case TokenKind::kStop: return "stop";
    case TokenKind::kRelease: return "release";
    case TokenKind::kGains: return "gains";
    case TokenKind::kLifetime: return "lifetime";
    case TokenKind::kLog: return "log";
    case TokenKind::kMark: return "mark";
    case TokenKind::kAnd: return "and";
    case TokenKind::kOr: return "or";
    case TokenKind::kNot: return "not";
    case TokenKind::kTrue: return "true";
    case TokenKind::kFalse: return "false";
    case TokenKind::kNewline: return "newline";
    case TokenKind::kEof: return "end of file";
    case TokenKind::kError: return "error";
  }
  return "unknown token";
}

}  // namespace snake::scripting
