# Helpers that give every target of the project the same warnings, standard and sanitizers.

add_library(snake_warnings INTERFACE)
target_compile_options(snake_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast -Wcast-align
  -Woverloaded-virtual -Wconversion -Wsign-conversion -Wdouble-promotion
  -Wimplicit-fallthrough -Wformat=2 -Wmissing-declarations -Wundef)
if(SNAKE_WERROR)
  target_compile_options(snake_warnings INTERFACE -Werror)
endif()

add_library(snake_sanitizers INTERFACE)
if(SNAKE_SANITIZE)
  target_compile_options(snake_sanitizers INTERFACE
    -fsanitize=${SNAKE_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(snake_sanitizers INTERFACE -fsanitize=${SNAKE_SANITIZE})
endif()

# snake_add_library(NAME <dir> [SOURCES ...] [DEPS ...])
# Creates snake_<dir> with the alias snake::<dir>. Public headers live in <dir>/include/snake/<dir>/
# and are included as "snake/<dir>/x.h". A folder whose code does not exist yet gets an INTERFACE
# target, so the layering is declared before the code lands.
function(snake_add_library)
  cmake_parse_arguments(ARG "" "NAME" "SOURCES;DEPS" ${ARGN})
  set(target snake_${ARG_NAME})
  if(ARG_SOURCES)
    add_library(${target} STATIC ${ARG_SOURCES})
    target_include_directories(${target} PUBLIC
      $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
    target_compile_features(${target} PUBLIC cxx_std_20)
    target_link_libraries(${target} PUBLIC ${ARG_DEPS} snake_sanitizers PRIVATE snake_warnings)
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  else()
    add_library(${target} INTERFACE)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/include)
      target_include_directories(${target} INTERFACE
        $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
    endif()
    target_link_libraries(${target} INTERFACE ${ARG_DEPS})
  endif()
  add_library(snake::${ARG_NAME} ALIAS ${target})
endfunction()

# snake_add_executable(NAME <name> SOURCES ... [DEPS ...])
function(snake_add_executable)
  cmake_parse_arguments(ARG "" "NAME" "SOURCES;DEPS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SOURCES})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS} snake_warnings snake_sanitizers)
endfunction()

# snake_add_test(NAME <name> SOURCES ... [DEPS ...] [LABELS label] [SERIAL] [TIMEOUT s])
# One GoogleTest executable per unit; every TEST becomes its own CTest test. SERIAL: its tests
# run one at a time, alone (end-to-end tests with real-time loops on a 2-core machine).
function(snake_add_test)
  cmake_parse_arguments(ARG "SERIAL" "NAME;TIMEOUT" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SOURCES})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main
    snake_warnings snake_sanitizers)
  # One label: LABELS replaces "unit" (e2e tests are not unit tests, and the asan preset runs
  # label unit only). gtest_discover_tests cannot pass a list: its generated
  # set_tests_properties() would read the second label as a property name.
  set(labels unit)
  if(ARG_LABELS)
    set(labels ${ARG_LABELS})
  endif()
  set(extra)
  if(ARG_SERIAL)
    list(APPEND extra RUN_SERIAL TRUE)
  endif()
  if(ARG_TIMEOUT)
    list(APPEND extra TIMEOUT ${ARG_TIMEOUT})
  endif()
  gtest_discover_tests(${ARG_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "${labels}" ${extra})
endfunction()

# snake_add_protobuf(TARGET <target> ROOT <import root> FILES <paths relative to ROOT>)
# Runs protoc with ROOT as the only import root (CMake 3.25's protobuf_generate adds the source
# directory as a first root, which breaks the import paths), compiles the generated code into
# <target> and exposes the headers as "<relative path>.pb.h".
function(snake_add_protobuf)
  cmake_parse_arguments(ARG "" "TARGET;ROOT" "FILES" ${ARGN})
  set(out ${CMAKE_CURRENT_BINARY_DIR}/gen)
  file(MAKE_DIRECTORY ${out})
  set(generated)
  foreach(rel ${ARG_FILES})
    string(REGEX REPLACE "\\.proto$" "" stem ${rel})
    set(outputs ${out}/${stem}.pb.h ${out}/${stem}.pb.cc)
    add_custom_command(
      OUTPUT ${outputs}
      COMMAND protobuf::protoc --cpp_out=${out} -I ${ARG_ROOT} ${ARG_ROOT}/${rel}
      DEPENDS ${ARG_ROOT}/${rel} protobuf::protoc
      COMMENT "protoc ${rel}"
      VERBATIM)
    list(APPEND generated ${outputs})
  endforeach()
  target_sources(${ARG_TARGET} PRIVATE ${generated})
  # Generated code is not ours to lint: its headers are SYSTEM and its sources compile quietly.
  target_include_directories(${ARG_TARGET} SYSTEM PUBLIC $<BUILD_INTERFACE:${out}>)
  set_source_files_properties(${generated} PROPERTIES COMPILE_OPTIONS "-w")
endfunction()
