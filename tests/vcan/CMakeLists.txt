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
