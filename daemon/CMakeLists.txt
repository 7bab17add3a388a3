# snake_daemon: snaked and snakectl (issue 8; only the mission schema so far). Links everything.
snake_add_library(NAME daemon
  SOURCES
    src/control_loop.cc
    src/mission_schema.cc
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)

# snakectl (only `check` so far; the daemon commands come with snaked).
snake_add_executable(NAME snakectl SOURCES src/snakectl_main.cc DEPS snake::daemon)
