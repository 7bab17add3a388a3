# snake_daemon: snaked and snakectl (issue 8; so far the control loop, the mission schema, the
# telemetry log, the configuration, sd_notify and signals, the CLI socket). Links everything.
find_package(SQLite3 REQUIRED)
snake_add_library(NAME daemon
  SOURCES
    src/candump_log.cc
    src/chain_connection.cc
    src/cli_client.cc
    src/cli_protocol.cc
    src/cli_server.cc
    src/config.cc
    src/control_cycle.cc
    src/control_loop.cc
    src/daemon.cc
    src/lease.cc
    src/log.cc
    src/loop_health.cc
    src/mission_host.cc
    src/mission_schema.cc
    src/signal_set.cc
    src/supervisor.cc
    src/torque_motion.cc
    src/systemd_notify.cc
    src/telemetry_log.cc
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)
target_link_libraries(snake_daemon PRIVATE SQLite::SQLite3 Threads::Threads)

# --- configuration, sd_notify, loop health and signals (issue 8) ---------------------------
# The configuration schema (daemon/proto/snaked/v1/config.proto), included as
# "snaked/v1/config.pb.h".
snake_add_protobuf(TARGET snake_daemon ROOT ${CMAKE_CURRENT_SOURCE_DIR}/proto
  FILES snaked/v1/config.proto snaked/v1/cli.proto)
# sd_notify(3) and sd_watchdog_enabled(3) come from libsystemd (Debian: libsystemd-dev).
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET GLOBAL libsystemd)
target_link_libraries(snake_daemon PRIVATE PkgConfig::SYSTEMD)
# --- end of configuration, sd_notify and signals ---------------------------------------------

# --- the CLI socket (issue 8) ---------------------------------------------------------------
# snaked/v1/cli.proto (above) is the wire format; its JSON lines go through protobuf's own JSON
# mapping (libprotobuf, already linked). The server runs Boost.Asio (header-only) on its thread.
target_link_libraries(snake_daemon PUBLIC protobuf::libprotobuf PRIVATE Boost::headers)
# --- end of the CLI socket --------------------------------------------------------------------

# snakectl: `check` (no daemon needed) and the daemon commands over the CLI socket.
snake_add_executable(NAME snakectl SOURCES src/snakectl_main.cc DEPS snake::daemon)
# snaked: the daemon.
snake_add_executable(NAME snaked SOURCES src/snaked_main.cc DEPS snake::daemon)
