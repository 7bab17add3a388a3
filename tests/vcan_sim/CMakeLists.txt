foreach(unit sea_plant modified_pid thermal firmware kinematics world module chain sim_can_bus
             canopen_node link_impairment transports emulator)
  snake_add_test(NAME vcan_sim_${unit}_test SOURCES ${unit}_test.cc DEPS snake::vcan_sim snake::tests)
endforeach()
