# The mission language: lexer (token kinds, numbers and units, strings, errors, positions,
# truncated input), parser (the LANGUAGE.md example's tree, every syntax error's message and
# place, recovery without cascades, the nesting limit) and the diagnostics' formatting.
snake_add_test(NAME scripting_lexer_test SOURCES lexer_test.cc DEPS snake::scripting)
snake_add_test(NAME scripting_parser_test SOURCES parser_test.cc DEPS snake::scripting)
# The parser test also parses the example at the top of LANGUAGE.md, so the two cannot drift.
target_compile_definitions(scripting_parser_test PRIVATE
  SNAKE_LANGUAGE_MD="${PROJECT_SOURCE_DIR}/scripting/LANGUAGE.md")
snake_add_test(NAME scripting_diagnostics_test SOURCES diagnostics_test.cc DEPS snake::scripting)
# The golden missions (tests/scripting/cases/**.mission, expectations inline): compiled against
# the daemon's real mission schema, run against a fake robot in simulated time.
snake_add_test(NAME scripting_mission_golden_test SOURCES mission_golden_test.cc
  DEPS snake::scripting snake::daemon)
target_compile_definitions(scripting_mission_golden_test PRIVATE SNAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The interpreter in simulated time: timing, step budget, stack and depth limits, stop and fault
# semantics, call stacks, no allocation in steady state, mutated scripts.
snake_add_test(NAME scripting_interpreter_test SOURCES interpreter_test.cc
  DEPS snake::scripting snake::daemon snake::tests)
# The example missions (missions/*.mission, the README's demo among them) check clean and run.
snake_add_test(NAME scripting_example_missions_test SOURCES example_missions_test.cc
  DEPS snake::scripting snake::daemon)
target_compile_definitions(scripting_example_missions_test PRIVATE SNAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
