# Google Benchmark programs (scripts/setup.sh bench runs them in the release preset).
add_executable(snake_bench protocol_bench.cc)
target_link_libraries(snake_bench PRIVATE snake::protocol benchmark::benchmark_main snake_warnings)

add_executable(snake_sim_bench vcan_sim_bench.cc)
target_link_libraries(snake_sim_bench PRIVATE snake::vcan_sim benchmark::benchmark_main snake_warnings)

add_executable(snake_estimators_bench estimators_bench.cc)
target_link_libraries(snake_estimators_bench PRIVATE snake::estimators benchmark::benchmark_main snake_warnings)

add_executable(snake_estimators_thermal_bench estimators_thermal_bench.cc)
target_link_libraries(snake_estimators_thermal_bench PRIVATE snake::estimators benchmark::benchmark_main snake_warnings)

add_executable(snake_estimators_gait_ekf_bench estimators_gait_ekf_bench.cc)
target_link_libraries(snake_estimators_gait_ekf_bench PRIVATE snake::estimators benchmark::benchmark_main snake_warnings)

add_executable(snake_estimators_filter_bench estimators_filter_bench.cc)
target_link_libraries(snake_estimators_filter_bench PRIVATE snake::estimators benchmark::benchmark_main snake_warnings)

add_executable(snake_estimators_attitude_bench estimators_attitude_bench.cc)
target_link_libraries(snake_estimators_attitude_bench PRIVATE snake::estimators benchmark::benchmark_main snake_warnings)

add_executable(snake_gaits_bench gaits_bench.cc)
target_link_libraries(snake_gaits_bench PRIVATE snake::gaits benchmark::benchmark_main snake_warnings)

# Gait-based compliant control per cycle: the gait function, the controller, the EKF, both.
add_executable(snake_compliance_bench compliance_bench.cc)
target_link_libraries(snake_compliance_bench PRIVATE snake::gaits snake::estimators benchmark::benchmark_main
  snake_warnings)
add_executable(snake_low_impedance_bench low_impedance_bench.cc)
target_link_libraries(snake_low_impedance_bench PRIVATE snake::gaits benchmark::benchmark_main snake_warnings)

# End-to-end: the drivers' UDP discovery and group cycle against snake-sim in another process
# (bench/udp_e2e.sh runs both).
add_executable(snake-udp-bench udp_group_e2e.cc)
target_link_libraries(snake-udp-bench PRIVATE snake::drivers snake_warnings)

# End-to-end CAN in simulated time: the drivers' CANopen master (LSS discovery and autonumbering,
# the SYNC/PDO group cycle back to back) against vcan_sim's modules on the in-process bus.
add_executable(snake-can-bench can_e2e.cc)
target_link_libraries(snake-can-bench PRIVATE snake::drivers snake::vcan_sim snake_warnings)

# The pose filters' accuracy benchmark in emulation (thesis Tables 4.1-4.6, Fig. 4.9; EST-1..10):
# a plain program, run by `scripts/setup.sh accuracy`; tests/tools/accuracy_smoke_test.sh runs
# its --quick mode.
add_executable(snake-estimators-accuracy estimators_accuracy.cc)
target_link_libraries(snake-estimators-accuracy PRIVATE snake::estimators snake::vcan_sim snake_warnings)

# Pipe navigation per cycle (navigator, the 7-parameter gait EKF, both), 16 and 32 joints.
add_executable(snake_pipe_navigation_bench pipe_navigation_bench.cc)
target_link_libraries(snake_pipe_navigation_bench PRIVATE snake::gaits snake::estimators benchmark::benchmark_main
  snake_warnings)

# The mission language: parse + check of a 1,000-line mission, and the interpreter's tick cost.
add_executable(snake_scripting_bench scripting_bench.cc)
target_link_libraries(snake_scripting_bench PRIVATE snake::scripting snake::daemon benchmark::benchmark_main snake_warnings)

# The sqlite3 telemetry log: sustained rows/s (WAL, batched) and a 1 kHz x 32-module run in wall
# time with rows written and dropped.
add_executable(snake_telemetry_log_bench telemetry_log_bench.cc)
target_link_libraries(snake_telemetry_log_bench PRIVATE snake::daemon benchmark::benchmark_main snake_warnings)
