# snake_vcan_sim: the emulator of whole SEA module chains (physics, firmware, sensors, world,
# transports, fault injection). Layering: common <- protocol <- drivers <- vcan_sim.
snake_add_library(NAME vcan_sim
  SOURCES
    src/canopen_node.cc
    src/chain.cc
    src/firmware.cc
    src/kinematics.cc
    src/modified_pid.cc
    src/module.cc
    src/sea_plant.cc
    src/sensors.cc
    src/sim_can_bus.cc
    src/thermal.cc
    src/world.cc
  DEPS snake::drivers snake::protocol snake::common Eigen3::Eigen)
