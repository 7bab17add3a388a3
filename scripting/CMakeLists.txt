# snake_scripting: the mission language (LANGUAGE.md): lexer, parser, checker/compiler and the
# interpreter that the daemon ticks. Depends on common only.
snake_add_library(NAME scripting
  SOURCES
    src/diagnostics.cc
    src/units.cc
    src/lexer.cc
    src/parser.cc
    src/compiler.cc
    src/program.cc
    src/interpreter.cc
  DEPS snake::common)
