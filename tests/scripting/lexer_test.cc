// The mission language's lexer (scripting/LANGUAGE.md, "Lexical structure").
#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "snake/scripting/parser.h"
#include "snake/scripting/token.h"

namespace snake::scripting {
namespace {

using K = TokenKind;

constexpr std::string_view kSampleMission = R"(// demo.mission
mission "demo" timeout 2min

require chain.count == 16, "16 modules present"
require module[*].temperature < 60degC, "all modules below 60 degC"

on abort {
  stop
  log "demo aborted:", event.reason
}

proc slither(amplitude, seconds) {
  gait slithering amplitude = amplitude, temporal_frequency = 0.5Hz
  wait seconds
}

slither(0.6rad, 5s)
set amplitude = 0.9rad over 2s
wait until gait.amplitude > 0.85rad timeout 5s else abort "amplitude did not rise"
compliance on amplitude = 0.1rad
gains kp = 8Nm/rad, kd = 0.1Nm*s/rad
repeat 3 {
  mark "lap\t\"1\""
  wait 1s
}
stop
)";

/// Every token up to and including kEof. A lexer that stops making progress fails the test
/// instead of hanging it: no input has more tokens than bytes plus one.
std::vector<Token> LexAll(std::string_view source) {
  std::vector<Token> tokens;
  Lexer lexer(source);
  for (std::size_t i = 0; i <= source.size() + 1; ++i) {
    tokens.push_back(lexer.Next());
    if (tokens.back().kind == K::kEof) return tokens;
  }
  ADD_FAILURE() << "no kEof after " << tokens.size() << " tokens";
  return tokens;
}

std::vector<K> Kinds(std::string_view source) {
  std::vector<K> kinds;
  for (const Token& token : LexAll(source)) kinds.push_back(token.kind);
  return kinds;
}

Token Single(std::string_view source) {
  const std::vector<Token> tokens = LexAll(source);
  EXPECT_EQ(tokens.size(), 2U) << "in '" << source << "'";
  return tokens.front();
}

TEST(LexerTest, PunctuationKinds) {
  EXPECT_EQ(Kinds("( ) { } [ ] , . ; + - * / % = == != < <= > >="),
            (std::vector<K>{K::kLeftParen, K::kRightParen, K::kLeftBrace, K::kRightBrace,
                            K::kLeftBracket, K::kRightBracket, K::kComma, K::kDot,
                            K::kSemicolon, K::kPlus, K::kMinus, K::kStar, K::kSlash,
                            K::kPercent, K::kEqual, K::kEqualEqual, K::kBangEqual, K::kLess,
                            K::kLessEqual, K::kGreater, K::kGreaterEqual, K::kEof}));
  // Two-character operators need no spaces, and `==` is not `=` `=`.
  EXPECT_EQ(Kinds("a==b<=c>=d!=e=f<g>h"),
            (std::vector<K>{K::kName, K::kEqualEqual, K::kName, K::kLessEqual, K::kName,
                            K::kGreaterEqual, K::kName, K::kBangEqual, K::kName, K::kEqual,
                            K::kName, K::kLess, K::kName, K::kGreater, K::kName, K::kEof}));
}

TEST(LexerTest, EveryKeywordHasItsKind) {
  const std::vector<std::pair<std::string_view, K>> keywords = {
      {"mission", K::kMission}, {"timeout", K::kTimeout},     {"require", K::kRequire},
      {"assert", K::kAssert},   {"let", K::kLet},             {"if", K::kIf},
      {"else", K::kElse},       {"repeat", K::kRepeat},       {"while", K::kWhile},
      {"max", K::kMax},         {"proc", K::kProc},           {"return", K::kReturn},
      {"wait", K::kWait},       {"until", K::kUntil},         {"abort", K::kAbort},
      {"on", K::kOn},           {"fault", K::kFault},         {"any", K::kAny},
      {"resume", K::kResume},   {"gait", K::kGait},           {"set", K::kSet},
      {"over", K::kOver},       {"compliance", K::kCompliance}, {"motion", K::kMotion},
      {"hold", K::kHold},       {"stop", K::kStop},           {"release", K::kRelease},
      {"gains", K::kGains},     {"lifetime", K::kLifetime},   {"log", K::kLog},
      {"mark", K::kMark},       {"and", K::kAnd},             {"or", K::kOr},
      {"not", K::kNot},         {"true", K::kTrue},           {"false", K::kFalse},
  };
  for (const auto& [text, kind] : keywords) {
    const Token token = Single(text);
    EXPECT_EQ(token.kind, kind) << text;
    EXPECT_EQ(token.lexeme, text);
    EXPECT_EQ(ToString(kind), text);
  }
}

TEST(LexerTest, OffIsAKeywordOnlyAfterCompliance) {
  EXPECT_EQ(Kinds("compliance off"), (std::vector<K>{K::kCompliance, K::kOff, K::kEof}));
  EXPECT_EQ(Kinds("let off = 1"), (std::vector<K>{K::kLet, K::kName, K::kEqual, K::kNumber,
                                                   K::kEof}));
  EXPECT_EQ(Kinds("compliance on"), (std::vector<K>{K::kCompliance, K::kOn, K::kEof}));
}

TEST(LexerTest, NamesAreLettersDigitsAndUnderscores) {
  const std::vector<Token> tokens = LexAll("_a1 temporal_frequency X9 stopped iffy");
  ASSERT_EQ(tokens.size(), 6U);
  for (std::size_t i = 0; i < 5; ++i) EXPECT_EQ(tokens[i].kind, K::kName) << i;
  EXPECT_EQ(tokens[0].lexeme, "_a1");
  EXPECT_EQ(tokens[1].lexeme, "temporal_frequency");
  EXPECT_EQ(tokens[3].lexeme, "stopped");  // a keyword prefix does not split a name
  EXPECT_EQ(tokens[4].lexeme, "iffy");
}

TEST(LexerTest, NumbersWithoutUnits) {
  struct Case {
    std::string_view text;
    double value;
  };
  for (const Case& c : {Case{"12", 12.0}, Case{"0.5", 0.5}, Case{".5", 0.5}, Case{"1e-3", 1e-3},
                        Case{"2E+2", 200.0}, Case{"3e2", 300.0}, Case{"007", 7.0}}) {
    const Token token = Single(c.text);
    EXPECT_EQ(token.kind, K::kNumber) << c.text;
    EXPECT_DOUBLE_EQ(token.number, c.value) << c.text;
    EXPECT_EQ(token.unit, "") << c.text;
    EXPECT_EQ(token.lexeme, c.text);
  }
}

TEST(LexerTest, NumbersWithUnitsKeepTheDigitsValueAndTheUnitText) {
  struct Case {
    std::string_view text;
    double value;
    std::string_view unit;
  };
  for (const Case& c : {Case{"2s", 2.0, "s"}, Case{"150ms", 150.0, "ms"},
                        Case{"0.3rad", 0.3, "rad"}, Case{"20deg", 20.0, "deg"},
                        Case{"0.5Hz", 0.5, "Hz"}, Case{"8Nm/rad", 8.0, "Nm/rad"},
                        Case{"0.1Nm*s/rad", 0.1, "Nm*s/rad"}, Case{"1.2rad/s", 1.2, "rad/s"},
                        Case{"0.02cyc/module", 0.02, "cyc/module"}, Case{"60degC", 60.0, "degC"},
                        Case{".5SL", 0.5, "SL"}, Case{"1.5e3s", 1500.0, "s"},
                        Case{"2min", 2.0, "min"}}) {
    const Token token = Single(c.text);
    EXPECT_EQ(token.kind, K::kNumber) << c.text;
    EXPECT_DOUBLE_EQ(token.number, c.value) << c.text;
    EXPECT_EQ(token.unit, c.unit) << c.text;
    EXPECT_EQ(token.lexeme, c.text) << "the lexeme is the whole literal, unit included";
  }
}

TEST(LexerTest, AnEIsAnExponentOnlyWithDigitsAfterIt) {
  Token token = Single("1e-3");
  EXPECT_DOUBLE_EQ(token.number, 1e-3);
  EXPECT_EQ(token.unit, "");

  token = Single("2e");
  EXPECT_DOUBLE_EQ(token.number, 2.0);
  EXPECT_EQ(token.unit, "e");

  token = Single("2em");
  EXPECT_DOUBLE_EQ(token.number, 2.0);
  EXPECT_EQ(token.unit, "em");

  token = Single("3ms");
  EXPECT_DOUBLE_EQ(token.number, 3.0);
  EXPECT_EQ(token.unit, "ms");

  token = Single("2E5Hz");
  EXPECT_DOUBLE_EQ(token.number, 2e5);
  EXPECT_EQ(token.unit, "Hz");

  // `1e-x`: no digit after the sign, so `e` is the unit and `-` an operator.
  const std::vector<Token> tokens = LexAll("1e-x");
  ASSERT_EQ(tokens.size(), 4U);
  EXPECT_EQ(tokens[0].unit, "e");
  EXPECT_EQ(tokens[1].kind, K::kMinus);
  EXPECT_EQ(tokens[2].lexeme, "x");
}

TEST(LexerTest, DividingALiteralByAVariableNeedsSpaces) {
  EXPECT_EQ(Kinds("4rad / t"), (std::vector<K>{K::kNumber, K::kSlash, K::kName, K::kEof}));
  EXPECT_EQ(Kinds("4*t"), (std::vector<K>{K::kNumber, K::kStar, K::kName, K::kEof}));
  // Without the spaces `t` is part of the unit (the checker rejects the unit).
  EXPECT_EQ(Single("4rad/t").unit, "rad/t");
}

TEST(LexerTest, UnitEndingInAnOperatorIsAnError) {
  Token token = Single("8Nm/");
  EXPECT_EQ(token.kind, K::kError);
  EXPECT_EQ(token.error, "unit ends in '/' with no unit name after it");
  EXPECT_EQ(token.lexeme, "8Nm/");

  const std::vector<Token> tokens = LexAll("2s*3");
  ASSERT_EQ(tokens.size(), 3U);
  EXPECT_EQ(tokens[0].kind, K::kError);
  EXPECT_EQ(tokens[0].error, "unit ends in '*' with no unit name after it");
  EXPECT_EQ(tokens[0].lexeme, "2s*");
  EXPECT_EQ(tokens[1].kind, K::kNumber);  // lexing goes on after the error
}

TEST(LexerTest, CommentRightAfterAUnitIsAComment) {
  EXPECT_EQ(Kinds("2s// two seconds"), (std::vector<K>{K::kNumber, K::kEof}));
  EXPECT_EQ(Single("2s// two seconds").unit, "s");
}

TEST(LexerTest, DigitsAfterAUnitAreAnError) {
  const Token token = Single("2m2");
  EXPECT_EQ(token.kind, K::kError);
  EXPECT_EQ(token.error, "digits after a unit (a unit is letters joined by '*' or '/')");
  EXPECT_EQ(Single("0x1F").kind, K::kError);
}

TEST(LexerTest, NumberOutOfRangeIsAnError) {
  const Token token = Single("1e999s");
  EXPECT_EQ(token.kind, K::kError);
  EXPECT_EQ(token.error, "number out of range");
}

TEST(LexerTest, AFractionNeedsADigitAfterTheDot) {
  EXPECT_EQ(Kinds("12."), (std::vector<K>{K::kNumber, K::kDot, K::kEof}));
  EXPECT_EQ(Kinds("a.b"), (std::vector<K>{K::kName, K::kDot, K::kName, K::kEof}));
}

TEST(LexerTest, StringsKeepTheirQuotesAndEscapesUndecoded) {
  Token token = Single(R"("hello")");
  EXPECT_EQ(token.kind, K::kString);
  EXPECT_EQ(token.lexeme, R"("hello")");

  token = Single(R"("a\"b\\c\nd\te")");
  EXPECT_EQ(token.kind, K::kString);
  EXPECT_EQ(token.lexeme, R"("a\"b\\c\nd\te")");

  token = Single(R"("")");
  EXPECT_EQ(token.kind, K::kString);

  // `//` inside a string is text, not a comment.
  EXPECT_EQ(Kinds(R"("http://x" 1)"), (std::vector<K>{K::kString, K::kNumber, K::kEof}));
}

TEST(LexerTest, UnknownEscapeIsAnErrorAtTheBackslash) {
  const std::vector<Token> tokens = LexAll(R"(log "ab\qc" x)");
  ASSERT_EQ(tokens.size(), 4U);
  EXPECT_EQ(tokens[1].kind, K::kError);
  EXPECT_EQ(tokens[1].error, R"(unknown escape '\q' in string (known: \" \\ \n \t))");
  EXPECT_EQ(tokens[1].lexeme, R"(\q)");
  EXPECT_EQ(tokens[1].location.line, 1);
  EXPECT_EQ(tokens[1].location.column, 8);
  EXPECT_EQ(tokens[1].location.offset, 7U);
  // The whole string is consumed: lexing resumes after its closing quote.
  EXPECT_EQ(tokens[2].kind, K::kName);
  EXPECT_EQ(tokens[2].lexeme, "x");

  const Token control = Single(std::string_view("\"\\\x01\"", 4));
  EXPECT_EQ(control.kind, K::kError);
  EXPECT_EQ(control.error, R"(unknown escape '\' followed by byte 0x01 in string (known: \" \\ \n \t))");
}

TEST(LexerTest, UnterminatedStringEndsAtTheEndOfItsLine) {
  const std::vector<Token> tokens = LexAll("log \"abc\nstop");
  ASSERT_EQ(tokens.size(), 5U);
  EXPECT_EQ(tokens[1].kind, K::kError);
  EXPECT_EQ(tokens[1].error, "unterminated string (a string ends on its line)");
  EXPECT_EQ(tokens[1].lexeme, "\"abc");
  EXPECT_EQ(tokens[1].location.column, 5);
  EXPECT_EQ(tokens[2].kind, K::kNewline);
  EXPECT_EQ(tokens[3].kind, K::kStop);

  EXPECT_EQ(Single("\"abc").kind, K::kError);
  EXPECT_EQ(Single("\"abc\\").kind, K::kError);  // a backslash as the last byte
  EXPECT_EQ(Single("\"abc\\\"").kind, K::kError);  // the quote is escaped
}

TEST(LexerTest, UnknownCharactersAreNamedInTheError) {
  Token token = Single("@");
  EXPECT_EQ(token.kind, K::kError);
  EXPECT_EQ(token.error, "unexpected character '@'");
  EXPECT_EQ(token.lexeme, "@");

  token = Single(std::string_view("\0", 1));
  EXPECT_EQ(token.kind, K::kError);
  EXPECT_EQ(token.error, "unexpected character byte 0x00");

  EXPECT_EQ(Single("!").error, "unexpected character '!' (use 'not', or '!=' for not equal)");
  EXPECT_EQ(Single("'").error, "unexpected character ''' (strings use double quotes)");
  EXPECT_EQ(Single("#").error, "unexpected character '#' (comments start with '//')");

  // A UTF-8 character (two bytes here) is one error, not one per byte.
  token = Single("\xC3\xA9");
  EXPECT_EQ(token.kind, K::kError);
  EXPECT_EQ(token.error, "non-ASCII text outside a string (names and operators are ASCII)");
  EXPECT_EQ(token.lexeme, "\xC3\xA9");

  EXPECT_EQ(Kinds("a @ b"), (std::vector<K>{K::kName, K::kError, K::kName, K::kEof}));
}

TEST(LexerTest, LinesAndByteColumnsAreOneBased) {
  const std::vector<Token> tokens = LexAll("let x = 1\n  stop\n\tmark \"\xC3\xA9\" y");
  ASSERT_EQ(tokens.size(), 11U);
  const auto at = [&](std::size_t i, int line, int column, uint32_t offset) {
    EXPECT_EQ(tokens[i].location.line, line) << "token " << i;
    EXPECT_EQ(tokens[i].location.column, column) << "token " << i;
    EXPECT_EQ(tokens[i].location.offset, offset) << "token " << i;
  };
  at(0, 1, 1, 0);   // let
  at(1, 1, 5, 4);   // x
  at(2, 1, 7, 6);   // =
  at(3, 1, 9, 8);   // 1
  at(4, 1, 10, 9);  // newline: where the '\n' is
  at(5, 2, 3, 12);  // stop
  at(6, 2, 7, 16);  // newline
  at(7, 3, 2, 18);  // mark: a tab is one byte column
  at(8, 3, 7, 23);  // the string (two bytes inside)
  at(9, 3, 12, 28); // y: columns count bytes, not characters
  at(10, 3, 13, 29);  // EOF just past the last byte
}

TEST(LexerTest, NewlinesInsideParensAndBracketsAreNotTokens) {
  EXPECT_EQ(Kinds("f(1,\n  2)\nstop"),
            (std::vector<K>{K::kName, K::kLeftParen, K::kNumber, K::kComma, K::kNumber,
                            K::kRightParen, K::kNewline, K::kStop, K::kEof}));
  EXPECT_EQ(Kinds("a[\n1\n]\nb"),
            (std::vector<K>{K::kName, K::kLeftBracket, K::kNumber, K::kRightBracket,
                            K::kNewline, K::kName, K::kEof}));
  EXPECT_EQ(Kinds("f((\n)\n)\nx"),
            (std::vector<K>{K::kName, K::kLeftParen, K::kLeftParen, K::kRightParen,
                            K::kRightParen, K::kNewline, K::kName, K::kEof}));
  // Keywords in paths (`gait.amplitude`) inside parens keep the newline suppressed.
  EXPECT_EQ(Kinds("f(gait.amplitude,\n event.timeout)"),
            (std::vector<K>{K::kName, K::kLeftParen, K::kGait, K::kDot, K::kName, K::kComma,
                            K::kName, K::kDot, K::kTimeout, K::kRightParen, K::kEof}));
  // A stray ')' does not make the nesting negative.
  EXPECT_EQ(Kinds(")\nx"), (std::vector<K>{K::kRightParen, K::kNewline, K::kName, K::kEof}));
}

TEST(LexerTest, AStatementKeywordOrABraceClosesForgottenBrackets) {
  // `(` left open: the next statement keyword shows the bracket was a typo, so the lines after
  // it are separate statements again.
  EXPECT_EQ(Kinds("f(1\nstop\nwait"),
            (std::vector<K>{K::kName, K::kLeftParen, K::kNumber, K::kStop, K::kNewline,
                            K::kWait, K::kEof}));
  EXPECT_EQ(Kinds("f(1\n}\nx"),
            (std::vector<K>{K::kName, K::kLeftParen, K::kNumber, K::kRightBrace, K::kNewline,
                            K::kName, K::kEof}));
  // Expression keywords do not: they are valid inside parens.
  EXPECT_EQ(Kinds("(a and\nnot b)"),
            (std::vector<K>{K::kLeftParen, K::kName, K::kAnd, K::kNot, K::kName,
                            K::kRightParen, K::kEof}));
}

TEST(LexerTest, BlankLinesAndCommentsCollapseIntoOneNewline) {
  EXPECT_EQ(Kinds("stop\n\n  // comment\n\n\r\n  hold // trailing\n"),
            (std::vector<K>{K::kStop, K::kNewline, K::kHold, K::kNewline, K::kEof}));
  EXPECT_EQ(Kinds("// only a comment"), (std::vector<K>{K::kEof}));
  EXPECT_EQ(Kinds(""), (std::vector<K>{K::kEof}));
  EXPECT_EQ(Kinds("\n\n"), (std::vector<K>{K::kNewline, K::kEof}));
  // Windows line ends: '\r' is a blank.
  EXPECT_EQ(Kinds("stop\r\nhold\r\n"),
            (std::vector<K>{K::kStop, K::kNewline, K::kHold, K::kNewline, K::kEof}));
}

TEST(LexerTest, EofRepeatsAfterTheEnd) {
  Lexer lexer("x");
  EXPECT_EQ(lexer.Next().kind, K::kName);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(lexer.Next().kind, K::kEof);
}

/// The token invariants on any input: lexemes are non-empty views inside the source (except
/// kEof), in order, and each location's line and column match its offset.
void ExpectWellFormed(std::string_view source) {
  Lexer lexer(source);
  std::size_t previous_end = 0;
  for (std::size_t i = 0; i <= source.size() + 1; ++i) {
    const Token token = lexer.Next();
    const std::size_t offset = token.location.offset;
    ASSERT_LE(offset, source.size());
    int line = 1;
    int column = 1;
    for (std::size_t j = 0; j < offset; ++j) {
      if (source[j] == '\n') {
        ++line;
        column = 1;
      } else {
        ++column;
      }
    }
    ASSERT_EQ(token.location.line, line) << "offset " << offset;
    ASSERT_EQ(token.location.column, column) << "offset " << offset;
    if (token.kind == K::kEof) {
      ASSERT_EQ(offset, source.size());
      return;
    }
    ASSERT_FALSE(token.lexeme.empty());
    ASSERT_GE(token.lexeme.data(), source.data());
    ASSERT_LE(token.lexeme.data() + token.lexeme.size(), source.data() + source.size());
    ASSERT_GE(offset, previous_end);
    previous_end = offset + (token.kind == K::kError ? 0 : token.lexeme.size());
    if (token.kind == K::kError) {
      ASSERT_FALSE(token.error.empty());
    }
  }
  FAIL() << "no kEof";
}

TEST(LexerTest, EveryPrefixOfAMissionLexesToEof) {
  for (std::size_t n = 0; n <= kSampleMission.size(); ++n) {
    // A copy of exactly n bytes, so reading past its end would be caught by sanitizers.
    const std::string prefix(kSampleMission.substr(0, n));
    ASSERT_NO_FATAL_FAILURE(ExpectWellFormed(prefix)) << "prefix of " << n << " bytes";
  }
}

TEST(LexerTest, ArbitraryBytesLexToEof) {
  // Deterministic pseudo-random bytes biased toward the characters the lexer cares about.
  constexpr std::string_view kInteresting = "\"\\/*.eE+-0123456789azAZ_()[]{}\n\r\t !=<>;,%@#";
  uint32_t state = 12345;
  const auto next = [&state] {
    state = state * 1664525U + 1013904223U;
    return state >> 8;
  };
  for (int round = 0; round < 2000; ++round) {
    std::string text(next() % 64, '\0');
    for (char& c : text) {
      const uint32_t r = next();
      c = (r % 4 == 0) ? static_cast<char>(r >> 8)
                       : kInteresting[(r >> 8) % kInteresting.size()];
    }
    ASSERT_NO_FATAL_FAILURE(ExpectWellFormed(text)) << "round " << round;
  }
}

TEST(LexerTest, SampleMissionTokens) {
  const std::vector<Token> tokens = LexAll(kSampleMission);
  ASSERT_FALSE(tokens.empty());
  EXPECT_EQ(tokens.back().kind, K::kEof);
  for (const Token& token : tokens) EXPECT_NE(token.kind, K::kError) << token.lexeme;
  // The comment is skipped, its line end is a newline token, `mission` starts line 2.
  EXPECT_EQ(tokens[0].kind, K::kNewline);
  EXPECT_EQ(tokens[1].kind, K::kMission);
  EXPECT_EQ(tokens[1].location.line, 2);
}

}  // namespace
}  // namespace snake::scripting
