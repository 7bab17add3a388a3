#include "snake/drivers/time_source.h"

#include <poll.h>
#include <time.h>

#include <algorithm>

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

void WaitFdReadable(int fd, int64_t deadline_ns) {
  const int64_t left = std::max<int64_t>(0, deadline_ns - MonotonicClock::Instance().NowNs());
  const timespec ts{static_cast<time_t>(left / 1000000000), static_cast<long>(left % 1000000000)};
  pollfd p{fd, POLLIN, 0};
  ::ppoll(&p, 1, &ts, nullptr);
}

int64_t RealtimeStampToMonotonicNs(int64_t realtime_sec, int64_t realtime_nsec) {
  // The offset is read now, not at reception: a clock step in between shifts the stamp.
  timespec real{}, mono{};
  clock_gettime(CLOCK_REALTIME, &real);
  clock_gettime(CLOCK_MONOTONIC, &mono);
  const int64_t offset = (static_cast<int64_t>(mono.tv_sec) - real.tv_sec) * 1000000000 + (mono.tv_nsec - real.tv_nsec);
  return realtime_sec * 1000000000 + realtime_nsec + offset;
}

MonotonicClock& MonotonicClock::Instance() {
  static MonotonicClock clock;
  return clock;
}

}  // namespace snake::drivers
