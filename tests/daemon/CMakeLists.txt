# The daemon's parts, one test per unit.

# The control loop: absolute schedule, statistics, overruns, real-time requests and arming, no
# allocation per cycle; the seqlock its statistics cross threads through.
snake_add_test(NAME daemon_control_loop_test SOURCES control_loop_test.cc DEPS snake::daemon snake::tests)
