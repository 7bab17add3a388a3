# snake_protocol: the wire formats shared by the daemon and the module emulator. Pure codecs:
# bytes in, typed values out; no sockets, no threads.
snake_add_library(NAME protocol
  SOURCES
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

# Generated code: protoc runs with protocol/proto as the only import root, so the files land in
# gen/snake/v1/ and are included as "snake/v1/meta.pb.h". (CMake 3.25's protobuf_generate adds
# the source directory as a first root, which breaks the import paths, hence the explicit rule.)
set(snake_proto_root ${CMAKE_CURRENT_SOURCE_DIR}/proto)
set(snake_proto_out ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${snake_proto_out})
set(snake_proto_files snake/v1/faults.proto snake/v1/meta.proto)
set(snake_proto_generated)
foreach(rel ${snake_proto_files})
  string(REGEX REPLACE "\\.proto$" "" stem ${rel})
  set(outputs ${snake_proto_out}/${stem}.pb.h ${snake_proto_out}/${stem}.pb.cc)
  add_custom_command(
    OUTPUT ${outputs}
    COMMAND protobuf::protoc --cpp_out=${snake_proto_out} -I ${snake_proto_root}
            ${snake_proto_root}/${rel}
    DEPENDS ${snake_proto_root}/${rel} protobuf::protoc
    COMMENT "protoc ${rel}"
    VERBATIM)
  list(APPEND snake_proto_generated ${outputs})
endforeach()
target_sources(snake_protocol PRIVATE ${snake_proto_generated})
# Generated code is not ours to lint: its headers are SYSTEM and its sources compile quietly.
target_include_directories(snake_protocol SYSTEM PUBLIC $<BUILD_INTERFACE:${snake_proto_out}>)
set_source_files_properties(${snake_proto_generated} PROPERTIES COMPILE_OPTIONS "-w")

# snake-wire: encode/decode tool for every framing and CAN frame, and the protocol demo.
snake_add_executable(NAME snake-wire
  SOURCES tools/snake_wire_main.cc
  DEPS snake::protocol)
