#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

// snaked's side of systemd's notification protocol (sd_notify(3)), over libsystemd. The unit
// is Type=notify with NotifyAccess=main and WatchdogSec= (systemd/snaked.service):
//   Ready()      READY=1 once discovery is done and the loops run (and again after a reload);
//   Status()     STATUS=<one line> for `systemctl status`;
//   Watchdog()   WATCHDOG=1, only while the control and I/O loops are healthy: the caller
//                decides, a stalled loop simply stops the pings and systemd restarts us;
//   Reloading()  RELOADING=1 with MONOTONIC_USEC (SIGHUP), followed by Ready() when done;
//   Stopping()   STOPPING=1 at the start of a graceful shutdown (SIGTERM).
// Without $NOTIFY_SOCKET (not started by systemd) every call is a no-op that says so.
// Not real-time: sd_notify makes a socket and a system call per message; call it from the
// supervision thread, never from the control loop.
namespace snake::daemon {

enum class NotifyResult : uint8_t {
  kSent,         // the message went to $NOTIFY_SOCKET
  kNoSystemd,    // $NOTIFY_SOCKET is unset: nothing sent (not an error)
  kFailed,       // sd_notify failed (error() says why)
};

class Notifier {
 public:
  Notifier() = default;

  /// True when $NOTIFY_SOCKET is set (read at each call, so tests can set it later).
  bool enabled() const;

  NotifyResult Ready();
  /// STATUS=<text>; newlines become spaces (a newline would start another assignment).
  NotifyResult Status(std::string_view text);
  NotifyResult Watchdog();
  NotifyResult Stopping();
  /// RELOADING=1 and MONOTONIC_USEC=<CLOCK_MONOTONIC in us>, as Type=notify-reload expects
  /// (systemd >= 253; 252 takes RELOADING=1 and ignores the timestamp).
  NotifyResult Reloading();
  /// Any assignment block (lines "KEY=value"), as given.
  NotifyResult Send(const std::string& assignments);

  /// The watchdog period systemd expects pings within ($WATCHDOG_USEC, for this process per
  /// $WATCHDOG_PID), via sd_watchdog_enabled; nullopt when the watchdog is off. Ping at
  /// half of it.
  static std::optional<std::chrono::microseconds> WatchdogInterval();

  /// The last failure's text ("sd_notify: <strerror>"), empty when none.
  const std::string& error() const { return error_; }
  /// Messages sent so far (for the status line and tests).
  uint64_t sent() const { return sent_; }

 private:
  std::string error_;
  uint64_t sent_ = 0;
};

}  // namespace snake::daemon
