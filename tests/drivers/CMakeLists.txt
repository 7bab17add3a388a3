# Pure units.
foreach(unit chain_order registry latency_histogram can_bus_state socketcan_bus)
  snake_add_test(NAME drivers_${unit}_test SOURCES ${unit}_test.cc DEPS snake::drivers snake::tests)
endforeach()

# Against the emulator (vcan_sim) over real sockets, ptys and the virtual CAN buses.
foreach(unit discovery meta_link meta_group tcp_client canopen_master lss_master can_autonumber can_group)
  snake_add_test(NAME drivers_${unit}_test SOURCES ${unit}_test.cc DEPS snake::drivers snake::vcan_sim snake::tests)
endforeach()
