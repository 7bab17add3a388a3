#include "snake/drivers/meta_link.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <stdexcept>

#include "snake/drivers/time_source.h"

namespace snake::drivers {
namespace {

namespace asio = boost::asio;
using asio::ip::udp;

}  // namespace

UdpLink::UdpLink(const Options& options) : socket_(io_), options_(options) {
  boost::system::error_code ec;
  const auto local = asio::ip::make_address_v4(options_.local_address, ec);
  if (ec) throw std::runtime_error("udp link: '" + options_.local_address + "' is not an IPv4 address");
  socket_.open(udp::v4(), ec);
  if (!ec) socket_.bind(udp::endpoint(local, options_.local_port), ec);
  if (ec) {
    throw std::runtime_error("udp link: cannot bind " + options_.local_address + ":" +
                             std::to_string(options_.local_port) + ": " + ec.message());
  }
  socket_.non_blocking(true, ec);
  socket_.set_option(asio::socket_base::receive_buffer_size(options_.receive_buffer_bytes), ec);
  socket_.set_option(asio::socket_base::broadcast(true), ec);
  const auto iface = asio::ip::make_address_v4(options_.multicast_interface, ec);
  if (!ec) socket_.set_option(asio::ip::multicast::outbound_interface(iface), ec);
  socket_.set_option(asio::ip::multicast::enable_loopback(true), ec);
  // Kernel receive timestamps: the RTT then excludes our own scheduling delay.
  const int on = 1;
  ::setsockopt(socket_.native_handle(), SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
}

UdpLink::~UdpLink() {
  boost::system::error_code ec;
  socket_.close(ec);
}

std::string UdpLink::name() const {
  boost::system::error_code ec;
  const auto ep = socket_.local_endpoint(ec);
  return "udp:" + (ec ? options_.local_address : ep.address().to_string() + ":" + std::to_string(ep.port()));
}

bool UdpLink::Send(const MetaAddress& to, std::span<const uint8_t> payload) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(to.port);
  a.sin_addr.s_addr = htonl(to.ipv4);
  const ssize_t n = ::sendto(socket_.native_handle(), payload.data(), payload.size(), MSG_DONTWAIT,
                             reinterpret_cast<sockaddr*>(&a), sizeof a);
  if (n == static_cast<ssize_t>(payload.size())) {
    ++stats_.sent;
    return true;
  }
  ++stats_.send_errors;
  return false;
}

bool UdpLink::SendTo(const std::string& address, uint16_t port, std::span<const uint8_t> payload) {
  boost::system::error_code ec;
  const auto a = asio::ip::make_address_v4(address, ec);
  if (ec) return false;
  return Send(MetaAddress{a.to_uint(), port, 0}, payload);
}

bool UdpLink::Receive(MetaRx* out) {
  sockaddr_in from{};
  iovec iov{buffer_.data(), buffer_.size()};
  alignas(cmsghdr) char control[64];
  msghdr msg{};
  msg.msg_name = &from;
  msg.msg_namelen = sizeof from;
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control;
  msg.msg_controllen = sizeof control;
  const ssize_t n = ::recvmsg(socket_.native_handle(), &msg, MSG_DONTWAIT);
  if (n < 0) {
    if (errno != EAGAIN && errno != EWOULDBLOCK) ++stats_.receive_errors;
    return false;
  }
  int64_t stamp = 0;
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
      timespec ts{};
      std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
      stamp = RealtimeStampToMonotonicNs(ts.tv_sec, ts.tv_nsec);
    }
  }
  out->payload = std::span<const uint8_t>(buffer_.data(), static_cast<size_t>(n));
  out->source_ipv4 = ntohl(from.sin_addr.s_addr);
  out->source_port = ntohs(from.sin_port);
  out->rx_ns = stamp != 0 ? stamp : MonotonicClock::Instance().NowNs();
  ++stats_.received;
  return true;
}

void UdpLink::WaitReadable(int64_t deadline_ns) {
  WaitFdReadable(socket_.native_handle(), deadline_ns);
}

void UdpLink::FlushQueues() {
  // UDP has no transmit queue to speak of (a datagram is on the wire when sendto returns);
  // drain replies so a late one is never taken for an answer to a later request.
  MetaRx rx;
  while (Receive(&rx)) {
  }
}

SerialLink::SerialLink(const Options& options)
    : port_(io_), options_(options), parser_(protocol::kMaxMetaBytes) {
  boost::system::error_code ec;
  port_.open(options_.device, ec);
  if (ec) throw std::runtime_error("serial link: cannot open " + options_.device + ": " + ec.message());
  port_.set_option(asio::serial_port_base::baud_rate(options_.baud), ec);
  if (ec) throw std::runtime_error("serial link: " + options_.device + ": baud " + std::to_string(options_.baud) + ": " + ec.message());
  port_.set_option(asio::serial_port_base::character_size(8), ec);
  port_.set_option(asio::serial_port_base::parity(asio::serial_port_base::parity::none), ec);
  port_.set_option(asio::serial_port_base::stop_bits(asio::serial_port_base::stop_bits::one), ec);
  port_.set_option(asio::serial_port_base::flow_control(asio::serial_port_base::flow_control::none), ec);
  const int fd = port_.native_handle();
  termios t{};
  if (::tcgetattr(fd, &t) == 0) {
    ::cfmakeraw(&t);  // the framing is COBS: no line discipline
    ::tcsetattr(fd, TCSANOW, &t);
  }
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) | O_NONBLOCK);
  payload_.reserve(protocol::kMaxMetaBytes);
  tx_.resize(protocol::SerialFrameMaxSize(protocol::kMaxMetaBytes));
}

SerialLink::~SerialLink() {
  boost::system::error_code ec;
  port_.close(ec);
}

bool SerialLink::Send(const MetaAddress&, std::span<const uint8_t> payload) {
  const size_t n = protocol::EncodeSerialFrame(payload, tx_);
  if (n == 0) {
    ++stats_.send_errors;
    return false;
  }
  const ssize_t w = ::write(port_.native_handle(), tx_.data(), n);
  if (w == static_cast<ssize_t>(n)) {
    ++stats_.sent;
    return true;
  }
  ++stats_.send_errors;
  return false;
}

bool SerialLink::Receive(MetaRx* out) {
  for (;;) {
    if (rx_pos_ == rx_size_) {
      const ssize_t n = ::read(port_.native_handle(), rx_.data(), rx_.size());
      if (n <= 0) return false;
      rx_size_ = static_cast<size_t>(n);
      rx_pos_ = 0;
    }
    const uint8_t* begin = rx_.data() + rx_pos_;
    const auto [result, next] = parser_.Consume(begin, rx_.data() + rx_size_);
    rx_pos_ = static_cast<size_t>(next - rx_.data());
    if (result == protocol::FrameResult::kInvalid) ++stats_.receive_errors;
    if (result != protocol::FrameResult::kComplete) continue;
    payload_.assign(parser_.payload().begin(), parser_.payload().end());
    out->payload = payload_;
    out->source_ipv4 = 0;
    out->rx_ns = MonotonicClock::Instance().NowNs();
    ++stats_.received;
    return true;
  }
}

void SerialLink::FlushQueues() {
  // TCIOFLUSH drops bytes written but not yet transmitted (the stale commands) and unread input.
  ::tcflush(port_.native_handle(), TCIOFLUSH);
  rx_pos_ = rx_size_ = 0;
  parser_.Reset();
}

void SerialLink::WaitReadable(int64_t deadline_ns) {
  if (rx_pos_ < rx_size_) return;
  WaitFdReadable(port_.native_handle(), deadline_ns);
}

}  // namespace snake::drivers
