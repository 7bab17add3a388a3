# snake_gaits: parameterized gaits (the compound serpenoid and the gaits built on it, helix, pipe
# crawling with the bending mode), helix geometry conversions, smooth transitions, joint limits,
# and the torque-controlled low-impedance motions of Ch. 9. Depends on common only (the gait
# function is shared with estimators through common).
snake_add_library(NAME gaits
  SOURCES src/gait_parameters.cc src/helix_geometry.cc src/joint_limits.cc src/gait_generator.cc
    src/parameter_control.cc src/compliant_controller.cc src/low_impedance.cc src/pipe_navigation.cc
  DEPS snake::common)
