# Google Benchmark programs (scripts/setup.sh bench runs them in the release preset).
add_executable(snake_bench protocol_bench.cc)
target_link_libraries(snake_bench PRIVATE snake::protocol benchmark::benchmark_main snake_warnings)

add_executable(snake_sim_bench vcan_sim_bench.cc)
target_link_libraries(snake_sim_bench PRIVATE snake::vcan_sim benchmark::benchmark_main snake_warnings)
