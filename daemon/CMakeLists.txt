# snake_daemon: snaked and snakectl. Not built yet (issue 8). Links everything.
snake_add_library(NAME daemon
  DEPS snake::vcan_sim snake::drivers snake::protocol snake::estimators snake::gaits
       snake::scripting snake::common)
