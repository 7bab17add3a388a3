// The mission language's lexer and parser fed arbitrary text (an operator types anything at
// the prompt). The lexer ends every input with kEof, its tokens are views inside the input whose
// line and column match their offset; Parse never throws, never overflows the stack, and every
// diagnostic points inside the input with a one-line message.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "snake/scripting/parser.h"

namespace {

void CheckLocation(std::string_view source, const snake::scripting::SourceLocation& at) {
  FUZZ_CHECK(at.offset <= source.size());
  int line = 1;
  int column = 1;
  for (std::size_t i = 0; i < at.offset; ++i) {
    if (source[i] == '\n') {
      ++line;
      column = 1;
    } else {
      ++column;
    }
  }
  FUZZ_CHECK(at.line == line);
  FUZZ_CHECK(at.column == column);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // An exact-size copy, so a read past the end is caught by the address sanitizer.
  const std::string source(reinterpret_cast<const char*>(data), size);

  snake::scripting::Lexer lexer(source);
  for (std::size_t count = 0;; ++count) {
    FUZZ_CHECK(count <= source.size() + 1);  // every token but kEof consumes a byte
    const snake::scripting::Token token = lexer.Next();
    CheckLocation(source, token.location);
    if (token.kind == snake::scripting::TokenKind::kEof) break;
    FUZZ_CHECK(!token.lexeme.empty());
    FUZZ_CHECK(token.lexeme.data() >= source.data());
    FUZZ_CHECK(token.lexeme.data() + token.lexeme.size() <= source.data() + source.size());
    if (token.kind == snake::scripting::TokenKind::kError) FUZZ_CHECK(!token.error.empty());
  }

  const snake::scripting::ParseResult result = snake::scripting::Parse(source);
  for (const snake::scripting::Diagnostic& d : result.errors) {
    CheckLocation(source, d.location);
    FUZZ_CHECK(!d.message.empty());
    FUZZ_CHECK(d.message.find('\n') == std::string::npos);
  }
  return 0;
}
