foreach(unit hex bytes random stack_thread)
  snake_add_test(NAME ${unit}_test SOURCES ${unit}_test.cc DEPS snake::common)
endforeach()

# The gait function shared by gaits and estimators (pure; random.h for the Jacobian checks).
snake_add_test(NAME gait_function_test SOURCES gait_function_test.cc DEPS snake::common snake::tests)
