# snake_common: small shared pieces with no dependency on any other folder; the gait function
# (Eigen for its Jacobian) is shared by gaits and estimators.
snake_add_library(NAME common
  SOURCES src/hex.cc src/gait_function.cc src/stack_thread.cc
  DEPS Threads::Threads Eigen3::Eigen)
