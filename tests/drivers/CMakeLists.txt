# Pure units.
foreach(unit chain_order registry latency_histogram can_bus_state)
  snake_add_test(NAME drivers_${unit}_test SOURCES ${unit}_test.cc DEPS snake::drivers snake::tests)
endforeach()
# On a real vcan interface: label vcan, run by the vcan suite (tests/vcan/run), on this machine's
# vcan or in a VM.
snake_add_test(NAME drivers_socketcan_bus_test SOURCES socketcan_bus_test.cc DEPS snake::drivers snake::tests
  LABELS vcan)

# Against the emulator (vcan_sim) over real sockets, ptys and the virtual CAN buses.
foreach(unit discovery meta_link meta_group segmented_group tcp_client tcp_link canopen_master lss_master can_autonumber can_group)
  snake_add_test(NAME drivers_${unit}_test SOURCES ${unit}_test.cc DEPS snake::drivers snake::vcan_sim snake::tests)
endforeach()
