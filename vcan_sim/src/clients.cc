#include "snake/vcan_sim/clients.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

namespace snake::vcan_sim::clients {

std::string Dotted(uint32_t ipv4) {
  return std::to_string(ipv4 >> 24) + "." + std::to_string((ipv4 >> 16) & 0xff) + "." +
         std::to_string((ipv4 >> 8) & 0xff) + "." + std::to_string(ipv4 & 0xff);
}

UdpClient::UdpClient() {
  fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a);
  const in_addr iface{htonl(INADDR_LOOPBACK)};
  ::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_IF, &iface, sizeof iface);
  const unsigned char loop = 1;
  ::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop);
  const int on = 1;
  ::setsockopt(fd_, SOL_SOCKET, SO_BROADCAST, &on, sizeof on);
}

UdpClient::~UdpClient() { ::close(fd_); }

void UdpClient::Send(const std::string& ip, uint16_t port, const Bytes& b) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  ::inet_pton(AF_INET, ip.c_str(), &a.sin_addr);
  ::sendto(fd_, b.data(), b.size(), 0, reinterpret_cast<sockaddr*>(&a), sizeof a);
}

Bytes UdpClient::Receive(int timeout_ms, uint32_t* from) {
  pollfd p{fd_, POLLIN, 0};
  if (::poll(&p, 1, timeout_ms) <= 0) return {};
  Bytes b(2048);
  sockaddr_in a{};
  socklen_t len = sizeof a;
  const ssize_t n = ::recvfrom(fd_, b.data(), b.size(), 0, reinterpret_cast<sockaddr*>(&a), &len);
  if (n < 0) return {};
  b.resize(static_cast<size_t>(n));
  if (from != nullptr) *from = ntohl(a.sin_addr.s_addr);
  return b;
}

TcpClient::TcpClient(const std::string& ip, uint16_t port) {
  fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  ::inet_pton(AF_INET, ip.c_str(), &a.sin_addr);
  connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
}

TcpClient::~TcpClient() { ::close(fd_); }

bool TcpClient::Send(const Bytes& payload) {
  Bytes f(protocol::DelimitedMaxSize(payload.size()));
  f.resize(protocol::EncodeDelimited(payload, f));
  return ::write(fd_, f.data(), f.size()) == static_cast<ssize_t>(f.size());
}

Bytes TcpClient::Receive(int timeout_ms) {
  for (;;) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, timeout_ms) <= 0) return {};
    uint8_t b[1];
    if (::read(fd_, b, 1) != 1) return {};  // byte by byte: the parser must cope
    const auto [r, next] = parser_.Consume(b, b + 1);
    (void)next;
    if (r == protocol::FrameResult::kComplete) return Bytes(parser_.payload().begin(), parser_.payload().end());
  }
}

SerialClient::SerialClient(const std::string& path) {
  fd_ = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) return;
  termios t{};
  ::tcgetattr(fd_, &t);
  ::cfmakeraw(&t);
  ::tcsetattr(fd_, TCSANOW, &t);
}

SerialClient::~SerialClient() {
  if (fd_ >= 0) ::close(fd_);
}

bool SerialClient::Send(const Bytes& payload) {
  Bytes f(protocol::SerialFrameMaxSize(payload.size()));
  f.resize(protocol::EncodeSerialFrame(payload, f));
  return ::write(fd_, f.data(), f.size()) == static_cast<ssize_t>(f.size());
}

std::vector<Bytes> SerialClient::Receive() {
  std::vector<Bytes> out;
  uint8_t b[4096];
  for (;;) {
    const ssize_t n = ::read(fd_, b, sizeof b);
    if (n <= 0) break;
    const uint8_t* p = b;
    while (p != b + n) {
      const auto [r, next] = parser_.Consume(p, b + n);
      p = next;
      if (r == protocol::FrameResult::kComplete) out.emplace_back(parser_.payload().begin(), parser_.payload().end());
    }
  }
  return out;
}

}  // namespace snake::vcan_sim::clients
