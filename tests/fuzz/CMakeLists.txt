# libFuzzer targets (fuzz preset: clang, -fsanitize=fuzzer plus address and undefined).
# Run them with scripts/fuzz.sh (README: "Fuzzing").
foreach(target meta_decode serial_framer delimited_framer cobs can_decoders)
  add_executable(fuzz_${target} fuzz_${target}.cc)
  target_link_libraries(fuzz_${target} PRIVATE snake::protocol snake_sanitizers)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()

# Drivers: text parsers (address ranges, manifests), the chain-order solver, and the CANopen
# master with the CAN group fed arbitrary frames.
foreach(target drivers_text chain_order can_master)
  add_executable(fuzz_${target} fuzz_${target}.cc)
  target_link_libraries(fuzz_${target} PRIVATE snake::drivers snake_sanitizers)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()

# Estimators: the sensor log parser.
foreach(target sensor_log)
  add_executable(fuzz_${target} fuzz_${target}.cc)
  target_link_libraries(fuzz_${target} PRIVATE snake::estimators snake::protocol snake_sanitizers)  # protocol: fuzz_check.h
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()

# Scripting: the mission language's lexer and parser.
# fuzz_check.h includes the header-only snake/protocol/framing.h: its include folder is enough.
foreach(target mission_parser)
  add_executable(fuzz_${target} fuzz_${target}.cc)
  target_link_libraries(fuzz_${target} PRIVATE snake::scripting snake_sanitizers)
  target_include_directories(fuzz_${target} PRIVATE ${PROJECT_SOURCE_DIR}/protocol/include)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()

# Scripting: the whole pipeline (parse, check against the daemon's mission schema, run bounded).
foreach(target mission_checker)
  add_executable(fuzz_${target} fuzz_${target}.cc)
  target_link_libraries(fuzz_${target} PRIVATE snake::scripting snake::daemon snake_sanitizers)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()

# The daemon: the configuration, the CLI's JSON lines, candump lines, socket modes, quantities.
foreach(target daemon_text)
  add_executable(fuzz_${target} fuzz_${target}.cc)
  target_link_libraries(fuzz_${target} PRIVATE snake::daemon snake_sanitizers)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()
