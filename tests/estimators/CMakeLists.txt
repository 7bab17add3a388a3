# Kinematics and body frames (the virtual chassis); vcan_sim is linked for the cross-checks
# against the emulator's ground-truth kinematics.
foreach(unit kinematics virtual_chassis body_frames helix_centreline)
  snake_add_test(NAME estimators_${unit}_test SOURCES ${unit}_test.cc
    DEPS snake::estimators snake::vcan_sim snake::tests)
endforeach()

# Thermal and spring-stiffness estimators; vcan_sim is the ground truth of their closed-loop
# tests (the emulator's three-node thermal plant and its spring-softening fault).
foreach(unit thermal spring_stiffness)
  snake_add_test(NAME estimators_${unit}_test SOURCES ${unit}_test.cc
    DEPS snake::estimators snake::vcan_sim snake::tests)
endforeach()

# The sensor log parser (pure); vcan_sim for the check that snake-sim's logs parse.
snake_add_test(NAME estimators_sensor_log_test SOURCES sensor_log_test.cc
  DEPS snake::estimators snake::vcan_sim snake::tests)

# The gait-parameter EKF (vcan_sim for the end-to-end estimate of a gait commanded to an emulated
# chain); its measurement model, the gait function, is tested in tests/common.
snake_add_test(NAME estimators_gait_parameter_ekf_test SOURCES gait_parameter_ekf_test.cc
  DEPS snake::estimators snake::vcan_sim snake::tests)

# The pose-and-shape estimator: its models, outlier detection and the three filters (on data
# generated from the models).
foreach(unit pose_model outlier_detector pose_filter)
  snake_add_test(NAME estimators_${unit}_test SOURCES ${unit}_test.cc
    DEPS snake::estimators snake::tests)
endforeach()

# The hierarchical attitude estimator, against vcan_sim's chains.
snake_add_test(NAME estimators_hierarchical_attitude_test SOURCES hierarchical_attitude_test.cc
  DEPS snake::estimators snake::vcan_sim snake::tests)

# The pose filters end to end against vcan_sim's chains.
snake_add_test(NAME estimators_pose_filter_sim_test SOURCES pose_filter_sim_test.cc
  DEPS snake::estimators snake::vcan_sim snake::tests)
