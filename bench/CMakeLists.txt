add_executable(snake_bench protocol_bench.cc)
target_link_libraries(snake_bench PRIVATE snake::protocol benchmark::benchmark_main snake_warnings)
