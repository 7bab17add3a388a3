# snake_vcan_sim: the module-chain emulator. Not built yet (issue 3); the target exists so the
# layering is fixed: common <- protocol <- drivers <- vcan_sim.
snake_add_library(NAME vcan_sim DEPS snake::drivers)
