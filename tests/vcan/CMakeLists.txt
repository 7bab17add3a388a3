# The vcan suite (label vcan): real SocketCAN. tests/vcan/run runs it on this machine's vcan0 and
# vcan1 where the kernel has them, else inside a QEMU VM (tests/vcan/run-in-vm); the default
# test presets leave the label out, and scripts/setup.sh test runs it after them.
find_package(SQLite3 REQUIRED)
snake_add_test(NAME vcan_e2e_test SOURCES vcan_e2e_test.cc LABELS vcan SERIAL TIMEOUT 900
  DEPS snake::daemon snake::drivers snake::tests SQLite::SQLite3)
target_include_directories(vcan_e2e_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/daemon)
target_compile_definitions(vcan_e2e_test PRIVATE
  SNAKED_BINARY="$<TARGET_FILE:snaked>" SNAKE_SIM_BINARY="$<TARGET_FILE:snake-sim>"
  SNAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(vcan_e2e_test snaked snake-sim)

# SocketCAN tests that live with their units (skipped there when vcan0 is missing): the vcan
# suite runs them again, where SNAKE_REQUIRE_VCAN=1 fails them instead.
add_test(NAME vcan_can_autonumber_on_socketcan
  COMMAND drivers_can_autonumber_test --gtest_filter=CanAutonumberTest.ShuffledSerialsGiveThePhysicalOrderOnSocketCan)
add_test(NAME vcan_sim_modules_on_socketcan
  COMMAND vcan_sim_transports_test --gtest_filter=SocketCanTransportTest.*)
set_tests_properties(vcan_can_autonumber_on_socketcan vcan_sim_modules_on_socketcan PROPERTIES LABELS vcan TIMEOUT 300)

# The scripts' failure paths (QEMU and apt-cache stubbed): bad arguments, no kernel package, a VM
# that does not report. In the default suite.
add_test(NAME vcan_scripts_fail_loudly COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/scripts_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(vcan_scripts_fail_loudly PROPERTIES LABELS unit TIMEOUT 120)
