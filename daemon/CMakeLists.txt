# snake_daemon: snaked and snakectl (issue 8; the mission schema and the telemetry log so far).
# Links everything.
find_package(SQLite3 REQUIRED)
snake_add_library(NAME daemon
  SOURCES
    src/mission_schema.cc
    src/candump_log.cc
    src/telemetry_log.cc
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)
target_link_libraries(snake_daemon PRIVATE SQLite::SQLite3 Threads::Threads)
