# snake_daemon's tests (one GoogleTest executable per unit).

# --- configuration, sd_notify, signals and the systemd units (issue 8) ----------------------
# The configuration: the example files parse, syntax and semantic errors name file:line:col
# and the field, the defaults, DefaultSimConfig, and what a SIGHUP may change (PlanReload).
snake_add_test(NAME daemon_config_test SOURCES config_test.cc DEPS snake::daemon)
target_compile_definitions(daemon_config_test PRIVATE
  SNAKE_DAEMON_CONFIG_DIR="${PROJECT_SOURCE_DIR}/daemon/config")
# sd_notify against a fake $NOTIFY_SOCKET, and the watchdog interval.
snake_add_test(NAME daemon_systemd_notify_test SOURCES systemd_notify_test.cc DEPS snake::daemon)
# The loops' heartbeats and the watchdog gate (WATCHDOG=1 only while every loop is healthy).
snake_add_test(NAME daemon_loop_health_test SOURCES loop_health_test.cc DEPS snake::daemon)
# SIGTERM, SIGINT, SIGHUP and SIGUSR1 through the signalfd.
snake_add_test(NAME daemon_signal_set_test SOURCES signal_set_test.cc DEPS snake::daemon)
# `systemd-analyze verify` on every unit of systemd/ (skipped without systemd-analyze), and
# the sysusers/tmpfiles snippets applied to a scratch root.
add_test(NAME daemon_systemd_verify
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/systemd_verify_test.sh ${PROJECT_SOURCE_DIR}/systemd
          ${PROJECT_BINARY_DIR})
set_tests_properties(daemon_systemd_verify PROPERTIES LABELS "unit" TIMEOUT 60 SKIP_RETURN_CODE 77)
# --- end of configuration, sd_notify, signals and the systemd units -------------------------

# The daemon's units: the SPSC ring, the sqlite3 telemetry log (schema, batching, drops, events,
# retention, CSV export, no allocation on the push path, integrity after SIGKILL) and the
# candump -l log format.
find_package(SQLite3 REQUIRED)
snake_add_test(NAME daemon_spsc_queue_test SOURCES spsc_queue_test.cc DEPS snake::daemon Threads::Threads)
snake_add_test(NAME daemon_candump_log_test SOURCES candump_log_test.cc DEPS snake::daemon)
snake_add_test(NAME daemon_telemetry_log_test SOURCES telemetry_log_test.cc
  DEPS snake::daemon snake::tests SQLite::SQLite3)
snake_add_test(NAME daemon_telemetry_crash_test SOURCES telemetry_crash_test.cc
  DEPS snake::daemon SQLite::SQLite3)

# The control loop: absolute schedule, statistics, overruns, real-time requests and arming, no
# allocation per cycle; the seqlock its statistics cross threads through.
snake_add_test(NAME daemon_control_loop_test SOURCES control_loop_test.cc DEPS snake::daemon snake::tests)

# The mission host: commands validated into the gaits library's units and queued for the control
# thread; telemetry from the control thread's snapshot.
snake_add_test(NAME daemon_mission_host_test SOURCES mission_host_test.cc DEPS snake::daemon)
target_compile_definitions(daemon_mission_host_test PRIVATE SNAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# --- safety supervisor and lifecycle (issue 8) ----------------------------------------------
# Limits with every strategy, e-stop within one cycle (also from a real SIGUSR1 handler),
# latched faults and explicit clear, module loss (DEGRADE / STOP_CHAIN), bus off, command
# lifetimes, arming refusals, the event ring and no allocation in Supervisor::Cycle().
snake_add_test(NAME daemon_supervisor_test SOURCES supervisor_test.cc DEPS snake::daemon snake::tests Threads::Threads)
# In closed loop against vcan_sim's in-process 16-module chain: an overheated module holds the
# chain, and it stays held after the module cools until an explicit clear.
snake_add_test(NAME daemon_supervisor_emulator_test SOURCES supervisor_emulator_test.cc DEPS snake::daemon)
# --- end of safety supervisor and lifecycle ---------------------------------------------------

# --- the CLI socket (issue 8) ---------------------------------------------------------------
# The wire format (JSON lines of cli.proto, golden strings), the command lease, snakectl's
# request building and printing, and the server on a real socket with a fake handler (peer
# credentials from a child that drops to uid 65534 when run as root).
snake_add_test(NAME daemon_cli_protocol_test SOURCES cli_protocol_test.cc DEPS snake::daemon)
snake_add_test(NAME daemon_lease_test SOURCES lease_test.cc DEPS snake::daemon)
snake_add_test(NAME daemon_cli_client_test SOURCES cli_client_test.cc DEPS snake::daemon)
snake_add_test(NAME daemon_cli_server_test SOURCES cli_server_test.cc DEPS snake::daemon Threads::Threads)
# A CliServer with a scripted handler for tests/tools/snakectl_cli_test.sh (not part of the product).
add_executable(fake_cli_daemon fake_cli_daemon.cc)
target_link_libraries(fake_cli_daemon PRIVATE snake::daemon snake_warnings snake_sanitizers)
# --- end of the CLI socket --------------------------------------------------------------------

# snaked's control cycle: feedback -> estimator -> gait or compliant controller -> supervisor
# -> commands; no allocation per cycle; closed loop against vcan_sim's chain.
snake_add_test(NAME daemon_control_cycle_test SOURCES control_cycle_test.cc DEPS snake::daemon snake::tests)

# End to end: the snaked binary with emulators in and out of its process (UDP and the CAN hub),
# the CLI protocol, the sqlite log, kill -9, a module's death, a fake NOTIFY_SOCKET.
snake_add_test(NAME daemon_snaked_e2e_test SOURCES snaked_e2e_test.cc LABELS e2e SERIAL TIMEOUT 240
  DEPS snake::daemon snake::drivers snake::vcan_sim snake::tests SQLite::SQLite3)
target_compile_definitions(daemon_snaked_e2e_test PRIVATE
  SNAKED_BINARY="$<TARGET_FILE:snaked>" SNAKE_SIM_BINARY="$<TARGET_FILE:snake-sim>"
  SNAKE_ESTIMATE_BINARY="$<TARGET_FILE:snake-estimate>" SNAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(daemon_snaked_e2e_test snaked snake-sim snake-estimate)

# snaked's stderr log: journald priority prefixes and the rate limit.
snake_add_test(NAME daemon_log_test SOURCES log_test.cc DEPS snake::daemon)
