#include "snake/drivers/time_source.h"

#include <time.h>

#include <cerrno>

namespace snake::drivers {

int64_t MonotonicClock::NowNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

void MonotonicClock::SleepUntilNs(int64_t t_ns) {
  timespec ts{};
  ts.tv_sec = t_ns / 1000000000;
  ts.tv_nsec = t_ns % 1000000000;
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

MonotonicClock& MonotonicClock::Instance() {
  static MonotonicClock clock;
  return clock;
}

}  // namespace snake::drivers
