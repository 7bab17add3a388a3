foreach(unit chain_order)
  snake_add_test(NAME drivers_${unit}_test SOURCES ${unit}_test.cc DEPS snake::drivers snake::tests)
endforeach()
