#include "snake/protocol/framing.h"

#include <algorithm>
#include <cstring>

#include <boost/crc.hpp>

#include "snake/common/bytes.h"

namespace snake::protocol {

const char* FrameErrorName(FrameError e) {
  switch (e) {
    case FrameError::kNone: return "none";
    case FrameError::kOversize: return "frame longer than the maximum payload";
    case FrameError::kBadCobs: return "invalid COBS encoding";
    case FrameError::kTooShort: return "frame shorter than its CRC";
    case FrameError::kBadCrc: return "CRC-32 mismatch";
    case FrameError::kBadLength: return "invalid varint length prefix";
  }
  return "unknown";
}

namespace {

// COBS encoder over any byte source (`byte_at(i)` for i < n), so the serial framer can encode
// payload||crc without first copying them together. `out` must hold CobsMaxEncodedSize(n).
// Canonical form: a full 254-byte group at the very end is not followed by an empty group.
template <typename ByteAt>
size_t CobsEncodeFrom(size_t n, ByteAt byte_at, std::span<uint8_t> out) {
  size_t code_pos = 0;
  size_t w = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; ++i) {
    const uint8_t b = byte_at(i);
    if (b == 0) {
      out[code_pos] = code;
      code_pos = w++;
      code = 1;
      continue;
    }
    out[w++] = b;
    if (++code == 0xff) {
      out[code_pos] = code;
      if (i + 1 == n) return w;
      code_pos = w++;
      code = 1;
    }
  }
  out[code_pos] = code;
  return w;
}

}  // namespace

size_t CobsEncode(std::span<const uint8_t> in, std::span<uint8_t> out) {
  if (out.size() < CobsMaxEncodedSize(in.size())) return 0;
  return CobsEncodeFrom(in.size(), [&](size_t i) { return in[i]; }, out);
}

ptrdiff_t CobsDecode(std::span<const uint8_t> in, std::span<uint8_t> out) {
  size_t r = 0;
  size_t w = 0;
  while (r < in.size()) {
    const uint8_t code = in[r++];
    if (code == 0) return -1;
    const size_t n = code - 1u;
    if (r + n > in.size()) return -1;
    if (w + n > out.size()) return -1;
    for (size_t i = 0; i < n; ++i) {
      if (in[r] == 0) return -1;
      out[w++] = in[r++];
    }
    // A code below 0xff stands for a zero, except after the last group.
    if (code != 0xff && r < in.size()) {
      if (w >= out.size()) return -1;
      out[w++] = 0;
    }
  }
  return static_cast<ptrdiff_t>(w);
}

uint32_t Crc32(std::span<const uint8_t> bytes) {
  boost::crc_32_type crc;
  crc.process_bytes(bytes.data(), bytes.size());
  return crc.checksum();
}

size_t EncodeSerialFrame(std::span<const uint8_t> payload, std::span<uint8_t> out) {
  if (out.size() < SerialFrameMaxSize(payload.size())) return 0;
  uint8_t crc_bytes[4];
  StoreLe32(crc_bytes, Crc32(payload));
  const size_t n = payload.size();
  size_t w = CobsEncodeFrom(
      n + 4, [&](size_t i) { return i < n ? payload[i] : crc_bytes[i - n]; }, out);
  out[w++] = 0x00;
  return w;
}

SerialFrameParser::SerialFrameParser(size_t max_payload)
    : max_payload_(max_payload),
      encoded_(CobsMaxEncodedSize(max_payload + 4)),
      decoded_(max_payload + 4) {}

void SerialFrameParser::Reset() {
  encoded_size_ = 0;
  payload_size_ = 0;
  discarding_ = false;
}

ConsumeResult SerialFrameParser::Consume(const uint8_t* begin, const uint8_t* end) {
  payload_size_ = 0;
  const uint8_t* p = begin;
  while (p != end) {
    const uint8_t b = *p++;
    ++stats_.bytes;
    if (b != 0x00) {
      if (discarding_) {
        ++stats_.discarded_bytes;
        continue;
      }
      if (encoded_size_ == encoded_.size()) {
        // Too long for any valid frame: drop it now and skip to the next delimiter.
        stats_.discarded_bytes += encoded_size_ + 1;
        encoded_size_ = 0;
        discarding_ = true;
        ++stats_.oversize;
        last_error_ = FrameError::kOversize;
        return {FrameResult::kInvalid, p};
      }
      encoded_[encoded_size_++] = b;
      continue;
    }
    // Delimiter.
    if (discarding_) {
      discarding_ = false;
      continue;
    }
    if (encoded_size_ == 0) continue;  // idle delimiters between frames are allowed
    const size_t n = encoded_size_;
    encoded_size_ = 0;
    const ptrdiff_t decoded = CobsDecode({encoded_.data(), n}, decoded_);
    if (decoded < 0) {
      ++stats_.bad_cobs;
      stats_.discarded_bytes += n;
      last_error_ = FrameError::kBadCobs;
      return {FrameResult::kInvalid, p};
    }
    const auto size = static_cast<size_t>(decoded);
    if (size < 4) {
      ++stats_.too_short;
      stats_.discarded_bytes += n;
      last_error_ = FrameError::kTooShort;
      return {FrameResult::kInvalid, p};
    }
    if (size - 4 > max_payload_) {
      ++stats_.oversize;
      stats_.discarded_bytes += n;
      last_error_ = FrameError::kOversize;
      return {FrameResult::kInvalid, p};
    }
    const uint32_t want = LoadLe32(&decoded_[size - 4]);
    if (Crc32({decoded_.data(), size - 4}) != want) {
      ++stats_.bad_crc;
      stats_.discarded_bytes += n;
      last_error_ = FrameError::kBadCrc;
      return {FrameResult::kInvalid, p};
    }
    payload_size_ = size - 4;
    ++stats_.frames;
    last_error_ = FrameError::kNone;
    return {FrameResult::kComplete, p};
  }
  return {FrameResult::kNeedMore, p};
}

size_t EncodeDelimited(std::span<const uint8_t> payload, std::span<uint8_t> out) {
  uint8_t prefix[5];
  size_t n = 0;
  uint64_t v = payload.size();
  if (v > 0xffffffffu) return 0;
  do {
    uint8_t byte = static_cast<uint8_t>(v & 0x7f);
    v >>= 7;
    if (v != 0) byte = static_cast<uint8_t>(byte | 0x80);
    prefix[n++] = byte;
  } while (v != 0);
  if (out.size() < n + payload.size()) return 0;
  std::memcpy(out.data(), prefix, n);
  if (!payload.empty()) std::memcpy(out.data() + n, payload.data(), payload.size());
  return n + payload.size();
}

DelimitedParser::DelimitedParser(size_t max_payload)
    : max_payload_(max_payload), buffer_(max_payload) {}

void DelimitedParser::Reset() {
  state_ = State::kLength;
  length_ = 0;
  length_bytes_ = 0;
  expected_ = 0;
  received_ = 0;
  skip_left_ = 0;
  payload_size_ = 0;
}

ConsumeResult DelimitedParser::Consume(const uint8_t* begin, const uint8_t* end) {
  payload_size_ = 0;
  const uint8_t* p = begin;
  while (p != end) {
    switch (state_) {
      case State::kLength: {
        const uint8_t b = *p++;
        ++stats_.bytes;
        length_ |= static_cast<uint64_t>(b & 0x7f) << (7 * length_bytes_);
        ++length_bytes_;
        if (b & 0x80) {
          if (length_bytes_ == 5) {
            // A 32-bit varint has at most 5 bytes: this is not a length prefix. Resume with the
            // next byte (best effort; over TCP the caller should close the connection).
            stats_.discarded_bytes += 5;
            ++stats_.bad_length;
            last_error_ = FrameError::kBadLength;
            length_ = 0;
            length_bytes_ = 0;
            return {FrameResult::kInvalid, p};
          }
          continue;
        }
        if (length_ > 0xffffffffu) {
          stats_.discarded_bytes += static_cast<uint64_t>(length_bytes_);
          ++stats_.bad_length;
          last_error_ = FrameError::kBadLength;
          length_ = 0;
          length_bytes_ = 0;
          return {FrameResult::kInvalid, p};
        }
        const uint64_t length = length_;
        length_ = 0;
        length_bytes_ = 0;
        if (length > max_payload_) {
          // Well framed but too big: skip exactly its payload, then carry on in step.
          ++stats_.oversize;
          last_error_ = FrameError::kOversize;
          skip_left_ = length;
          state_ = State::kSkip;
          return {FrameResult::kInvalid, p};
        }
        if (length == 0) {
          ++stats_.frames;
          last_error_ = FrameError::kNone;
          return {FrameResult::kComplete, p};
        }
        state_ = State::kPayload;
        expected_ = static_cast<size_t>(length);
        received_ = 0;
        break;
      }
      case State::kPayload: {
        const size_t want = expected_ - received_;
        const size_t n = std::min(want, static_cast<size_t>(end - p));
        std::memcpy(&buffer_[received_], p, n);
        p += n;
        received_ += n;
        stats_.bytes += n;
        if (received_ == expected_) {
          payload_size_ = received_;
          state_ = State::kLength;
          ++stats_.frames;
          last_error_ = FrameError::kNone;
          return {FrameResult::kComplete, p};
        }
        break;
      }
      case State::kSkip: {
        const uint64_t n = std::min<uint64_t>(skip_left_, static_cast<uint64_t>(end - p));
        p += n;
        skip_left_ -= n;
        stats_.bytes += n;
        stats_.discarded_bytes += n;
        if (skip_left_ == 0) state_ = State::kLength;
        break;
      }
    }
  }
  return {FrameResult::kNeedMore, p};
}

}  // namespace snake::protocol
