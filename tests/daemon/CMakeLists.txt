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
