# snake_drivers: the daemon's transports. So far: the CAN transport interface and a basic
# SocketCAN bus (what the emulator needs). UDP/TCP/serial drivers, the CANopen master,
# discovery, autonumbering and cyclic group I/O come with issue 4.
snake_add_library(NAME drivers
  SOURCES src/socketcan_bus.cc
  DEPS snake::protocol)
