#pragma once

// <utility> before Asio: Boost 1.74's Asio needs std::exchange declared (notes/toolchain.md).
#include <utility>

#include <array>
#include <atomic>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <boost/asio.hpp>

#include "snake/drivers/can_bus.h"
#include "snake/protocol/framing.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/link_impairment.h"
#include "snake/vcan_sim/sim_can_bus.h"

// The transports the emulator serves, each a real socket a client reaches with the protocol
// codecs alone. They run on one Asio I/O thread; modules answer there at once (from their last
// published snapshot) and apply commands at their next tick, as real modules do.
//
//  * UdpServer  - every module on its own address (127.0.0.N by default) and port, one
//                 meta-message per datagram; discovery by multicast/broadcast where the network
//                 allows (an info request sent to the discovery group is answered by every
//                 module from its own address).
//  * TcpServer  - every module accepts TCP connections on its address, delimited framing.
//  * PtyBridge  - a pseudo-terminal whose slave end is the chain's serial port (the tail's free
//                 port), COBS/CRC framing; its path is published as a symlink.
//  * CanHub     - a Unix SOCK_SEQPACKET socket carrying Linux struct can_frame bytes (16 bytes
//                 per packet); each client is an endpoint of the emulator's SimCanBus, so the
//                 daemon and emulator can run as separate processes without kernel vcan.
//  * UnixCanClient - the client side of CanHub, a drivers::CanBus.
namespace snake::vcan_sim {

namespace asio = boost::asio;

/// The emulator's clock as transports see it (simulated time, safe from any thread).
using SimClock = std::function<double()>;

struct UdpOptions {
  uint16_t port = 7100;
  /// Discovery: an info request to this group (or a broadcast to this port) reaches every module.
  std::string multicast_group = "239.255.83.78";
  uint16_t discovery_port = 7101;
  std::string multicast_interface = "127.0.0.1";
  LinkImpairment to_module;  // host -> module
  LinkImpairment to_host;    // module -> host
  uint64_t seed = 1;
};

struct TransportStats {
  uint64_t received = 0;
  uint64_t sent = 0;
  uint64_t lost = 0;      // dropped by a link impairment
  uint64_t errors = 0;    // socket errors
};

class UdpServer {
 public:
  /// @throws std::runtime_error naming the address that cannot be bound.
  UdpServer(asio::io_context& io, Chain* chain, SimClock clock, const UdpOptions& options);
  ~UdpServer();
  /// The discovery status: empty when multicast works, otherwise why not.
  const std::string& discovery_warning() const { return discovery_warning_; }
  TransportStats stats() const;
  uint16_t port() const { return options_.port; }
  /// Changes the link faults from now on (any thread; applied on the I/O thread).
  void SetImpairment(const LinkImpairment& to_module, const LinkImpairment& to_host);

 private:
  struct Socket;
  void Receive(size_t module);
  void ReceiveDiscovery();
  void Deliver(size_t module, std::vector<uint8_t> payload, asio::ip::udp::endpoint from);
  void SendLater(size_t module, std::vector<uint8_t> payload, asio::ip::udp::endpoint to);

  asio::io_context& io_;
  Chain* chain_;
  SimClock clock_;
  UdpOptions options_;
  std::vector<std::unique_ptr<Socket>> sockets_;
  std::unique_ptr<asio::ip::udp::socket> discovery_;
  asio::ip::udp::endpoint discovery_from_;
  std::vector<uint8_t> discovery_buffer_;
  std::string discovery_warning_;
  ImpairedLink up_, down_;
  mutable std::mutex stats_mu_;
  TransportStats stats_;
};

struct TcpOptions {
  uint16_t port = 7102;
  size_t max_message_bytes = protocol::kDefaultMaxTcpPayload;
};

class TcpServer {
 public:
  /// @throws std::runtime_error naming the address that cannot be bound.
  TcpServer(asio::io_context& io, Chain* chain, SimClock clock, const TcpOptions& options);
  ~TcpServer();
  TransportStats stats() const;

 private:
  class Session;
  void Accept(size_t module);

  asio::io_context& io_;
  Chain* chain_;
  SimClock clock_;
  TcpOptions options_;
  std::vector<std::unique_ptr<asio::ip::tcp::acceptor>> acceptors_;
  mutable std::mutex stats_mu_;
  TransportStats stats_;
};

struct PtyOptions {
  /// Where to publish the slave device (a symlink); empty: no link, see slave_path().
  std::string link_path;
};

/// Bridges a pseudo-terminal to the chain's serial host port. Bytes from the pty are queued
/// for the simulation thread (Drain()); bytes from the chain are written to the pty.
class PtyBridge {
 public:
  /// @throws std::runtime_error when no pty can be opened or the link cannot be created.
  PtyBridge(asio::io_context& io, const PtyOptions& options);
  ~PtyBridge();
  const std::string& slave_path() const { return slave_path_; }
  /// Simulation thread: moves the bytes the host wrote into `chain`.
  void Drain(Chain* chain);
  /// Simulation thread (from the chain's host callback): bytes for the host.
  void Write(std::span<const uint8_t> bytes);
  TransportStats stats() const;

 private:
  void Read();

  asio::io_context& io_;
  PtyOptions options_;
  int master_fd_ = -1;
  int slave_hold_fd_ = -1;  // keeps the slave open, so the master never sees EIO
  std::string slave_path_;
  std::unique_ptr<asio::posix::stream_descriptor> master_;
  std::array<uint8_t, 4096> buffer_{};
  mutable std::mutex mu_;
  std::vector<uint8_t> inbox_;
  TransportStats stats_;
};

/// A hub client's request to drop what its bus endpoint still has queued for transmission
/// (UnixCanClient::FlushTx). 8 bytes, so it cannot be mistaken for a 16-byte frame.
inline constexpr std::array<uint8_t, 8> kCanHubFlushTxRequest = {'F', 'L', 'U', 'S', 'H', 'T', 'X', 0};

struct CanHubOptions {
  std::string socket_path = "snake-sim-can.sock";
};

class CanHub {
 public:
  /// @throws std::runtime_error naming the path that cannot be bound.
  CanHub(asio::io_context& io, SimCanBus* bus, const CanHubOptions& options);
  ~CanHub();
  /// Simulation thread, after SimCanBus::AdvanceTo(): forwards bus frames to the clients.
  void Flush();
  size_t clients() const;
  const std::string& path() const { return options_.socket_path; }

 private:
  struct Client;
  void Accept();
  void Read(const std::shared_ptr<Client>& c);

  asio::io_context& io_;
  SimCanBus* bus_;
  CanHubOptions options_;
  std::unique_ptr<asio::basic_socket_acceptor<asio::generic::seq_packet_protocol>> acceptor_;
  mutable std::mutex mu_;
  std::vector<std::shared_ptr<Client>> clients_;
  int next_id_ = 0;
};

/// A client of CanHub: a drivers::CanBus over the hub's Unix socket.
class UnixCanClient final : public drivers::CanBus {
 public:
  /// @throws std::runtime_error when the hub cannot be reached at `path`.
  explicit UnixCanClient(const std::string& path);
  ~UnixCanClient() override;
  bool TrySend(const protocol::CanFrame& frame) override;
  size_t Poll(std::span<drivers::CanRxFrame> out) override;
  /// Asks the hub to drop the frames this client queued that are not yet on the bus. The
  /// request travels behind the frames already sent (the socket keeps order), so exactly those
  /// still waiting are dropped; the count is not known here, so this returns 0.
  size_t FlushTx() override;
  bool WaitReadable(int64_t deadline_ns) override;
  drivers::CanBusStats stats() const override;
  std::string name() const override { return "hub:" + path_; }
  int fd() const { return fd_; }

 private:
  std::string path_;
  int fd_ = -1;
  drivers::CanBusStats stats_;
};

}  // namespace snake::vcan_sim
