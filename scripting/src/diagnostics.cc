#include "snake/scripting/diagnostics.h"

#include <algorithm>

namespace snake::scripting {

std::string_view LineText(std::string_view text, int line) {
  std::size_t start = 0;
  for (int l = 1; l < line; ++l) {
    const std::size_t nl = text.find('\n', start);
    if (nl == std::string_view::npos) return {};
    start = nl + 1;
  }
  std::size_t end = text.find('\n', start);
  if (end == std::string_view::npos) end = text.size();
  std::string_view out = text.substr(start, end - start);
  if (!out.empty() && out.back() == '\r') out.remove_suffix(1);
  return out;
}

namespace {

std::string Where(const SourceFile& file, const SourceLocation& at) {
  return file.name + ":" + std::to_string(at.line) + ":" + std::to_string(at.column);
}

void AppendSnippet(std::string& out, const SourceFile& file, const SourceLocation& at) {
  const std::string_view line = LineText(file.text, at.line);
  out += "  ";
  out += line;
  out += "\n  ";
  // Tabs in the line keep the caret under its character.
  const auto caret_at = static_cast<std::size_t>(std::max(at.column, 1) - 1);
  for (std::size_t i = 0; i < caret_at; ++i) out += (i < line.size() && line[i] == '\t') ? '\t' : ' ';
  out += "^\n";
}

}  // namespace

std::string Format(const SourceFile& file, const Diagnostic& d) {
  std::string out = Where(file, d.location);
  out += d.severity == Severity::kError ? ": error: " : ": warning: ";
  out += d.message;
  out += '\n';
  AppendSnippet(out, file, d.location);
  return out;
}

std::string Format(const SourceFile& file, const std::vector<Diagnostic>& diagnostics) {
  std::string out;
  for (const auto& d : diagnostics) out += Format(file, d);
  return out;
}

std::string FormatRuntimeError(const SourceFile& file, const Diagnostic& d,
                               const std::vector<StackFrame>& stack) {
  std::string out = Where(file, d.location) + ": runtime error: " + d.message + "\n";
  AppendSnippet(out, file, d.location);
  for (const auto& frame : stack) {
    out += "  called from " + Where(file, frame.location);
    out += frame.function.empty() ? std::string(" in the mission body") : " in " + frame.function;
    out += '\n';
  }
  return out;
}

}  // namespace snake::scripting
