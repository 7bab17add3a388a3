#include "snake/daemon/candump_log.h"

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace snake::daemon {
namespace {

constexpr char kHexUpper[] = "0123456789ABCDEF";
constexpr std::uint32_t kSffMax = 0x7FF;
constexpr std::uint32_t kEffMax = 0x1FFFFFFF;
constexpr std::uint32_t kCanErrFlag = 0x20000000;
constexpr std::size_t kMaxInterface = 15;  // IFNAMSIZ - 1

bool ValidInterface(std::string_view name) {
  if (name.empty() || name.size() > kMaxInterface) return false;
  for (char c : name)
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '(' || c == ')') return false;
  return true;
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

void PutHex(std::uint32_t value, int digits, char* out) {
  for (int i = digits - 1; i >= 0; --i) {
    out[i] = kHexUpper[value & 0xFu];
    value >>= 4;
  }
}

CandumpParse Fail(std::string why) {
  CandumpParse r;
  r.error = std::move(why);
  return r;
}

}  // namespace

std::size_t FormatCandumpLine(const CanLogFrame& frame, std::string_view interface, char* buf) noexcept {
  if (!ValidInterface(interface) || frame.len > 8 || frame.time_us < 0) return 0;
  if (frame.id > (frame.extended ? kEffMax : kSffMax)) return 0;
  const long long sec = frame.time_us / 1000000;
  const long long usec = frame.time_us % 1000000;
  const int n = std::snprintf(buf, kMaxCandumpLine, "(%010lld.%06lld) ", sec, usec);
  if (n <= 0) return 0;
  std::size_t pos = static_cast<std::size_t>(n);
  // Worst case from here: 15 + 1 + 8 + 1 + 16 + 1 = 42 bytes; the stamp is at most 29 bytes.
  std::memcpy(buf + pos, interface.data(), interface.size());
  pos += interface.size();
  buf[pos++] = ' ';
  const int id_digits = frame.extended ? 8 : 3;
  PutHex(frame.id, id_digits, buf + pos);
  pos += static_cast<std::size_t>(id_digits);
  buf[pos++] = '#';
  if (frame.rtr) {
    buf[pos++] = 'R';
    if (frame.len != 0) buf[pos++] = kHexUpper[frame.len];
  } else {
    for (std::size_t i = 0; i < frame.len; ++i) {
      buf[pos++] = kHexUpper[frame.data[i] >> 4];
      buf[pos++] = kHexUpper[frame.data[i] & 0xFu];
    }
  }
  buf[pos++] = '\n';
  buf[pos] = '\0';
  return pos;
}

std::string FormatCandumpLine(const CanLogFrame& frame, std::string_view interface) {
  char buf[kMaxCandumpLine];
  const std::size_t n = FormatCandumpLine(frame, interface, buf);
  return std::string(buf, n);
}

CandumpParse ParseCandumpLine(std::string_view line) {
  if (!line.empty() && line.back() == '\n') line.remove_suffix(1);
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  std::size_t i = 0;
  if (line.empty() || line[0] != '(') return Fail("expected '(' and a timestamp at the start");
  ++i;
  long long sec = 0;
  std::size_t sec_digits = 0;
  while (i < line.size() && line[i] >= '0' && line[i] <= '9') {
    if (++sec_digits > 12) return Fail("timestamp seconds have more than 12 digits");
    sec = sec * 10 + (line[i] - '0');
    ++i;
  }
  if (sec_digits == 0) return Fail("timestamp has no seconds");
  if (i >= line.size() || line[i] != '.') return Fail("expected '.' between the timestamp's seconds and microseconds");
  ++i;
  long long usec = 0;
  std::size_t usec_digits = 0;
  while (i < line.size() && line[i] >= '0' && line[i] <= '9') {
    // Counted before the multiply: a long run of digits must not overflow (found by fuzzing).
    if (++usec_digits > 6) return Fail("timestamp microseconds must have 6 digits");
    usec = usec * 10 + (line[i] - '0');
    ++i;
  }
  if (usec_digits != 6) return Fail("timestamp microseconds must have 6 digits");
  if (i >= line.size() || line[i] != ')') return Fail("expected ')' after the timestamp");
  ++i;
  if (i >= line.size() || line[i] != ' ') return Fail("expected a space after the timestamp");
  while (i < line.size() && line[i] == ' ') ++i;
  const std::size_t if_start = i;
  while (i < line.size() && line[i] != ' ') ++i;
  const std::string_view interface = line.substr(if_start, i - if_start);
  if (interface.empty()) return Fail("missing interface name");
  if (!ValidInterface(interface)) return Fail("bad interface name '" + std::string(interface) + "'");
  if (i >= line.size()) return Fail("missing frame after the interface name");
  while (i < line.size() && line[i] == ' ') ++i;
  const std::string_view frame_text = line.substr(i);
  const std::size_t hash = frame_text.find('#');
  if (hash == std::string_view::npos) return Fail("frame '" + std::string(frame_text) + "' has no '#'");
  const std::string_view id_text = frame_text.substr(0, hash);
  if (id_text.size() != 3 && id_text.size() != 8)
    return Fail("CAN ID '" + std::string(id_text) + "' must have 3 (standard) or 8 (extended) hex digits");
  std::uint32_t id = 0;
  for (char c : id_text) {
    const int v = HexValue(c);
    if (v < 0) return Fail("CAN ID '" + std::string(id_text) + "' is not hexadecimal");
    id = (id << 4) | static_cast<std::uint32_t>(v);
  }
  CandumpParse r;
  r.frame.time_us = sec * 1000000 + usec;
  r.frame.extended = id_text.size() == 8;
  if (r.frame.extended) {
    if (id & kCanErrFlag) return Fail("error frames are not supported");
    if (id > kEffMax) return Fail("extended CAN ID '" + std::string(id_text) + "' exceeds 1FFFFFFF");
  } else if (id > kSffMax) {
    return Fail("standard CAN ID '" + std::string(id_text) + "' exceeds 7FF");
  }
  r.frame.id = id;
  std::string_view payload = frame_text.substr(hash + 1);
  if (!payload.empty() && payload[0] == '#') return Fail("CAN FD frames are not supported");
  if (!payload.empty() && (payload[0] == 'R' || payload[0] == 'r')) {
    r.frame.rtr = true;
    if (payload.size() > 2) return Fail("remote frame '" + std::string(payload) + "' has trailing characters");
    if (payload.size() == 2) {
      const int v = HexValue(payload[1]);
      if (v < 0 || v > 8) return Fail("remote frame DLC '" + std::string(1, payload[1]) + "' is not 0..8");
      r.frame.len = static_cast<std::uint8_t>(v);
    }
  } else {
    std::size_t n = 0;
    std::size_t k = 0;
    while (k < payload.size()) {
      if (payload[k] == '.') {  // can-utils accepts '.' between bytes
        ++k;
        continue;
      }
      if (k + 1 >= payload.size()) return Fail("data '" + std::string(payload) + "' has an odd number of hex digits");
      const int hi = HexValue(payload[k]);
      const int lo = HexValue(payload[k + 1]);
      if (hi < 0 || lo < 0) return Fail("data '" + std::string(payload) + "' is not hexadecimal");
      if (n == 8) return Fail("data '" + std::string(payload) + "' is longer than 8 bytes");
      r.frame.data[n++] = static_cast<std::uint8_t>((hi << 4) | lo);
      k += 2;
    }
    r.frame.len = static_cast<std::uint8_t>(n);
  }
  r.interface = std::string(interface);
  r.ok = true;
  return r;
}

CandumpLogWriter::CandumpLogWriter(const std::string& path, std::string interface)
    : CandumpLogWriter(path, std::vector<std::string>{std::move(interface)}) {}

CandumpLogWriter::CandumpLogWriter(const std::string& path, std::vector<std::string> interfaces)
    : path_(path), interfaces_(std::move(interfaces)) {
  if (interfaces_.empty()) throw std::invalid_argument("candump log: no interface");
  for (std::size_t i = 0; i < interfaces_.size(); ++i) {
    const std::string& name = interfaces_[i];
    if (!ValidInterface(name)) throw std::invalid_argument("candump log: bad interface name '" + name + "'");
    for (std::size_t j = 0; j < i; ++j) {
      if (interfaces_[j] == name) throw std::invalid_argument("candump log: interface '" + name + "' is given twice");
    }
  }
  file_ = std::fopen(path_.c_str(), "a");
  if (file_ == nullptr) throw std::runtime_error("candump log: cannot open '" + path_ + "': " + std::strerror(errno));
}

CandumpLogWriter::~CandumpLogWriter() {
  if (file_ != nullptr) std::fclose(file_);
}

bool CandumpLogWriter::Write(const CanLogFrame& frame) {
  char buf[kMaxCandumpLine];
  if (frame.bus >= interfaces_.size()) return false;
  const std::size_t n = FormatCandumpLine(frame, interfaces_[frame.bus], buf);
  if (n == 0) return false;
  if (std::fwrite(buf, 1, n, file_) != n) return false;
  ++lines_written_;
  return true;
}

void CandumpLogWriter::Flush() { std::fflush(file_); }

}  // namespace snake::daemon
