#include "snake/vcan_sim/transports.h"

#include "snake/drivers/time_source.h"

#include "snake/vcan_sim/clients.h"

#include <fcntl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>

namespace snake::vcan_sim {
namespace {

using asio::ip::udp;
using asio::ip::tcp;

using clients::Dotted;

std::chrono::steady_clock::duration Seconds(double s) {
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(s < 0 ? 0 : s));
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// UDP

struct UdpServer::Socket {
  explicit Socket(asio::io_context& io) : socket(io), buffer(protocol::kMaxMetaBytes + 64) {}
  udp::socket socket;
  udp::endpoint from;
  std::vector<uint8_t> buffer;
};

UdpServer::UdpServer(asio::io_context& io, Chain* chain, SimClock clock, const UdpOptions& options)
    : io_(io),
      chain_(chain),
      clock_(std::move(clock)),
      options_(options),
      discovery_buffer_(protocol::kMaxMetaBytes + 64),
      up_(options.to_module, options.seed),
      down_(options.to_host, options.seed + 1) {
  for (int i = 0; i < chain_->size(); ++i) {
    auto s = std::make_unique<Socket>(io_);
    const uint32_t ip = chain_->module(i).identity().ipv4;
    const udp::endpoint ep(asio::ip::address_v4(ip), options_.port);
    boost::system::error_code ec;
    s->socket.open(udp::v4(), ec);
    if (!ec) s->socket.bind(ep, ec);
    if (ec) {
      throw std::runtime_error("udp: module " + std::to_string(i) + ": cannot bind " + Dotted(ip) + ":" +
                               std::to_string(options_.port) + ": " + ec.message());
    }
    sockets_.push_back(std::move(s));
  }
  // Discovery socket: multicast group and broadcasts on the discovery port.
  discovery_ = std::make_unique<udp::socket>(io_);
  boost::system::error_code ec;
  discovery_->open(udp::v4(), ec);
  if (!ec) discovery_->set_option(udp::socket::reuse_address(true), ec);
  if (!ec) discovery_->bind(udp::endpoint(asio::ip::address_v4::any(), options_.discovery_port), ec);
  if (ec) {
    discovery_warning_ = "discovery port " + std::to_string(options_.discovery_port) + " unavailable: " + ec.message();
    discovery_.reset();
  } else {
    boost::system::error_code mc;
    const auto group = asio::ip::make_address_v4(options_.multicast_group, mc);
    const auto iface = asio::ip::make_address_v4(options_.multicast_interface, mc);
    if (!mc) discovery_->set_option(asio::ip::multicast::join_group(group, iface), mc);
    if (mc) {
      discovery_warning_ = "multicast group " + options_.multicast_group + " on " + options_.multicast_interface +
                           " unavailable (" + mc.message() +
                           "); broadcasts to the discovery port and configured address lists still work";
    }
  }
  for (size_t i = 0; i < sockets_.size(); ++i) Receive(i);
  if (discovery_) ReceiveDiscovery();
}

UdpServer::~UdpServer() {
  for (auto& s : sockets_) {
    boost::system::error_code ec;
    s->socket.close(ec);
  }
  if (discovery_) {
    boost::system::error_code ec;
    discovery_->close(ec);
  }
}

void UdpServer::SetImpairment(const LinkImpairment& to_module, const LinkImpairment& to_host) {
  asio::post(io_, [this, to_module, to_host] {
    up_.set_impairment(to_module);
    down_.set_impairment(to_host);
  });
}

TransportStats UdpServer::stats() const {
  std::lock_guard<std::mutex> lock(stats_mu_);
  TransportStats s = stats_;
  s.lost = up_.lost() + down_.lost();
  return s;
}

void UdpServer::SendLater(size_t module, std::vector<uint8_t> payload, udp::endpoint to) {
  double arrivals[2];
  const double now = clock_();
  const int n = down_.Schedule(now, arrivals);
  for (int k = 0; k < n; ++k) {
    const double delay = arrivals[k] - now;
    auto data = std::make_shared<std::vector<uint8_t>>(payload);
    const auto send = [this, module, data, to] {
      boost::system::error_code ec;
      sockets_[module]->socket.send_to(asio::buffer(*data), to, 0, ec);
      std::lock_guard<std::mutex> lock(stats_mu_);
      ec ? ++stats_.errors : ++stats_.sent;
    };
    if (delay <= 0) {
      send();
    } else {
      auto timer = std::make_shared<asio::steady_timer>(io_, Seconds(delay));
      timer->async_wait([timer, send](const boost::system::error_code& ec) {
        if (!ec) send();
      });
    }
  }
}

void UdpServer::Deliver(size_t module, std::vector<uint8_t> payload, udp::endpoint from) {
  std::vector<uint8_t> reply(protocol::kMaxMetaBytes);
  const size_t n = chain_->module(static_cast<int>(module)).HandleMeta(payload, clock_(), reply);
  if (n == 0) return;
  reply.resize(n);
  SendLater(module, std::move(reply), from);
}

void UdpServer::Receive(size_t module) {
  Socket& s = *sockets_[module];
  s.socket.async_receive_from(
      asio::buffer(s.buffer), s.from, [this, module](const boost::system::error_code& ec, size_t n) {
        if (ec == asio::error::operation_aborted) return;
        Socket& sock = *sockets_[module];
        if (ec) {
          std::lock_guard<std::mutex> lock(stats_mu_);
          ++stats_.errors;
        } else {
          {
            std::lock_guard<std::mutex> lock(stats_mu_);
            ++stats_.received;
          }
          std::vector<uint8_t> payload(sock.buffer.begin(), sock.buffer.begin() + static_cast<ptrdiff_t>(n));
          double arrivals[2];
          const double now = clock_();
          const int k = up_.Schedule(now, arrivals);
          for (int j = 0; j < k; ++j) {
            const double delay = arrivals[j] - now;
            const udp::endpoint from = sock.from;
            if (delay <= 0) {
              Deliver(module, payload, from);
            } else {
              auto timer = std::make_shared<asio::steady_timer>(io_, Seconds(delay));
              timer->async_wait([this, timer, module, payload, from](const boost::system::error_code& e) {
                if (!e) Deliver(module, payload, from);
              });
            }
          }
        }
        Receive(module);
      });
}

void UdpServer::ReceiveDiscovery() {
  discovery_->async_receive_from(
      asio::buffer(discovery_buffer_), discovery_from_, [this](const boost::system::error_code& ec, size_t n) {
        if (ec == asio::error::operation_aborted) return;
        if (!ec) {
          const std::vector<uint8_t> payload(discovery_buffer_.begin(),
                                             discovery_buffer_.begin() + static_cast<ptrdiff_t>(n));
          for (size_t i = 0; i < sockets_.size(); ++i) Deliver(i, payload, discovery_from_);
        }
        ReceiveDiscovery();
      });
}

// ---------------------------------------------------------------------------------------------
// TCP

// A session is kept alive by its pending handlers (the Asio examples' shared_ptr idiom).
class TcpServer::Session : public std::enable_shared_from_this<Session> {
 public:
  Session(tcp::socket socket, TcpServer* server, size_t module)
      : socket_(std::move(socket)), server_(server), module_(module),
        parser_(server->options_.max_message_bytes) {}

  void Start() { Read(); }

 private:
  void Read() {
    auto self = shared_from_this();
    socket_.async_read_some(asio::buffer(buffer_), [this, self](const boost::system::error_code& ec, size_t n) {
      if (ec) return;  // closed or cancelled: the session ends
      const uint8_t* p = buffer_.data();
      const uint8_t* end = p + n;
      while (p != end) {
        const auto [result, next] = parser_.Consume(p, end);
        p = next;
        if (result == protocol::FrameResult::kInvalid &&
            parser_.last_error() == protocol::FrameError::kBadLength) {
          // The stream has lost its framing; a TCP peer that sends this is disconnected.
          boost::system::error_code ignored;
          socket_.close(ignored);
          return;
        }
        if (result != protocol::FrameResult::kComplete) continue;
        {
          std::lock_guard<std::mutex> lock(server_->stats_mu_);
          ++server_->stats_.received;
        }
        // One reply buffer per session: a 64 KiB buffer per message was most of the cost of a
        // request (16 modules at 1 kHz), worst under the sanitizers.
        const size_t r = server_->chain_->module(static_cast<int>(module_))
                             .HandleMeta(parser_.payload(), server_->clock_(), reply_);
        if (r == 0) continue;
        std::vector<uint8_t> framed(protocol::DelimitedMaxSize(r));
        framed.resize(protocol::EncodeDelimited({reply_.data(), r}, framed));
        Queue(std::move(framed));
      }
      Read();
    });
  }
  void Queue(std::vector<uint8_t> bytes) {
    writes_.push_back(std::move(bytes));
    if (writes_.size() == 1) Write();
  }
  void Write() {
    auto self = shared_from_this();
    asio::async_write(socket_, asio::buffer(writes_.front()), [this, self](const boost::system::error_code& ec, size_t) {
      if (ec) return;
      {
        std::lock_guard<std::mutex> lock(server_->stats_mu_);
        ++server_->stats_.sent;
      }
      writes_.pop_front();
      if (!writes_.empty()) Write();
    });
  }

  tcp::socket socket_;
  TcpServer* server_;
  size_t module_;
  protocol::DelimitedParser parser_;
  std::array<uint8_t, 4096> buffer_{};
  std::vector<uint8_t> reply_ = std::vector<uint8_t>(protocol::kDefaultMaxTcpPayload);
  std::deque<std::vector<uint8_t>> writes_;
};

TcpServer::TcpServer(asio::io_context& io, Chain* chain, SimClock clock, const TcpOptions& options)
    : io_(io), chain_(chain), clock_(std::move(clock)), options_(options) {
  for (int i = 0; i < chain_->size(); ++i) {
    const uint32_t ip = chain_->module(i).identity().ipv4;
    auto a = std::make_unique<tcp::acceptor>(io_);
    boost::system::error_code ec;
    const tcp::endpoint ep(asio::ip::address_v4(ip), options_.port);
    a->open(tcp::v4(), ec);
    if (!ec) a->set_option(tcp::acceptor::reuse_address(true), ec);
    if (!ec) a->bind(ep, ec);
    if (!ec) a->listen(asio::socket_base::max_listen_connections, ec);
    if (ec) {
      throw std::runtime_error("tcp: module " + std::to_string(i) + ": cannot listen on " + Dotted(ip) + ":" +
                               std::to_string(options_.port) + ": " + ec.message());
    }
    acceptors_.push_back(std::move(a));
  }
  for (size_t i = 0; i < acceptors_.size(); ++i) Accept(i);
}

TcpServer::~TcpServer() {
  for (auto& a : acceptors_) {
    boost::system::error_code ec;
    a->close(ec);
  }
}

TransportStats TcpServer::stats() const {
  std::lock_guard<std::mutex> lock(stats_mu_);
  return stats_;
}

void TcpServer::Accept(size_t module) {
  acceptors_[module]->async_accept([this, module](const boost::system::error_code& ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      boost::system::error_code ignored;
      socket.set_option(tcp::no_delay(true), ignored);
      std::make_shared<Session>(std::move(socket), this, module)->Start();
    }
    Accept(module);
  });
}

// ---------------------------------------------------------------------------------------------
// Pseudo-terminal

PtyBridge::PtyBridge(asio::io_context& io, const PtyOptions& options) : io_(io), options_(options) {
  master_fd_ = ::posix_openpt(O_RDWR | O_NOCTTY);
  if (master_fd_ < 0 || ::grantpt(master_fd_) != 0 || ::unlockpt(master_fd_) != 0) {
    throw std::runtime_error(std::string("serial: cannot open a pseudo-terminal: ") + std::strerror(errno));
  }
  char name[128];
  if (::ptsname_r(master_fd_, name, sizeof name) != 0) {
    throw std::runtime_error(std::string("serial: ptsname failed: ") + std::strerror(errno));
  }
  slave_path_ = name;
  slave_hold_fd_ = ::open(name, O_RDWR | O_NOCTTY);
  if (slave_hold_fd_ < 0) {
    throw std::runtime_error("serial: cannot open " + slave_path_ + ": " + std::strerror(errno));
  }
  termios t{};
  ::tcgetattr(slave_hold_fd_, &t);
  ::cfmakeraw(&t);  // bytes pass untouched: the framing is COBS, not lines
  ::tcsetattr(slave_hold_fd_, TCSANOW, &t);
  if (!options_.link_path.empty()) {
    struct stat st {};
    if (::lstat(options_.link_path.c_str(), &st) == 0) {
      if (!S_ISLNK(st.st_mode)) {
        throw std::runtime_error("serial: " + options_.link_path + " exists and is not a symlink; refusing to replace it");
      }
      ::unlink(options_.link_path.c_str());
    }
    if (::symlink(slave_path_.c_str(), options_.link_path.c_str()) != 0) {
      throw std::runtime_error("serial: cannot create the link " + options_.link_path + " -> " + slave_path_ + ": " +
                               std::strerror(errno));
    }
  }
  master_ = std::make_unique<asio::posix::stream_descriptor>(io_, master_fd_);
  Read();
}

PtyBridge::~PtyBridge() {
  boost::system::error_code ec;
  if (master_) master_->close(ec);
  if (slave_hold_fd_ >= 0) ::close(slave_hold_fd_);
  if (!options_.link_path.empty()) ::unlink(options_.link_path.c_str());
}

void PtyBridge::Read() {
  master_->async_read_some(asio::buffer(buffer_), [this](const boost::system::error_code& ec, size_t n) {
    if (ec == asio::error::operation_aborted) return;
    if (ec) {
      std::lock_guard<std::mutex> lock(mu_);
      ++stats_.errors;
    } else {
      std::lock_guard<std::mutex> lock(mu_);
      inbox_.insert(inbox_.end(), buffer_.begin(), buffer_.begin() + static_cast<ptrdiff_t>(n));
      stats_.received += n;
    }
    Read();
  });
}

void PtyBridge::Drain(Chain* chain) {
  std::vector<uint8_t> bytes;
  {
    std::lock_guard<std::mutex> lock(mu_);
    bytes.swap(inbox_);
  }
  if (!bytes.empty()) chain->HostSerialWrite(bytes);
}

void PtyBridge::Write(std::span<const uint8_t> bytes) {
  // Non-blocking write of the whole frame; a host that does not read loses output (counted).
  const ssize_t n = ::write(master_fd_, bytes.data(), bytes.size());
  std::lock_guard<std::mutex> lock(mu_);
  if (n == static_cast<ssize_t>(bytes.size())) {
    stats_.sent += bytes.size();
  } else {
    ++stats_.lost;
  }
}

TransportStats PtyBridge::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_;
}

// ---------------------------------------------------------------------------------------------
// CAN hub over a Unix socket

struct CanHub::Client {
  explicit Client(asio::generic::seq_packet_protocol::socket s) : socket(std::move(s)) {}
  asio::generic::seq_packet_protocol::socket socket;
  std::shared_ptr<drivers::CanBus> endpoint;
  std::array<uint8_t, 72> buffer{};
  asio::socket_base::message_flags flags = 0;  // out-parameter of async_receive
  std::vector<drivers::CanRxFrame> rx = std::vector<drivers::CanRxFrame>(256);
  bool closed = false;
};

CanHub::CanHub(asio::io_context& io, SimCanBus* bus, const CanHubOptions& options)
    : io_(io), bus_(bus), options_(options) {
  struct stat st {};
  if (::lstat(options_.socket_path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode)) {
      throw std::runtime_error("can hub: " + options_.socket_path + " exists and is not a socket; refusing to replace it");
    }
    ::unlink(options_.socket_path.c_str());  // a stale socket from an earlier run
  }
  // Boost 1.74's asio::local has no seq-packet protocol; the generic one with an AF_UNIX
  // address is the same socket.
  const asio::local::stream_protocol::endpoint unix_address(options_.socket_path);
  const asio::generic::seq_packet_protocol::endpoint ep(unix_address.data(), unix_address.size());
  acceptor_ = std::make_unique<asio::basic_socket_acceptor<asio::generic::seq_packet_protocol>>(io_);
  boost::system::error_code ec;
  acceptor_->open(ep.protocol(), ec);
  if (!ec) acceptor_->bind(ep, ec);
  if (!ec) acceptor_->listen(asio::socket_base::max_listen_connections, ec);
  if (ec) throw std::runtime_error("can hub: cannot listen on " + options_.socket_path + ": " + ec.message());
  Accept();
}

CanHub::~CanHub() {
  boost::system::error_code ec;
  acceptor_->close(ec);
  std::lock_guard<std::mutex> lock(mu_);
  for (auto& c : clients_) c->socket.close(ec);
  ::unlink(options_.socket_path.c_str());
}

size_t CanHub::clients() const {
  std::lock_guard<std::mutex> lock(mu_);
  return clients_.size();
}

void CanHub::Accept() {
  acceptor_->async_accept([this](const boost::system::error_code& ec, asio::generic::seq_packet_protocol::socket s) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      auto c = std::make_shared<Client>(std::move(s));
      {
        std::lock_guard<std::mutex> lock(mu_);
        c->endpoint = bus_->Connect("hub-client-" + std::to_string(next_id_++));
        clients_.push_back(c);
      }
      Read(c);
    }
    Accept();
  });
}

void CanHub::Read(const std::shared_ptr<Client>& c) {
  c->socket.async_receive(asio::buffer(c->buffer), c->flags, [this, c](const boost::system::error_code& ec, size_t n) {
    if (ec) {
      std::lock_guard<std::mutex> lock(mu_);
      c->closed = true;
      std::erase(clients_, c);
      return;
    }
    if (n == sizeof(protocol::CanFrame)) {
      protocol::CanFrame f;
      std::memcpy(static_cast<void*>(&f), c->buffer.data(), sizeof f);
      (void)c->endpoint->TrySend(f);  // a full queue is counted by the endpoint
    } else if (n == kCanHubFlushTxRequest.size() &&
               std::memcmp(c->buffer.data(), kCanHubFlushTxRequest.data(), n) == 0) {
      c->endpoint->FlushTx();
    }
    Read(c);
  });
}

void CanHub::Flush() {
  std::lock_guard<std::mutex> lock(mu_);
  for (auto& c : clients_) {
    if (c->closed) continue;
    for (;;) {
      const size_t n = c->endpoint->Poll(c->rx);
      for (size_t i = 0; i < n; ++i) {
        ::send(c->socket.native_handle(), &c->rx[i].frame, sizeof(protocol::CanFrame), MSG_DONTWAIT | MSG_NOSIGNAL);
      }
      if (n < c->rx.size()) break;
    }
  }
}

UnixCanClient::UnixCanClient(const std::string& path) : path_(path) {
  fd_ = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw std::runtime_error(std::string("can hub client: socket: ") + std::strerror(errno));
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof addr.sun_path) {
    ::close(fd_);
    throw std::runtime_error("can hub client: socket path too long: " + path);
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    throw std::runtime_error("can hub client: cannot connect to " + path + ": " + std::strerror(err));
  }
}

UnixCanClient::~UnixCanClient() {
  if (fd_ >= 0) ::close(fd_);
}

bool UnixCanClient::TrySend(const protocol::CanFrame& frame) {
  const ssize_t n = ::send(fd_, &frame, sizeof frame, MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n == static_cast<ssize_t>(sizeof frame)) {
    ++stats_.tx_frames;
    return true;
  }
  ++stats_.tx_refused;
  return false;
}

size_t UnixCanClient::Poll(std::span<drivers::CanRxFrame> out) {
  size_t count = 0;
  while (count < out.size()) {
    protocol::CanFrame f;
    const ssize_t n = ::recv(fd_, &f, sizeof f, MSG_DONTWAIT);
    if (n != static_cast<ssize_t>(sizeof f)) break;
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    out[count].frame = f;
    out[count].timestamp_ns = static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
    if (f.error()) ++stats_.error_frames;
    ++count;
  }
  stats_.rx_frames += count;
  return count;
}

bool UnixCanClient::WaitReadable(int64_t deadline_ns) {
  drivers::WaitFdReadable(fd_, deadline_ns);
  return true;
}

size_t UnixCanClient::FlushTx() {
  // Frames already in the socket are ahead of this request and are dropped by the hub if they
  // are still queued when it arrives. A full socket cannot take the request: nothing more can
  // be done without blocking, and the refusal is counted.
  const ssize_t n = ::send(fd_, kCanHubFlushTxRequest.data(), kCanHubFlushTxRequest.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n != static_cast<ssize_t>(kCanHubFlushTxRequest.size())) ++stats_.tx_refused;
  return 0;
}

drivers::CanBusStats UnixCanClient::stats() const { return stats_; }

}  // namespace snake::vcan_sim
