#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <string_view>

// snaked's log to stderr, in the form journald reads (sd-daemon(3)): under systemd
// ($JOURNAL_STREAM set) every line starts with its syslog priority "<3>" ... "<7>", which the
// journal stores as the PRIORITY field; in a terminal it reads "snaked: warning: ...". Repeated
// messages are rate limited: a message whose text, with its digits taken out, was already
// printed `burst` times within `window` is counted instead, and the count is printed once the
// window ends ("... (12 similar messages suppressed)"). Not for the control thread (it
// formats and locks): the control thread's events reach the log through the supervisor's ring.
namespace snake::daemon {

enum class LogLevel : uint8_t { kError = 3, kWarning = 4, kNotice = 5, kInfo = 6, kDebug = 7 };

class Logger {
 public:
  struct Options {
    int burst = 5;
    std::chrono::milliseconds window{10'000};
    /// Prefix lines with "<N>" (journald). Default: when $JOURNAL_STREAM is set.
    bool journal = false;
    /// Where lines go (default: stderr, written whole with one write()).
    std::function<void(std::string_view line)> sink;
    std::function<std::chrono::steady_clock::time_point()> clock;
  };
  Logger();  // Options from the environment
  explicit Logger(Options options);

  void Log(LogLevel level, std::string_view message);
  void Error(std::string_view m) { Log(LogLevel::kError, m); }
  void Warning(std::string_view m) { Log(LogLevel::kWarning, m); }
  void Notice(std::string_view m) { Log(LogLevel::kNotice, m); }
  void Info(std::string_view m) { Log(LogLevel::kInfo, m); }
  uint64_t suppressed() const;

 private:
  struct Entry {
    std::chrono::steady_clock::time_point window_start;
    int printed = 0;
    uint64_t suppressed = 0;
    LogLevel level = LogLevel::kInfo;
    std::string example;
  };
  void Emit(LogLevel level, std::string_view message);
  void ExpireWindows(std::chrono::steady_clock::time_point now);

  Options options_;
  mutable std::mutex mutex_;
  std::map<std::string, Entry> recent_;
  uint64_t suppressed_total_ = 0;
};

}  // namespace snake::daemon
