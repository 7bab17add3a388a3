#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include <poll.h>

#include "snake/drivers/meta_link.h"
#include "snake/drivers/time_source.h"
#include "snake/protocol/framing.h"
#include "snake/protocol/meta_codec.h"

// A meta link over TCP: one connection per module address, each carrying length-delimited
// meta-messages (protocol/framing.h), so discovery (drivers::Discover) and the cyclic group
// (drivers::MetaGroup) run over TCP exactly as over UDP. For networks that drop or reorder
// datagrams (a tether through a switch that rate-limits UDP), or modules that serve only TCP.
//
// Non-blocking throughout, so the control cycle can use it inside a deadline:
//  * A connection is opened (non-blocking connect) by the first Send to its address; that is
//    the only time the link allocates (setup: discovery sends to every configured address).
//  * A lost or refused connection is reopened by a later Send, at most once per
//    reconnect_period_s; a connect that has not completed within connect_timeout_s fails.
//  * While a connection is not yet up, it keeps only the newest frame for it: a stale command
//    is never delivered late after a reconnect (the module's command lifetime covers the gap).
//  * Bytes the kernel does not take at once wait in a per-connection buffer of fixed size and
//    leave with the next Send, Receive or WaitReadable; a frame that does not fit is refused
//    and counted (send_errors).
//  * A frame over max_message_bytes is skipped and counted (receive_errors); a stream whose
//    framing breaks (a length prefix that is no varint) is closed: nothing that follows on it
//    can be trusted.
// Replies are reported with the address the link connected to (source_ipv4/port), which is the
// module's address in the registry; rx_ns is the time of the read (a TCP stream has no
// per-message kernel stamp).
namespace snake::drivers {

struct TcpLinkStats {
  uint64_t connects_started = 0;
  uint64_t connected = 0;        // connects that completed
  uint64_t connect_failures = 0; // refused, unreachable or timed out
  uint64_t disconnects = 0;      // established connections that closed or failed
  uint64_t framing_errors = 0;   // streams closed for a length prefix that is no varint
  uint64_t out_of_descriptors = 0;  // connects not even started: the process's fd limit (EMFILE)
};

class TcpLink final : public MetaLink {
 public:
  struct Options {
    double connect_timeout_s = 1.0;
    double reconnect_period_s = 0.2;
    /// Discovery may probe an address range of up to 4096 addresses (drivers::AddressRange).
    size_t max_connections = 4096;
    size_t max_message_bytes = protocol::kMaxMetaBytes;
    size_t tx_buffer_bytes = 8 * 1024;  // per connection
    size_t rx_buffer_bytes = 4 * 1024;  // per connection
  };
  /// @throws std::invalid_argument for a zero or non-finite option.
  explicit TcpLink(const Options& options, TimeSource& time = MonotonicClock::Instance());
  TcpLink() : TcpLink(Options{}) {}
  ~TcpLink() override;
  TcpLink(const TcpLink&) = delete;
  TcpLink& operator=(const TcpLink&) = delete;

  bool Send(const MetaAddress& to, std::span<const uint8_t> payload) override;
  bool Receive(MetaRx* out) override;
  void WaitReadable(int64_t deadline_ns) override;
  bool routed() const override { return false; }
  /// Drops the frames not yet handed to the kernel (but finishes one already half written, so
  /// the stream stays framed) and the replies waiting to be read.
  void FlushQueues() override;
  MetaLinkStats stats() const override { return stats_; }
  std::string name() const override { return "tcp"; }

  const TcpLinkStats& tcp_stats() const { return tcp_stats_; }
  /// Connections known (every address sent to) and established.
  size_t connections() const { return conns_.size(); }
  size_t established() const;
  /// Whether the connection to `to` is established (false for an address never sent to).
  bool IsConnected(const MetaAddress& to) const;
  /// Setup, after discovery: closes and forgets every connection but those to `keep` (the
  /// numbered modules), so addresses that did not answer are not retried and hold no socket.
  void CloseExcept(std::span<const MetaAddress> keep);

 private:
  enum class State : uint8_t { kIdle, kConnecting, kConnected };
  struct Connection {
    Connection(const MetaAddress& a, const Options& o);
    MetaAddress peer;
    int fd = -1;
    State state = State::kIdle;
    int64_t retry_at_ns = 0;
    int64_t connect_started_ns = 0;
    std::vector<uint8_t> tx;
    size_t tx_size = 0;      // bytes queued
    size_t tx_done = 0;      // of them, handed to the kernel
    size_t tx_boundary = 0;  // start of the first frame not wholly handed over
    std::vector<uint8_t> rx;
    size_t rx_size = 0;
    size_t rx_pos = 0;
    protocol::DelimitedParser parser;
  };

  Connection* Find(const MetaAddress& a);
  const Connection* Find(const MetaAddress& a) const;
  void StartConnect(Connection& c, int64_t now_ns);
  void FinishConnect(Connection& c, int64_t now_ns);
  void Fail(Connection& c, int64_t now_ns, bool was_connected);
  void FlushTx(Connection& c, int64_t now_ns);
  /// Connect timeouts, then one ppoll over every open socket; handles what it reports.
  void Pump(int64_t deadline_ns);

  Options options_;
  TimeSource& time_;
  std::vector<std::unique_ptr<Connection>> conns_;
  std::unordered_map<uint64_t, size_t> index_;  // ip << 16 | port -> conns_
  std::vector<pollfd> pollfds_;                 // capacity max_connections
  std::vector<size_t> poll_conn_;
  size_t next_rx_ = 0;  // round robin over connections in Receive
  MetaLinkStats stats_;
  TcpLinkStats tcp_stats_;
};

}  // namespace snake::drivers
