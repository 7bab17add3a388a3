cmake_minimum_required(VERSION 3.25)
project(snaked VERSION 0.1.0 LANGUAGES CXX)

# Options. The presets in CMakePresets.json set these; the defaults suit a developer build.
option(SNAKE_WERROR "Treat compiler warnings as errors (CI turns this on)" OFF)
option(SNAKE_BUILD_TESTS "Build the GoogleTest suites" ON)
option(SNAKE_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(SNAKE_BUILD_FUZZERS "Build the libFuzzer targets (needs clang)" OFF)
set(SNAKE_SANITIZE "" CACHE STRING "Sanitizers to enable, e.g. 'address,undefined'")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

if(SNAKE_BUILD_FUZZERS)
  # Coverage instrumentation for every target; the fuzz executables add -fsanitize=fuzzer.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(SnakeTargets)

find_package(Threads REQUIRED)
find_package(Protobuf REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
# Eigen puts the blocking buffers of its matrix products and triangular solves on the heap above
# EIGEN_STACK_ALLOCATION_LIMIT (128 KiB by default). The pose filter's products reach 1.5 MiB at
# 64 modules (UKF: G = I + Y^T Y with 448 rows and 411 sigma points), so at the default its update
# allocated from 24 modules on. 4 MiB keeps them on the stack of the thread that runs it (8 MiB by
# default; the daemon's estimator thread asks for 16 MiB). On every target that uses Eigen, so all
# translation units agree on Eigen's inline code.
set_property(TARGET Eigen3::Eigen APPEND PROPERTY INTERFACE_COMPILE_DEFINITIONS EIGEN_STACK_ALLOCATION_LIMIT=4194304)

if(SNAKE_BUILD_TESTS)
  enable_testing()
  find_package(GTest CONFIG REQUIRED)
  include(GoogleTest)
endif()
if(SNAKE_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# Layering (a lower layer never depends on a higher one; tests/layering_check enforces it):
#   common <- protocol <- drivers <- vcan_sim
#   common <- estimators, common <- gaits, common <- scripting
#   daemon links everything.
add_subdirectory(common)
add_subdirectory(protocol)
add_subdirectory(drivers)
add_subdirectory(vcan_sim)
add_subdirectory(estimators)
add_subdirectory(gaits)
add_subdirectory(scripting)
add_subdirectory(daemon)


if(SNAKE_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(SNAKE_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
if(SNAKE_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
