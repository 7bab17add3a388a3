# snake_estimators: virtual chassis, pose-and-shape filters, gait-parameter EKF, thermal model.
# Depends on common (and Eigen) only; estimators/README.md says what is built.
snake_add_library(NAME estimators
  SOURCES src/thermal.cc src/spring_stiffness.cc
    src/body_frames.cc src/kinematics.cc src/virtual_chassis.cc
    src/pose_model.cc src/pose_filter.cc src/outlier_detector.cc
    src/gait_parameter_ekf.cc
    src/sensor_log.cc src/hierarchical_attitude.cc src/helix_centreline.cc
  DEPS snake::common Eigen3::Eigen)

# snake-estimate: a filter configuration over a recorded sensor log, estimates as CSV.
# It also reads snaked's telemetry log (sqlite; the tool links sqlite, the library does not).
find_package(SQLite3 REQUIRED)
snake_add_executable(NAME snake-estimate SOURCES tools/snake_estimate_main.cc tools/telemetry_sensor_log.cc
  DEPS snake::estimators SQLite::SQLite3)
