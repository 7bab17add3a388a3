#include "snake/daemon/signal_set.h"

#include <poll.h>
#include <sys/signalfd.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <system_error>

namespace snake::daemon {

std::string_view ToString(SignalAction action) {
  switch (action) {
    case SignalAction::kStop: return "stop";
    case SignalAction::kReload: return "reload";
    case SignalAction::kEStop: return "estop";
    case SignalAction::kReport: return "report";
  }
  return "unknown";
}

SignalSet::SignalSet() {
  sigset_t mask;
  sigemptyset(&mask);
  for (const int s : {SIGTERM, SIGINT, SIGHUP, SIGUSR1, SIGUSR2}) sigaddset(&mask, s);
  if (const int e = pthread_sigmask(SIG_BLOCK, &mask, &previous_); e != 0) {
    throw std::system_error(e, std::generic_category(), "SignalSet: pthread_sigmask");
  }
  fd_ = signalfd(-1, &mask, SFD_NONBLOCK | SFD_CLOEXEC);
  if (fd_ < 0) {
    const int e = errno;
    pthread_sigmask(SIG_SETMASK, &previous_, nullptr);
    throw std::system_error(e, std::generic_category(), "SignalSet: signalfd");
  }
}

SignalSet::~SignalSet() {
  if (fd_ >= 0) close(fd_);
  pthread_sigmask(SIG_SETMASK, &previous_, nullptr);
}

std::optional<SignalEvent> SignalSet::Poll() {
  signalfd_siginfo info{};
  for (;;) {
    const ssize_t n = read(fd_, &info, sizeof(info));
    if (n == static_cast<ssize_t>(sizeof(info))) break;
    if (n < 0 && errno == EINTR) continue;
    return std::nullopt;  // EAGAIN: nothing pending
  }
  SignalEvent e;
  e.signal = static_cast<int>(info.ssi_signo);
  e.sender_pid = static_cast<pid_t>(info.ssi_pid);
  switch (e.signal) {
    case SIGHUP: e.action = SignalAction::kReload; break;
    case SIGUSR1: e.action = SignalAction::kEStop; break;
    case SIGUSR2: e.action = SignalAction::kReport; break;
    default: e.action = SignalAction::kStop; break;
  }
  return e;
}

std::optional<SignalEvent> SignalSet::Wait(std::chrono::milliseconds timeout) {
  if (auto e = Poll()) return e;
  pollfd p{fd_, POLLIN, 0};
  const int ms = timeout.count() < 0 ? -1 : static_cast<int>(std::min<int64_t>(timeout.count(), 1 << 30));
  int r = 0;
  do {
    r = poll(&p, 1, ms);
  } while (r < 0 && errno == EINTR);
  if (r <= 0) return std::nullopt;
  return Poll();
}

}  // namespace snake::daemon
