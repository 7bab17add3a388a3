#pragma once

#include <array>
#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

// The raw CAN frame log in can-utils' candump `-l` format, which canplayer replays:
//
//   (1702900000.123456) can0 123#DEADBEEF
//   (1702900000.123457) can0 1ABCDEF0#0102
//   (1702900000.123458) can0 123#R
//
// One line per classic CAN frame: the receive time as seconds (10 digits, zero-padded) and
// microseconds (6 digits), the interface name, then the frame as can-utils' lib.c prints it:
// a standard ID as 3 upper-case hex digits, an extended ID as 8, '#', and the data bytes as
// upper-case hex pairs without separators; a remote frame is 'R' followed by its DLC as one hex
// digit when it is not 0. CAN FD ("##") and error frames are not written by snaked and are
// rejected by the parser with a reason.
namespace snake::daemon {

/// One classic CAN frame with its receive time.
struct CanLogFrame {
  std::int64_t time_us{};  ///< microseconds since the Unix epoch (or of the log's clock)
  std::uint32_t id{};      ///< 11-bit or 29-bit identifier, without flags
  bool extended{};         ///< 29-bit identifier
  bool rtr{};              ///< remote transmission request (no data; `len` is the DLC)
  std::uint8_t len{};      ///< 0..8
  std::array<std::uint8_t, 8> data{};
  std::uint8_t bus{};      ///< which of the writer's interfaces it was on (several CAN chains)
};

/// Longest line FormatCandumpLine writes, with the newline and a 15-character interface name.
inline constexpr std::size_t kMaxCandumpLine = 80;

/// Writes `frame` as one candump -l line, with '\n', into `buf` (at least kMaxCandumpLine
/// bytes) and returns its length, or 0 when the frame is invalid (id out of range, len > 8)
/// or the interface name is empty, longer than 15 characters or contains white space.
/// Real-time safe: no allocation, no throw.
std::size_t FormatCandumpLine(const CanLogFrame& frame, std::string_view interface, char* buf) noexcept;
/// The same, as a string (ending in '\n'); empty for an invalid frame.
std::string FormatCandumpLine(const CanLogFrame& frame, std::string_view interface);

/// The result of parsing one line.
struct CandumpParse {
  bool ok{};
  CanLogFrame frame;
  std::string interface;
  std::string error;  ///< why the line was rejected, when !ok
};

/// Parses one candump -l line (a trailing '\n' or "\r\n" is allowed).
CandumpParse ParseCandumpLine(std::string_view line);

/// Appends candump -l lines to a file, buffered (stdio). Not thread-safe: one thread writes.
class CandumpLogWriter {
 public:
  /// Opens (appends to, creating) `path`. Throws std::runtime_error naming the path and errno's
  /// text, or std::invalid_argument for a bad interface name.
  CandumpLogWriter(const std::string& path, std::string interface);
  /// The same with one interface per bus: a frame's line names interfaces[frame.bus]. Also
  /// std::invalid_argument for none, or a name given twice (canplayer could not tell them apart).
  CandumpLogWriter(const std::string& path, std::vector<std::string> interfaces);
  ~CandumpLogWriter();
  CandumpLogWriter(const CandumpLogWriter&) = delete;
  CandumpLogWriter& operator=(const CandumpLogWriter&) = delete;

  /// Writes one line; false when the frame is invalid or its bus has no interface (nothing
  /// written) or the write failed.
  bool Write(const CanLogFrame& frame);
  /// Flushes the stdio buffer to the kernel.
  void Flush();

  std::uint64_t lines_written() const { return lines_written_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::vector<std::string> interfaces_;
  std::FILE* file_{};
  std::uint64_t lines_written_{};
};

}  // namespace snake::daemon
