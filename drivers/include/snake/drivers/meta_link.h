#pragma once

// <utility> before Asio: Boost 1.74's Asio needs std::exchange declared (notes/toolchain.md).
#include <utility>

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <boost/asio.hpp>

#include "snake/protocol/framing.h"
#include "snake/protocol/meta_codec.h"

// Links that carry meta-message payloads to and from modules: UDP (every module has its own
// address) and the serial chain (one link, routed by destination_serial). Both are non-blocking
// on send and receive, so the cyclic group I/O can use them inside a deadline.
namespace snake::drivers {

/// How to reach one module over a meta link.
struct MetaAddress {
  uint32_t ipv4 = 0;   // UDP: host order
  uint16_t port = 0;   // UDP
  uint32_t serial = 0; // serial chain: the destination_serial routing field
};

/// One received payload; `payload` is valid until the next Receive().
struct MetaRx {
  std::span<const uint8_t> payload;
  uint32_t source_ipv4 = 0;  // UDP: the sender; the serial chain: 0 (use header.source_serial)
  uint16_t source_port = 0;  // UDP
  int64_t rx_ns = 0;         // CLOCK_MONOTONIC at reception (kernel timestamp where available)
};

struct MetaLinkStats {
  uint64_t sent = 0;
  uint64_t send_errors = 0;
  uint64_t received = 0;
  uint64_t receive_errors = 0;  // framing errors on the serial chain, socket errors on UDP
};

class MetaLink {
 public:
  virtual ~MetaLink() = default;
  /// Non-blocking. False (and counted) when the payload could not be handed to the transport.
  virtual bool Send(const MetaAddress& to, std::span<const uint8_t> payload) = 0;
  /// Non-blocking: the next received payload, false when none is waiting.
  virtual bool Receive(MetaRx* out) = 0;
  /// Blocks until data may be readable or until deadline_ns (CLOCK_MONOTONIC).
  virtual void WaitReadable(int64_t deadline_ns) = 0;
  /// True for the serial chain: requests carry header.destination_serial and replies are told
  /// apart by header.source_serial. False for UDP, where the source address identifies a module.
  virtual bool routed() const = 0;
  /// Stop / e-stop: discards everything queued in both directions (unsent bytes in the tty
  /// queue, replies waiting in the socket), so nothing stale is sent or mistaken for new.
  virtual void FlushQueues() = 0;
  virtual MetaLinkStats stats() const = 0;
  virtual std::string name() const = 0;
};

/// UDP: one socket for a whole chain.
class UdpLink final : public MetaLink {
 public:
  struct Options {
    std::string local_address = "0.0.0.0";
    uint16_t local_port = 0;                      // 0: any
    std::string multicast_interface = "127.0.0.1";  // outgoing interface for discovery
    int receive_buffer_bytes = 1 << 20;
  };
  /// @throws std::runtime_error naming the local address that cannot be bound.
  explicit UdpLink(const Options& options);
  ~UdpLink() override;

  bool Send(const MetaAddress& to, std::span<const uint8_t> payload) override;
  bool Receive(MetaRx* out) override;
  void WaitReadable(int64_t deadline_ns) override;
  bool routed() const override { return false; }
  void FlushQueues() override;
  MetaLinkStats stats() const override { return stats_; }
  std::string name() const override;
  /// Sends to a multicast group or broadcast address (discovery).
  bool SendTo(const std::string& address, uint16_t port, std::span<const uint8_t> payload);

 private:
  boost::asio::io_context io_;
  boost::asio::ip::udp::socket socket_;
  Options options_;
  std::array<uint8_t, 2048> buffer_{};
  MetaLinkStats stats_;
};

/// The serial chain: a tty or pty (Asio serial_port at a configured baud), COBS + CRC-32 frames.
class SerialLink final : public MetaLink {
 public:
  struct Options {
    std::string device;         // e.g. /dev/ttyUSB0 or the emulator's pty link
    unsigned baud = 1000000;
  };
  /// @throws std::runtime_error naming the device and the reason.
  explicit SerialLink(const Options& options);
  ~SerialLink() override;

  bool Send(const MetaAddress& to, std::span<const uint8_t> payload) override;
  bool Receive(MetaRx* out) override;
  void WaitReadable(int64_t deadline_ns) override;
  bool routed() const override { return true; }
  void FlushQueues() override;
  MetaLinkStats stats() const override { return stats_; }
  std::string name() const override { return "serial:" + options_.device; }
  const protocol::FramerStats& framer_stats() const { return parser_.stats(); }

 private:
  boost::asio::io_context io_;
  boost::asio::serial_port port_;
  Options options_;
  protocol::SerialFrameParser parser_;
  std::array<uint8_t, 4096> rx_{};
  size_t rx_size_ = 0;
  size_t rx_pos_ = 0;
  std::vector<uint8_t> payload_;
  std::vector<uint8_t> tx_;
  MetaLinkStats stats_;
};

}  // namespace snake::drivers
