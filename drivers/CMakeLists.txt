# snake_drivers: the daemon's transports (UDP, TCP, serial, SocketCAN and the emulator's virtual
# CAN buses behind small interfaces), the CANopen master, discovery, physical-order
# autonumbering, the module registry and manifest, and cyclic group I/O.
snake_add_library(NAME drivers
  SOURCES
    src/can_autonumber.cc
    src/can_group.cc
    src/canopen_master.cc
    src/can_bus_state.cc
    src/chain_order.cc
    src/discovery.cc
    src/group_io.cc
    src/latency_histogram.cc
    src/lss_master.cc
    src/meta_group.cc
    src/segmented_group.cc
    src/meta_link.cc
    src/registry.cc
    src/socketcan_bus.cc
    src/tcp_client.cc
    src/tcp_link.cc
    src/time_source.cc
  DEPS snake::protocol snake::common protobuf::libprotobuf Boost::headers Threads::Threads)

snake_add_protobuf(TARGET snake_drivers ROOT ${CMAKE_CURRENT_SOURCE_DIR}/proto
  FILES snake/drivers/v1/manifest.proto)

# snake-chain: discovery, autonumbering, manifest check and group cycles from the command line.
snake_add_executable(NAME snake-chain SOURCES tools/snake_chain_main.cc DEPS snake::drivers)
