# snake_daemon: snaked and snakectl (issue 8; so far the control loop, the mission schema, the
# telemetry log, the configuration, sd_notify and signals). Links everything.
find_package(SQLite3 REQUIRED)
snake_add_library(NAME daemon
  SOURCES
    src/candump_log.cc
    src/config.cc
    src/control_loop.cc
    src/loop_health.cc
    src/mission_host.cc
    src/mission_schema.cc
    src/signal_set.cc
    src/supervisor.cc
    src/systemd_notify.cc
    src/telemetry_log.cc
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)
target_link_libraries(snake_daemon PRIVATE SQLite::SQLite3 Threads::Threads)

# --- configuration, sd_notify, loop health and signals (issue 8) ---------------------------
# The configuration schema (daemon/proto/snaked/v1/config.proto), included as
# "snaked/v1/config.pb.h".
snake_add_protobuf(TARGET snake_daemon ROOT ${CMAKE_CURRENT_SOURCE_DIR}/proto
  FILES snaked/v1/config.proto)
# sd_notify(3) and sd_watchdog_enabled(3) come from libsystemd (Debian: libsystemd-dev).
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET GLOBAL libsystemd)
target_link_libraries(snake_daemon PRIVATE PkgConfig::SYSTEMD)
# --- end of configuration, sd_notify and signals ---------------------------------------------

# snakectl (only `check` so far; the daemon commands come with snaked).
snake_add_executable(NAME snakectl SOURCES src/snakectl_main.cc DEPS snake::daemon)
