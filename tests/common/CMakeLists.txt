foreach(unit hex bytes random)
  snake_add_test(NAME ${unit}_test SOURCES ${unit}_test.cc DEPS snake::common)
endforeach()
