# snake_protocol: the wire formats shared by the daemon and the module emulator. Pure codecs:
# bytes in, typed values out; no sockets, no threads.
snake_add_library(NAME protocol
  SOURCES
    src/can_decode.cc
    src/can_frame.cc
    src/can_timing.cc
    src/canopen.cc
    src/fault_codes.cc
    src/framing.cc
    src/lss.cc
    src/meta_codec.cc
    src/object_dictionary.cc
    src/pdo.cc
    src/sdo.cc
    src/status.cc
  DEPS snake::common protobuf::libprotobuf Boost::headers)

snake_add_protobuf(TARGET snake_protocol ROOT ${CMAKE_CURRENT_SOURCE_DIR}/proto
  FILES snake/v1/faults.proto snake/v1/meta.proto)

# snake-wire: encode/decode tool for every framing and CAN frame, and the protocol demo.
snake_add_executable(NAME snake-wire
  SOURCES tools/snake_wire_main.cc
  DEPS snake::protocol)
