#pragma once

// <utility> before Asio: Boost 1.74's Asio needs std::exchange declared (notes/toolchain.md).
#include <utility>

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include <boost/asio.hpp>

#include "snake/protocol/framing.h"
#include "snake/v1/meta.pb.h"

// TCP client for configuration and bulk transfers with one module: length-delimited
// meta-messages (up to 64 KiB), one request and its reply at a time. Not for the control cycle
// (that is UDP or serial through MetaGroup). Asio with deadlines: every operation reports an
// error_code (timed_out, connection_refused, bad_message, ...) instead of hanging.
namespace snake::drivers {

class TcpConfigClient {
 public:
  struct Options {
    std::chrono::milliseconds connect_timeout{1000};
    std::chrono::milliseconds reply_timeout{1000};
    size_t max_message_bytes = protocol::kDefaultMaxTcpPayload;
    uint32_t client_id = 0x534e4b44;  // "SNKD"
  };

  TcpConfigClient(std::string address, uint16_t port, const Options& options);
  TcpConfigClient(std::string address, uint16_t port) : TcpConfigClient(std::move(address), port, Options{}) {}
  ~TcpConfigClient();
  TcpConfigClient(const TcpConfigClient&) = delete;
  TcpConfigClient& operator=(const TcpConfigClient&) = delete;

  boost::system::error_code Connect();
  bool connected() const { return socket_.is_open(); }
  void Close();

  /// Sends `request` (its header is filled in: version, sequence, client id, host time) and
  /// waits for the reply that acknowledges it; replies to earlier requests are skipped. A
  /// request that asks for nothing gets request.feedback set, so every transaction is answered.
  /// A reply carrying a rejection is a successful transaction: check reply->has_rejection().
  boost::system::error_code Transact(snake::v1::MetaMessage request, snake::v1::MetaMessage* reply);

  /// Convenience for setup code: the module's Info.
  /// @throws std::runtime_error naming the address and the reason.
  snake::v1::Info ReadInfo();

  /// Why the last Transact refused a request before sending it (invalid_argument), e.g.
  /// "out of range: command.gains.torque.kp = -1 (must be finite and in [0, 1000])".
  const std::string& last_error() const { return last_error_; }
  std::string peer() const { return address_ + ":" + std::to_string(port_); }

 private:
  /// Runs the io_context until `done` or the timeout; on timeout cancels and returns timed_out.
  boost::system::error_code RunUntil(const bool& done, std::chrono::milliseconds timeout);
  boost::system::error_code ReadMessage(std::chrono::steady_clock::time_point deadline, std::vector<uint8_t>* out);

  std::string address_;
  uint16_t port_;
  Options options_;
  boost::asio::io_context io_;
  boost::asio::ip::tcp::socket socket_;
  protocol::DelimitedParser parser_;
  std::vector<uint8_t> rx_;
  size_t rx_pos_ = 0;
  size_t rx_size_ = 0;
  uint32_t sequence_ = 0;
  std::string last_error_;
};

}  // namespace snake::drivers
