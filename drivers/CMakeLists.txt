# snake_drivers: transports (UDP, TCP, serial, SocketCAN), CANopen master, discovery and
# autonumbering. Not built yet (issue 4); the target exists so the layering is fixed:
# common <- protocol <- drivers.
snake_add_library(NAME drivers DEPS snake::protocol)
