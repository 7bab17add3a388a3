# snake_tests: support code for the test executables (malloc guard).
add_library(snake_tests OBJECT limit_malloc.cc)
target_include_directories(snake_tests PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(snake_tests PRIVATE snake_warnings snake_sanitizers)
add_library(snake::tests ALIAS snake_tests)

snake_add_test(NAME limit_malloc_test SOURCES limit_malloc_test.cc DEPS snake::tests)
