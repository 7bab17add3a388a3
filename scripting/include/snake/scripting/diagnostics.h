#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "snake/scripting/token.h"

namespace snake::scripting {

/// A mission's text and the name it is reported under ("missions/demo.mission", "<prompt>").
struct SourceFile {
  std::string name;
  std::string text;
};

enum class Severity : uint8_t { kError, kWarning };

struct Diagnostic {
  Severity severity = Severity::kError;
  SourceLocation location;
  std::string message;  // one line, no trailing period needed
};

/// One frame of a runtime error's call stack: where the call was made, inside which procedure
/// ("" for the mission body or a handler's name such as "on abort").
struct StackFrame {
  std::string function;
  SourceLocation location;
};

/// "file:line:col: error: message", then the source line and a caret under the column.
std::string Format(const SourceFile& file, const Diagnostic& diagnostic);
/// Every diagnostic, in order, each formatted as above.
std::string Format(const SourceFile& file, const std::vector<Diagnostic>& diagnostics);
/// A runtime error: the diagnostic, then "  called from file:line:col in proc" lines, innermost first.
std::string FormatRuntimeError(const SourceFile& file, const Diagnostic& diagnostic,
                               const std::vector<StackFrame>& stack);

/// The text of the given 1-based line, without its newline ("" past the end).
std::string_view LineText(std::string_view text, int line);

}  // namespace snake::scripting
