#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "snake/protocol/framing.h"

// Minimal blocking clients of the emulator's transports, built on plain POSIX sockets and the
// protocol codecs alone (no daemon code), for the transport tests and the snake-probe tool.
namespace snake::vcan_sim::clients {

using Bytes = std::vector<uint8_t>;

/// "a.b.c.d" for a host-order IPv4 address.
std::string Dotted(uint32_t ipv4);

class UdpClient {
 public:
  UdpClient();  // bound to 127.0.0.1, multicast out of loopback with loop-back on
  ~UdpClient();
  UdpClient(const UdpClient&) = delete;
  UdpClient& operator=(const UdpClient&) = delete;
  void Send(const std::string& ip, uint16_t port, const Bytes& payload);
  /// One datagram within timeout_ms, or empty; *from gets the sender's address.
  Bytes Receive(int timeout_ms, uint32_t* from = nullptr);

 private:
  int fd_ = -1;
};

class TcpClient {
 public:
  TcpClient(const std::string& ip, uint16_t port);
  ~TcpClient();
  TcpClient(const TcpClient&) = delete;
  TcpClient& operator=(const TcpClient&) = delete;
  bool connected() const { return connected_; }
  bool Send(const Bytes& payload);  // delimited
  /// One delimited message within timeout_ms (read byte by byte), or empty.
  Bytes Receive(int timeout_ms);

 private:
  int fd_ = -1;
  bool connected_ = false;
  protocol::DelimitedParser parser_;
};

class SerialClient {
 public:
  explicit SerialClient(const std::string& path);  // opened raw and non-blocking
  ~SerialClient();
  SerialClient(const SerialClient&) = delete;
  SerialClient& operator=(const SerialClient&) = delete;
  bool ok() const { return fd_ >= 0; }
  bool Send(const Bytes& payload);  // COBS + CRC frame
  /// Every complete frame readable now.
  std::vector<Bytes> Receive();

 private:
  int fd_ = -1;
  protocol::SerialFrameParser parser_;
};

}  // namespace snake::vcan_sim::clients
