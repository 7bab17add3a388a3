# snake_daemon: snaked and snakectl (issue 8; only the mission schema so far). Links everything.
snake_add_library(NAME daemon
  SOURCES
    src/config.cc
    src/loop_health.cc
    src/mission_schema.cc
    src/signal_set.cc
    src/systemd_notify.cc
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)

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
