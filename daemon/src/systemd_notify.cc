#include "snake/daemon/systemd_notify.h"

#include <systemd/sd-daemon.h>
#include <time.h>

#include <cstdlib>
#include <cstring>

namespace snake::daemon {

bool Notifier::enabled() const {
  const char* socket = std::getenv("NOTIFY_SOCKET");
  return socket != nullptr && socket[0] != '\0';
}

NotifyResult Notifier::Send(const std::string& assignments) {
  if (!enabled()) return NotifyResult::kNoSystemd;
  // unset_environment = 0: the children we may start (none today) and later calls keep it.
  const int r = sd_notify(0, assignments.c_str());
  if (r > 0) {
    ++sent_;
    return NotifyResult::kSent;
  }
  if (r == 0) return NotifyResult::kNoSystemd;
  error_ = std::string("sd_notify: ") + std::strerror(-r);
  return NotifyResult::kFailed;
}

NotifyResult Notifier::Ready() { return Send("READY=1"); }

NotifyResult Notifier::Status(std::string_view text) {
  std::string line = "STATUS=";
  for (const char c : text) line += (c == '\n' || c == '\r') ? ' ' : c;
  return Send(line);
}

NotifyResult Notifier::Watchdog() { return Send("WATCHDOG=1"); }

NotifyResult Notifier::Stopping() { return Send("STOPPING=1"); }

NotifyResult Notifier::Reloading() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  const auto usec = static_cast<uint64_t>(ts.tv_sec) * 1000000u + static_cast<uint64_t>(ts.tv_nsec) / 1000u;
  return Send("RELOADING=1\nMONOTONIC_USEC=" + std::to_string(usec));
}

std::optional<std::chrono::microseconds> Notifier::WatchdogInterval() {
  uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) <= 0 || usec == 0) return std::nullopt;
  return std::chrono::microseconds(static_cast<int64_t>(usec));
}

}  // namespace snake::daemon
