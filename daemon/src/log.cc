#include "snake/daemon/log.h"

#include <unistd.h>

#include <cstdlib>

namespace snake::daemon {
namespace {

const char* LevelName(LogLevel l) {
  switch (l) {
    case LogLevel::kError: return "error: ";
    case LogLevel::kWarning: return "warning: ";
    case LogLevel::kNotice: return "";
    case LogLevel::kInfo: return "";
    case LogLevel::kDebug: return "debug: ";
  }
  return "";
}

// The rate limiter's key: the text without its digits, so "module 3: 96.1 degC" and
// "module 3: 96.4 degC" count as one message.
std::string KeyOf(std::string_view m) {
  std::string k;
  k.reserve(m.size());
  for (const char c : m) {
    if (c < '0' || c > '9') k.push_back(c);
  }
  return k;
}

}  // namespace

Logger::Logger() : Logger(Options{}) {
  const char* js = std::getenv("JOURNAL_STREAM");
  options_.journal = js != nullptr && *js != '\0';
}

Logger::Logger(Options options) : options_(std::move(options)) {
  if (!options_.clock) options_.clock = [] { return std::chrono::steady_clock::now(); };
  if (!options_.sink) {
    options_.sink = [](std::string_view line) {
      // One write() per line, so lines of several threads never interleave.
      const char* p = line.data();
      std::size_t left = line.size();
      while (left > 0) {
        const ssize_t n = ::write(STDERR_FILENO, p, left);
        if (n <= 0) return;
        p += n;
        left -= static_cast<std::size_t>(n);
      }
    };
  }
}

void Logger::Emit(LogLevel level, std::string_view message) {
  std::string line;
  line.reserve(message.size() + 24);
  if (options_.journal) {
    line += '<';
    line += static_cast<char>('0' + static_cast<int>(level));
    line += '>';
    line += LevelName(level);
  } else {
    line += "snaked: ";
    line += LevelName(level);
  }
  for (const char c : message) line += c == '\n' ? ' ' : c;  // one record per line
  line += '\n';
  options_.sink(line);
}

void Logger::ExpireWindows(std::chrono::steady_clock::time_point now) {
  for (auto it = recent_.begin(); it != recent_.end();) {
    Entry& e = it->second;
    if (now - e.window_start < options_.window) {
      ++it;
      continue;
    }
    if (e.suppressed > 0) {
      Emit(e.level, e.example + " (" + std::to_string(e.suppressed) + " similar message" +
                        (e.suppressed == 1 ? "" : "s") + " suppressed)");
    }
    it = recent_.erase(it);
  }
}

void Logger::Log(LogLevel level, std::string_view message) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto now = options_.clock();
  ExpireWindows(now);
  std::string key = KeyOf(message);
  auto [it, fresh] = recent_.try_emplace(std::move(key));
  Entry& e = it->second;
  if (fresh) {
    e.window_start = now;
    e.level = level;
  }
  if (e.printed < options_.burst) {
    ++e.printed;
    Emit(level, message);
    return;
  }
  ++e.suppressed;
  ++suppressed_total_;
  e.example.assign(message);
}

uint64_t Logger::suppressed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return suppressed_total_;
}

}  // namespace snake::daemon
