# Kinematics and body frames (the virtual chassis); vcan_sim is linked for the cross-checks
# against the emulator's ground-truth kinematics.
foreach(unit kinematics virtual_chassis body_frames)
  snake_add_test(NAME estimators_${unit}_test SOURCES ${unit}_test.cc
    DEPS snake::estimators snake::vcan_sim snake::tests)
endforeach()
