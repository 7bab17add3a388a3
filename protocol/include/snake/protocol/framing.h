#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

// Stream framings for the meta-message (protocol/README.md):
//   serial  COBS(payload || CRC-32(payload), little-endian) followed by one 0x00 delimiter;
//   TCP     varint length prefix then the payload (protobuf's "delimited" format);
//   UDP     one payload per datagram (no framing; see meta_codec.h for the size limit).
//
// The parsers are push parsers (after asio's request_parser): feed bytes in any chunking and
// they report a complete frame, need-more, or an invalid frame. Buffers are allocated once, in
// the constructor, and never grow; an oversize frame is dropped, counted, and the parser
// resynchronises on the next frame boundary.
namespace snake::protocol {

enum class FrameResult : uint8_t {
  kNeedMore,  // all input consumed, no frame complete yet
  kComplete,  // payload() holds one frame until the next Consume()
  kInvalid,   // a frame was dropped; last_error() says why; parsing goes on with the rest
};

enum class FrameError : uint8_t {
  kNone,
  kOversize,    // longer than the configured maximum payload
  kBadCobs,     // the COBS code bytes do not describe the frame
  kTooShort,    // shorter than its CRC
  kBadCrc,      // CRC-32 mismatch
  kBadLength,   // varint length prefix longer than 5 bytes or above 2^32 - 1
};
const char* FrameErrorName(FrameError e);

struct FramerStats {
  uint64_t frames = 0;          // complete frames delivered
  uint64_t bytes = 0;           // bytes consumed
  uint64_t oversize = 0;
  uint64_t bad_cobs = 0;
  uint64_t too_short = 0;
  uint64_t bad_crc = 0;
  uint64_t bad_length = 0;
  uint64_t discarded_bytes = 0;  // bytes dropped while resynchronising
  uint64_t errors() const { return oversize + bad_cobs + too_short + bad_crc + bad_length; }
};

/// Where Consume() stopped: the result, and the first byte it did not consume.
using ConsumeResult = std::pair<FrameResult, const uint8_t*>;

// ---- COBS (Cheshire & Baker 1999), pure functions ----

/// Worst-case encoded size of `n` bytes (without the 0x00 delimiter).
constexpr size_t CobsMaxEncodedSize(size_t n) { return n + n / 254 + 1; }
/// Encodes `in` into `out`; returns the encoded size, or 0 if `out` is smaller than
/// CobsMaxEncodedSize(in.size()).
size_t CobsEncode(std::span<const uint8_t> in, std::span<uint8_t> out);
/// Decodes one frame (no delimiter inside); returns the decoded size, or -1 if `in` is not a
/// valid COBS encoding (a zero byte, or a code byte pointing past the end) or `out` is too small.
ptrdiff_t CobsDecode(std::span<const uint8_t> in, std::span<uint8_t> out);

/// IEEE 802.3 CRC-32 (as zlib's crc32), through boost::crc_32_type.
uint32_t Crc32(std::span<const uint8_t> bytes);

// ---- Serial framing ----

inline constexpr size_t kDefaultMaxSerialPayload = 1024;

/// Bytes EncodeSerialFrame needs for a payload of `n` bytes, delimiter included.
constexpr size_t SerialFrameMaxSize(size_t n) { return CobsMaxEncodedSize(n + 4) + 1; }

/// Writes COBS(payload || crc32) and the 0x00 delimiter into `out`. Returns the frame size, or
/// 0 if `out` is too small. Pure; no allocation.
size_t EncodeSerialFrame(std::span<const uint8_t> payload, std::span<uint8_t> out);

class SerialFrameParser {
 public:
  explicit SerialFrameParser(size_t max_payload = kDefaultMaxSerialPayload);

  /// Consumes bytes up to and including the end of the next complete or invalid frame.
  ConsumeResult Consume(const uint8_t* begin, const uint8_t* end);
  std::span<const uint8_t> payload() const { return {decoded_.data(), payload_size_}; }
  FrameError last_error() const { return last_error_; }
  const FramerStats& stats() const { return stats_; }
  size_t max_payload() const { return max_payload_; }
  /// Drops a partial frame (after a transport reconnect).
  void Reset();

 private:
  size_t max_payload_;
  std::vector<uint8_t> encoded_;  // capacity fixed at construction
  std::vector<uint8_t> decoded_;
  size_t encoded_size_ = 0;
  size_t payload_size_ = 0;
  bool discarding_ = false;  // an oversize frame is being skipped up to its delimiter
  FrameError last_error_ = FrameError::kNone;
  FramerStats stats_;
};

// ---- TCP delimited framing ----

inline constexpr size_t kDefaultMaxTcpPayload = 64 * 1024;

/// Bytes EncodeDelimited needs for a payload of `n` bytes.
constexpr size_t DelimitedMaxSize(size_t n) { return n + 5; }

/// Writes varint(size) then the payload. Returns the size written, or 0 if `out` is too small.
size_t EncodeDelimited(std::span<const uint8_t> payload, std::span<uint8_t> out);

class DelimitedParser {
 public:
  explicit DelimitedParser(size_t max_payload = kDefaultMaxTcpPayload);

  ConsumeResult Consume(const uint8_t* begin, const uint8_t* end);
  std::span<const uint8_t> payload() const { return {buffer_.data(), payload_size_}; }
  FrameError last_error() const { return last_error_; }
  const FramerStats& stats() const { return stats_; }
  void Reset();

 private:
  enum class State : uint8_t { kLength, kPayload, kSkip };
  size_t max_payload_;
  std::vector<uint8_t> buffer_;
  State state_ = State::kLength;
  uint64_t length_ = 0;
  int length_bytes_ = 0;
  size_t expected_ = 0;  // payload size announced by the current prefix
  size_t received_ = 0;
  uint64_t skip_left_ = 0;
  size_t payload_size_ = 0;
  FrameError last_error_ = FrameError::kNone;
  FramerStats stats_;
};

}  // namespace snake::protocol
