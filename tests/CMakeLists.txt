# One GoogleTest executable per unit (tests/<folder>/<unit>_test.cc).
add_subdirectory(utilities)
add_subdirectory(common)
add_subdirectory(protocol)
add_subdirectory(drivers)
add_subdirectory(vcan_sim)
add_subdirectory(estimators)
add_subdirectory(gaits)
add_subdirectory(scripting)
add_subdirectory(daemon)
add_subdirectory(vcan)

# Layering: lower layers never include headers of higher ones (CMakeLists.txt states the order).
add_test(NAME layering_check
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering_check.cmake)
set_tests_properties(layering_check PROPERTIES LABELS "unit;lint")

# The command-line tools end to end against snake-sim.
add_test(NAME tool_snake_chain_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/snake_chain_cli_test.sh ${PROJECT_BINARY_DIR})
set_tests_properties(tool_snake_chain_cli PROPERTIES LABELS "unit" TIMEOUT 60)
add_test(NAME tool_snake_estimate_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/snake_estimate_cli_test.sh ${PROJECT_BINARY_DIR})
set_tests_properties(tool_snake_estimate_cli PROPERTIES LABELS "unit" TIMEOUT 120)
# snake-estimators-accuracy --quick (bench/; built only with the benchmarks): outputs and bad options.
if(SNAKE_BUILD_BENCHMARKS)
  add_test(NAME tool_accuracy_smoke
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/accuracy_smoke_test.sh ${PROJECT_BINARY_DIR})
  set_tests_properties(tool_accuracy_smoke PROPERTIES LABELS "unit" TIMEOUT 120)
endif()
# bench/timer_latency.sh: its reading of cyclictest's histogram (stubbed) and its errors.
add_test(NAME tool_timer_latency
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/timer_latency_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(tool_timer_latency PROPERTIES LABELS "unit" TIMEOUT 60)
# snakectl check: the example missions pass, bad missions give file:line:col diagnostics and exit 65.
add_test(NAME tool_snakectl_check
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/snakectl_check_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(tool_snakectl_check PROPERTIES LABELS "unit" TIMEOUT 60)
# snakectl's daemon commands against the fake CLI daemon (tests/daemon/fake_cli_daemon.cc): text
# and --json output, exit codes (69 no server, 75 lease held, 64 usage, 65 bad statement), the prompt.
add_test(NAME tool_snakectl_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/snakectl_cli_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(tool_snakectl_cli PROPERTIES LABELS "unit" TIMEOUT 60)
# The real snakectl against the real snaked (emulated chain): output, exit codes, the lease, the
# prompt, log export, a graceful SIGTERM. One at a time, like snaked's other end-to-end tests.
add_test(NAME tool_snakectl_snaked
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/snakectl_snaked_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(tool_snakectl_snaked PROPERTIES LABELS "e2e" TIMEOUT 120 RUN_SERIAL TRUE)
