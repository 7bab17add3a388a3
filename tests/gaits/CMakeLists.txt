# The gait library: parameters and their validation; the helix geometry conversions (estimators'
# helix centreline fit is the independent check of the forward-kinematics shape); the generator
# (the spec's gait cases, each gait's defining property, transitions, limits, no allocation).
snake_add_test(NAME gaits_gait_parameters_test SOURCES gait_parameters_test.cc DEPS snake::gaits)
snake_add_test(NAME gaits_helix_geometry_test SOURCES helix_geometry_test.cc
  DEPS snake::gaits snake::estimators)
snake_add_test(NAME gaits_gait_generator_test SOURCES gait_generator_test.cc
  DEPS snake::gaits snake::tests)
snake_add_test(NAME gaits_parameter_control_test SOURCES parameter_control_test.cc DEPS snake::gaits)
# The compliant controller: C1-C5 (C2 and C3 in the gait spec's lag model, closed through the
# real gait-parameter EKF), operator transitions, limits, errors, no allocation.
snake_add_test(NAME gaits_compliant_controller_test SOURCES compliant_controller_test.cc
  DEPS snake::gaits snake::estimators snake::tests)
# The compliant controller in closed loop against vcan_sim's SEA chain: pole climbing across a
# diameter change (ConstrainedWorld) and position compliance against a hand hold (HeldWorld).
snake_add_test(NAME gaits_compliance_closed_loop_test SOURCES compliance_closed_loop_test.cc
  DEPS snake::gaits snake::estimators snake::vcan_sim snake::tests)
# The Ch. 9 low-impedance motions: T32-T39, option errors, no allocation; then in closed loop
# against vcan_sim's chain (torque tracking, rolling in shape, curvature propagation, playback).
snake_add_test(NAME gaits_low_impedance_test SOURCES low_impedance_test.cc DEPS snake::gaits snake::tests)
snake_add_test(NAME gaits_low_impedance_closed_loop_test SOURCES low_impedance_closed_loop_test.cc
  DEPS snake::gaits snake::vcan_sim)
# Pipe navigation: P1-P5 (P2 on vcan_sim's forward kinematics, P4 with the real EKF on a
# lagging plant), the laws, the junction state machine, bad input, no allocation.
snake_add_test(NAME gaits_pipe_navigation_test SOURCES pipe_navigation_test.cc
  DEPS snake::gaits snake::estimators snake::vcan_sim snake::tests)
# Pipe navigation in closed loop against vcan_sim's lagging SEA chain in a rolling pipe, with the
# gait-parameter EKF and the pose filter in the loop.
snake_add_test(NAME gaits_pipe_navigation_closed_loop_test SOURCES pipe_navigation_closed_loop_test.cc
  DEPS snake::gaits snake::estimators snake::vcan_sim snake::tests)
