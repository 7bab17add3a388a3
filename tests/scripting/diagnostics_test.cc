// Diagnostics: "file:line:col: error: message", the source line and a caret under the column.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "snake/scripting/diagnostics.h"
#include "snake/scripting/parser.h"

namespace snake::scripting {
namespace {

Diagnostic ErrorAt(int line, int column, std::string message) {
  return {Severity::kError, SourceLocation{0, line, column}, std::move(message)};
}

TEST(DiagnosticsTest, FormatPutsTheCaretUnderTheColumn) {
  const SourceFile file{"missions/demo.mission", "stop\nlet x = @\nhold\n"};
  EXPECT_EQ(Format(file, ErrorAt(2, 9, "unexpected character '@'")),
            "missions/demo.mission:2:9: error: unexpected character '@'\n"
            "  let x = @\n"
            "          ^\n");
  EXPECT_EQ(Format(file, ErrorAt(1, 1, "m")),
            "missions/demo.mission:1:1: error: m\n"
            "  stop\n"
            "  ^\n");
}

TEST(DiagnosticsTest, WarningsSayWarning) {
  const SourceFile file{"<prompt>", "stop"};
  const Diagnostic warning{Severity::kWarning, SourceLocation{0, 1, 1}, "careful"};
  EXPECT_EQ(Format(file, warning), "<prompt>:1:1: warning: careful\n  stop\n  ^\n");
}

TEST(DiagnosticsTest, TabsBeforeTheColumnKeepTheCaretAligned) {
  // Columns count bytes; each tab before the caret is copied so the caret lines up however
  // wide the terminal draws a tab.
  const SourceFile file{"t", "\t\tstop 5\n"};
  EXPECT_EQ(Format(file, ErrorAt(1, 8, "m")),
            "t:1:8: error: m\n"
            "  \t\tstop 5\n"
            "  \t\t     ^\n");
}

TEST(DiagnosticsTest, LastLineWithoutNewlineAndColumnPastTheEnd) {
  const SourceFile file{"t", "stop\nwait"};
  // An error at the end of the file points just past the last character.
  EXPECT_EQ(Format(file, ErrorAt(2, 5, "expected an expression")),
            "t:2:5: error: expected an expression\n"
            "  wait\n"
            "      ^\n");
}

TEST(DiagnosticsTest, LineAfterTheLastNewlineIsEmpty) {
  const SourceFile file{"t", "stop\n"};
  EXPECT_EQ(Format(file, ErrorAt(2, 1, "m")), "t:2:1: error: m\n  \n  ^\n");
}

TEST(DiagnosticsTest, CarriageReturnsAreNotPrinted) {
  const SourceFile file{"t", "stop 1\r\nhold\r\n"};
  EXPECT_EQ(Format(file, ErrorAt(1, 6, "m")), "t:1:6: error: m\n  stop 1\n       ^\n");
}

TEST(DiagnosticsTest, FormatOfSeveralDiagnosticsKeepsTheirOrder) {
  const SourceFile file{"t", "a\nb\n"};
  EXPECT_EQ(Format(file, std::vector<Diagnostic>{ErrorAt(2, 1, "second"), ErrorAt(1, 1, "first")}),
            "t:2:1: error: second\n  b\n  ^\n"
            "t:1:1: error: first\n  a\n  ^\n");
  EXPECT_EQ(Format(file, std::vector<Diagnostic>{}), "");
}

TEST(DiagnosticsTest, RuntimeErrorListsTheCallStackInnermostFirst) {
  const SourceFile file{"m.mission", "proc p() {\n  wait x\n}\np()\n"};
  const std::vector<StackFrame> stack = {{"", SourceLocation{0, 4, 1}}};
  EXPECT_EQ(FormatRuntimeError(file, ErrorAt(2, 8, "x is not a duration"), stack),
            "m.mission:2:8: runtime error: x is not a duration\n"
            "    wait x\n"  // the line is indented by two in the source
            "         ^\n"
            "  called from m.mission:4:1 in the mission body\n");
  const std::vector<StackFrame> nested = {{"inner", SourceLocation{0, 2, 3}},
                                          {"on abort", SourceLocation{0, 4, 1}}};
  EXPECT_EQ(FormatRuntimeError(file, ErrorAt(1, 1, "m"), nested),
            "m.mission:1:1: runtime error: m\n"
            "  proc p() {\n"
            "  ^\n"
            "  called from m.mission:2:3 in inner\n"
            "  called from m.mission:4:1 in on abort\n");
  EXPECT_EQ(FormatRuntimeError(file, ErrorAt(4, 1, "m"), {}),
            "m.mission:4:1: runtime error: m\n  p()\n  ^\n");
}

TEST(DiagnosticsTest, LineText) {
  EXPECT_EQ(LineText("a\nbc\n", 1), "a");
  EXPECT_EQ(LineText("a\nbc\n", 2), "bc");
  EXPECT_EQ(LineText("a\nbc\n", 3), "");
  EXPECT_EQ(LineText("a\nbc\n", 9), "");
  EXPECT_EQ(LineText("a\r\nb", 1), "a");
  EXPECT_EQ(LineText("", 1), "");
}

TEST(DiagnosticsTest, ParseErrorsFormatWithTheirSourceLine) {
  // The parser's locations and Format agree: the caret is under the offending token.
  const SourceFile file{"demo.mission", "wait 1s\nwait until ready else abort \"late\"\n"};
  const ParseResult result = Parse(file.text);
  ASSERT_EQ(result.errors.size(), 1U);
  EXPECT_EQ(Format(file, result.errors),
            "demo.mission:2:18: error: 'wait until' needs 'timeout <duration>', found the "
            "keyword 'else'\n"
            "  wait until ready else abort \"late\"\n"
            "                   ^\n");
}

}  // namespace
}  // namespace snake::scripting
