# snake_vcan_sim: the emulator of whole SEA module chains (physics, firmware, sensors, world,
# transports, fault injection). Layering: common <- protocol <- drivers <- vcan_sim.
snake_add_library(NAME vcan_sim
  SOURCES
    src/canopen_node.cc
    src/clients.cc
    src/chain.cc
    src/emulator.cc
    src/firmware.cc
    src/kinematics.cc
    src/link_impairment.cc
    src/modified_pid.cc
    src/module.cc
    src/sea_plant.cc
    src/sensors.cc
    src/sim_can_bus.cc
    src/thermal.cc
    src/transports.cc
    src/world.cc
  DEPS snake::drivers snake::protocol snake::common Eigen3::Eigen Boost::headers Threads::Threads)

snake_add_protobuf(TARGET snake_vcan_sim ROOT ${CMAKE_CURRENT_SOURCE_DIR}/proto
  FILES snake/sim/v1/scenario.proto)

# snake-sim: the emulator as a process (real time or as fast as possible).
snake_add_executable(NAME snake-sim SOURCES tools/snake_sim_main.cc DEPS snake::vcan_sim)

# snake-probe: a client of a running snake-sim on every transport, built from the protocol
# codecs alone (the client half of the README's demo until snaked exists).
snake_add_executable(NAME snake-probe SOURCES tools/snake_probe_main.cc DEPS snake::vcan_sim)
