# snake_gaits: parameterized gaits (the compound serpenoid and the gaits built on it, helix, pipe
# crawling with the bending mode), helix geometry conversions, smooth transitions and joint
# limits. Depends on common only (the gait function is shared with estimators through common).
snake_add_library(NAME gaits
  SOURCES src/gait_parameters.cc src/helix_geometry.cc src/gait_generator.cc
    src/parameter_control.cc src/pipe_navigation.cc
  DEPS snake::common)
