#include "snake/drivers/tcp_link.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace snake::drivers {
namespace {

uint64_t Key(const MetaAddress& a) { return (uint64_t{a.ipv4} << 16) | a.port; }

int64_t SecondsToNs(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

// The end of the delimited frame starting at `at` (varint length then payload), or `size`
// when the prefix is cut off. Frames in the buffer were written by EncodeDelimited.
size_t FrameEnd(const std::vector<uint8_t>& buf, size_t at, size_t size) {
  uint64_t length = 0;
  size_t i = at;
  for (int shift = 0; i < size && shift < 35; shift += 7) {
    const uint8_t b = buf[i++];
    length |= uint64_t{b & 0x7fu} << shift;
    if ((b & 0x80u) == 0) return std::min(size, i + static_cast<size_t>(length));
  }
  return size;
}

}  // namespace

TcpLink::Connection::Connection(const MetaAddress& a, const Options& o)
    : peer(a), tx(o.tx_buffer_bytes), rx(o.rx_buffer_bytes), parser(o.max_message_bytes) {}

TcpLink::TcpLink(const Options& options, TimeSource& time) : options_(options), time_(time) {
  const auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(options_.connect_timeout_s)) throw std::invalid_argument("tcp link: connect_timeout_s must be > 0");
  if (!positive(options_.reconnect_period_s)) throw std::invalid_argument("tcp link: reconnect_period_s must be > 0");
  if (options_.max_connections == 0) throw std::invalid_argument("tcp link: max_connections must be > 0");
  if (options_.max_message_bytes == 0) throw std::invalid_argument("tcp link: max_message_bytes must be > 0");
  if (options_.tx_buffer_bytes < protocol::DelimitedMaxSize(options_.max_message_bytes)) {
    throw std::invalid_argument("tcp link: tx_buffer_bytes must hold one frame of max_message_bytes");
  }
  if (options_.rx_buffer_bytes == 0) throw std::invalid_argument("tcp link: rx_buffer_bytes must be > 0");
  conns_.reserve(options_.max_connections);
  pollfds_.reserve(options_.max_connections);
  poll_conn_.reserve(options_.max_connections);
}

TcpLink::~TcpLink() {
  for (auto& c : conns_) {
    if (c->fd >= 0) ::close(c->fd);
  }
}

TcpLink::Connection* TcpLink::Find(const MetaAddress& a) {
  const auto it = index_.find(Key(a));
  return it == index_.end() ? nullptr : conns_[it->second].get();
}

const TcpLink::Connection* TcpLink::Find(const MetaAddress& a) const {
  const auto it = index_.find(Key(a));
  return it == index_.end() ? nullptr : conns_[it->second].get();
}

size_t TcpLink::established() const {
  return static_cast<size_t>(std::count_if(conns_.begin(), conns_.end(),
                                           [](const auto& c) { return c->state == State::kConnected; }));
}

bool TcpLink::IsConnected(const MetaAddress& to) const {
  const Connection* c = Find(to);
  return c != nullptr && c->state == State::kConnected;
}

void TcpLink::StartConnect(Connection& c, int64_t now_ns) {
  ++tcp_stats_.connects_started;
  c.fd = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (c.fd < 0) {
    if (errno == EMFILE || errno == ENFILE) ++tcp_stats_.out_of_descriptors;
    Fail(c, now_ns, false);
    return;
  }
  // Commands are small and periodic: Nagle's algorithm would hold each behind the last ack.
  const int on = 1;
  ::setsockopt(c.fd, IPPROTO_TCP, TCP_NODELAY, &on, sizeof on);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(c.peer.port);
  a.sin_addr.s_addr = htonl(c.peer.ipv4);
  if (::connect(c.fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) == 0) {
    FinishConnect(c, now_ns);
  } else if (errno == EINPROGRESS) {
    c.state = State::kConnecting;
    c.connect_started_ns = now_ns;
  } else {
    Fail(c, now_ns, false);
  }
}

void TcpLink::FinishConnect(Connection& c, int64_t now_ns) {
  int error = 0;
  socklen_t len = sizeof error;
  if (::getsockopt(c.fd, SOL_SOCKET, SO_ERROR, &error, &len) != 0 || error != 0) {
    Fail(c, now_ns, false);
    return;
  }
  c.state = State::kConnected;
  ++tcp_stats_.connected;
  FlushTx(c, now_ns);
}

void TcpLink::Fail(Connection& c, int64_t now_ns, bool was_connected) {
  if (c.fd >= 0) ::close(c.fd);
  c.fd = -1;
  if (was_connected) {
    ++tcp_stats_.disconnects;
  } else {
    ++tcp_stats_.connect_failures;
  }
  c.state = State::kIdle;
  c.retry_at_ns = now_ns + SecondsToNs(options_.reconnect_period_s);
  // A new connection starts a new stream: nothing half-sent or half-read carries over.
  c.tx_size = c.tx_done = c.tx_boundary = 0;
  c.rx_size = c.rx_pos = 0;
  c.parser.Reset();
}

void TcpLink::FlushTx(Connection& c, int64_t now_ns) {
  while (c.state == State::kConnected && c.tx_done < c.tx_size) {
    const ssize_t n = ::send(c.fd, c.tx.data() + c.tx_done, c.tx_size - c.tx_done, MSG_DONTWAIT | MSG_NOSIGNAL);
    if (n > 0) {
      c.tx_done += static_cast<size_t>(n);
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
    if (n < 0 && errno == EINTR) continue;
    ++stats_.send_errors;
    Fail(c, now_ns, true);
    return;
  }
  if (c.tx_done == c.tx_size) {
    c.tx_size = c.tx_done = c.tx_boundary = 0;
    return;
  }
  while (c.tx_boundary < c.tx_done) {
    const size_t end = FrameEnd(c.tx, c.tx_boundary, c.tx_size);
    if (end > c.tx_done) break;
    c.tx_boundary = end;
  }
}

bool TcpLink::Send(const MetaAddress& to, std::span<const uint8_t> payload) {
  const int64_t now = time_.NowNs();
  Connection* c = Find(to);
  if (c == nullptr) {
    if (conns_.size() >= options_.max_connections || payload.size() > options_.max_message_bytes) {
      ++stats_.send_errors;
      return false;
    }
    // Setup time: the first request to an address (discovery) creates its connection.
    index_.emplace(Key(to), conns_.size());
    conns_.push_back(std::make_unique<Connection>(to, options_));
    c = conns_.back().get();
  }
  if (c->state == State::kIdle && now >= c->retry_at_ns) StartConnect(*c, now);
  if (c->state == State::kIdle || payload.size() > options_.max_message_bytes) {
    ++stats_.send_errors;
    return false;
  }
  // Not yet up: only the newest frame waits for the connection.
  if (c->state == State::kConnecting) c->tx_size = c->tx_done = c->tx_boundary = 0;
  const size_t need = protocol::DelimitedMaxSize(payload.size());
  if (c->tx.size() - c->tx_size < need && c->tx_boundary > 0) {
    // Keep the frame being written and everything after it; what was sent goes.
    std::memmove(c->tx.data(), c->tx.data() + c->tx_boundary, c->tx_size - c->tx_boundary);
    c->tx_size -= c->tx_boundary;
    c->tx_done -= c->tx_boundary;
    c->tx_boundary = 0;
  }
  if (c->tx.size() - c->tx_size < need) {
    ++stats_.send_errors;  // the module is not reading: the kernel's buffer and ours are full
    return false;
  }
  c->tx_size += protocol::EncodeDelimited(payload, std::span<uint8_t>(c->tx.data() + c->tx_size, c->tx.size() - c->tx_size));
  FlushTx(*c, now);
  if (c->state == State::kIdle) return false;  // the stream failed under it (counted by FlushTx)
  ++stats_.sent;
  return true;
}

bool TcpLink::Receive(MetaRx* out) {
  const size_t n = conns_.size();
  bool pending = false;  // a connect in progress or bytes waiting to leave
  // A bounded amount of reading per call: a stream flooding with frames it skips (oversize)
  // cannot hold the caller past its deadline, which it checks between calls.
  size_t budget = 16 * options_.rx_buffer_bytes;
  for (size_t k = 0; k < n; ++k) {
    const size_t i = (next_rx_ + k) % n;
    Connection& c = *conns_[i];
    pending |= c.state == State::kConnecting || c.tx_done < c.tx_size;
    while (c.state == State::kConnected) {
      if (c.rx_pos == c.rx_size) {
        if (budget == 0) return false;
        const ssize_t r = ::recv(c.fd, c.rx.data(), std::min(c.rx.size(), budget), MSG_DONTWAIT);
        if (r < 0 && errno == EINTR) continue;
        if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
        if (r <= 0) {  // 0: the module closed the stream; < 0: reset
          ++stats_.receive_errors;
          Fail(c, time_.NowNs(), true);
          break;
        }
        c.rx_size = static_cast<size_t>(r);
        c.rx_pos = 0;
        budget -= c.rx_size;
      }
      const uint8_t* begin = c.rx.data() + c.rx_pos;
      const auto [result, next] = c.parser.Consume(begin, c.rx.data() + c.rx_size);
      c.rx_pos = static_cast<size_t>(next - c.rx.data());
      if (result == protocol::FrameResult::kInvalid) {
        ++stats_.receive_errors;
        // An oversize frame is well framed: the parser skips exactly its payload and stays in
        // step. A length prefix that is no varint means the stream has lost its framing.
        if (c.parser.last_error() == protocol::FrameError::kBadLength) {
          ++tcp_stats_.framing_errors;
          Fail(c, time_.NowNs(), true);
          break;
        }
        continue;
      }
      if (result != protocol::FrameResult::kComplete) continue;
      out->payload = c.parser.payload();
      out->source_ipv4 = c.peer.ipv4;
      out->source_port = c.peer.port;
      out->rx_ns = time_.NowNs();
      ++stats_.received;
      next_rx_ = (i + 1) % n;  // the next call starts at the next module: no stream starves
      return true;
    }
  }
  // A caller that polls without ever waiting (MetaGroup's busy_poll) still gets its connects
  // completed and its queued bytes sent: one ppoll that does not sleep.
  if (pending) Pump(time_.NowNs());
  return false;
}

void TcpLink::Pump(int64_t deadline_ns) {
  const int64_t now = time_.NowNs();
  pollfds_.clear();
  poll_conn_.clear();
  for (size_t i = 0; i < conns_.size(); ++i) {
    Connection& c = *conns_[i];
    if (c.state == State::kConnecting && now - c.connect_started_ns >= SecondsToNs(options_.connect_timeout_s)) {
      Fail(c, now, false);
    }
    if (c.state == State::kIdle) continue;
    short events = 0;
    if (c.state == State::kConnecting) {
      events = POLLOUT;
    } else {
      if (c.rx_pos < c.rx_size) deadline_ns = now;  // bytes already here: do not sleep
      events = static_cast<short>(POLLIN | (c.tx_done < c.tx_size ? POLLOUT : 0));
    }
    pollfds_.push_back(pollfd{c.fd, events, 0});
    poll_conn_.push_back(i);
  }
  const int64_t wait = std::max<int64_t>(0, deadline_ns - now);
  if (pollfds_.empty()) {
    if (wait > 0) time_.SleepUntilNs(deadline_ns);
    return;
  }
  const timespec ts{static_cast<time_t>(wait / 1'000'000'000), static_cast<long>(wait % 1'000'000'000)};
  const int ready = ::ppoll(pollfds_.data(), pollfds_.size(), &ts, nullptr);
  if (ready <= 0) return;
  const int64_t after = time_.NowNs();
  for (size_t k = 0; k < pollfds_.size(); ++k) {
    const short re = pollfds_[k].revents;
    if (re == 0) continue;
    Connection& c = *conns_[poll_conn_[k]];
    if (c.state == State::kConnecting) {
      FinishConnect(c, after);
    } else if ((re & POLLOUT) != 0) {
      FlushTx(c, after);
    }
    // POLLIN, POLLHUP and POLLERR on an established stream: Receive reads it and sees the end.
  }
}

void TcpLink::WaitReadable(int64_t deadline_ns) { Pump(deadline_ns); }

void TcpLink::CloseExcept(std::span<const MetaAddress> keep) {
  std::vector<std::unique_ptr<Connection>> kept;
  kept.reserve(options_.max_connections);
  for (auto& c : conns_) {
    const bool wanted = std::any_of(keep.begin(), keep.end(), [&](const MetaAddress& a) { return Key(a) == Key(c->peer); });
    if (wanted) {
      kept.push_back(std::move(c));
    } else if (c->fd >= 0) {
      ::close(c->fd);
    }
  }
  conns_ = std::move(kept);
  index_.clear();
  for (size_t i = 0; i < conns_.size(); ++i) index_.emplace(Key(conns_[i]->peer), i);
  next_rx_ = 0;
}

void TcpLink::FlushQueues() {
  for (auto& cp : conns_) {
    Connection& c = *cp;
    if (c.tx_done == c.tx_boundary) {
      c.tx_size = c.tx_done;
    } else {
      c.tx_size = FrameEnd(c.tx, c.tx_boundary, c.tx_size);
    }
    if (c.tx_done == c.tx_size) c.tx_size = c.tx_done = c.tx_boundary = 0;
  }
  MetaRx rx;
  while (Receive(&rx)) {
  }
}

}  // namespace snake::drivers
