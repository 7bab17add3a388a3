#pragma once

#include <signal.h>
#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <optional>
#include <string_view>

// The daemon's signals as events on a file descriptor (signalfd(2)): SIGTERM and SIGINT stop
// gracefully, SIGHUP reloads the configuration, SIGUSR1 engages the e-stop (issue 8: "an e-stop verb, from the CLI and SIGUSR1"), SIGUSR2 logs
// a status report. The signals are
// blocked in the constructing thread, so construct the SignalSet in main() BEFORE starting any
// thread: threads inherit the blocked mask, and a thread that did not block them would take
// the default action (terminate) instead. The fd can go into poll/epoll or an Asio
// posix::stream_descriptor; Poll() and Wait() read it directly. Not real-time (a system call
// per read): the supervision thread owns it.
namespace snake::daemon {

enum class SignalAction : uint8_t {
  kStop,    // SIGTERM, SIGINT: graceful shutdown
  kReload,  // SIGHUP: reload the configuration (PlanReload)
  kEStop,   // SIGUSR1: e-stop (the supervisor applies it in its next cycle)
  kReport,  // SIGUSR2: log a status report
};
std::string_view ToString(SignalAction action);

struct SignalEvent {
  int signal = 0;  // SIGTERM, ...
  SignalAction action = SignalAction::kStop;
  pid_t sender_pid = 0;  // who sent it (0 for the kernel)
};

class SignalSet {
 public:
  /// Blocks SIGTERM, SIGINT, SIGHUP, SIGUSR1 and SIGUSR2 in this thread and opens the signalfd.
  /// @throws std::system_error when the mask or the signalfd cannot be set up.
  SignalSet();
  /// Closes the fd and restores this thread's previous signal mask.
  ~SignalSet();
  SignalSet(const SignalSet&) = delete;
  SignalSet& operator=(const SignalSet&) = delete;

  /// The signalfd (non-blocking, close-on-exec): readable when a signal is pending.
  int fd() const { return fd_; }
  /// The next pending signal, without waiting.
  std::optional<SignalEvent> Poll();
  /// The next signal within `timeout` (negative: no limit); nullopt on timeout.
  std::optional<SignalEvent> Wait(std::chrono::milliseconds timeout);

 private:
  int fd_ = -1;
  sigset_t previous_{};
};

}  // namespace snake::daemon
