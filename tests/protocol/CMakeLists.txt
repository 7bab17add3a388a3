foreach(unit can_decode can_frame can_timing canopen fault_codes framing lss meta_codec object_dictionary
             pdo sdo)
  snake_add_test(NAME ${unit}_test SOURCES ${unit}_test.cc DEPS snake::protocol snake::tests)
endforeach()
