# snake_daemon: snaked and snakectl (issue 8; the mission schema and the telemetry log so far).
# Links everything.
find_package(SQLite3 REQUIRED)
snake_add_library(NAME daemon
  SOURCES
    src/control_loop.cc
    src/mission_schema.cc
    src/candump_log.cc
    src/telemetry_log.cc
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)
target_link_libraries(snake_daemon PRIVATE SQLite::SQLite3 Threads::Threads)

# snakectl (only `check` so far; the daemon commands come with snaked).
snake_add_executable(NAME snakectl SOURCES src/snakectl_main.cc DEPS snake::daemon)
