# snake_scripting: the mission language (LANGUAGE.md). Depends on common only.
snake_add_library(NAME scripting
  SOURCES
    src/diagnostics.cc
    src/lexer.cc
    src/parser.cc
  DEPS snake::common)
