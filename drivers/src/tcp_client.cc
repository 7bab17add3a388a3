#include "snake/drivers/tcp_client.h"

#include <stdexcept>

#include "snake/drivers/time_source.h"
#include "snake/protocol/meta_codec.h"

namespace snake::drivers {

namespace asio = boost::asio;
using asio::ip::tcp;

TcpConfigClient::TcpConfigClient(std::string address, uint16_t port, const Options& options)
    : address_(std::move(address)), port_(port), options_(options), socket_(io_), parser_(options.max_message_bytes) {
  rx_.resize(4096);
}

TcpConfigClient::~TcpConfigClient() { Close(); }

void TcpConfigClient::Close() {
  boost::system::error_code ec;
  if (socket_.is_open()) {
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
  }
  parser_.Reset();
  rx_pos_ = rx_size_ = 0;
}

boost::system::error_code TcpConfigClient::RunUntil(const bool& done, std::chrono::milliseconds timeout) {
  io_.restart();
  io_.run_for(timeout);
  if (done) return {};
  // Timed out: cancel the operation and let its handler run (with operation_aborted).
  boost::system::error_code ec;
  socket_.cancel(ec);
  io_.restart();
  io_.run();
  return asio::error::timed_out;
}

boost::system::error_code TcpConfigClient::Connect() {
  Close();
  boost::system::error_code ec;
  const auto addr = asio::ip::make_address(address_, ec);
  if (ec) return ec;
  bool done = false;
  boost::system::error_code result;
  socket_.async_connect(tcp::endpoint(addr, port_), [&](const boost::system::error_code& e) {
    result = e;
    done = true;
  });
  const boost::system::error_code t = RunUntil(done, options_.connect_timeout);
  if (t) {
    Close();
    return t;
  }
  if (result) {
    Close();
    return result;
  }
  socket_.set_option(tcp::no_delay(true), ec);
  return {};
}

boost::system::error_code TcpConfigClient::ReadMessage(std::chrono::steady_clock::time_point deadline,
                                                       std::vector<uint8_t>* out) {
  for (;;) {
    while (rx_pos_ < rx_size_) {
      const uint8_t* begin = rx_.data() + rx_pos_;
      const auto [result, next] = parser_.Consume(begin, rx_.data() + rx_size_);
      rx_pos_ = static_cast<size_t>(next - rx_.data());
      if (result == protocol::FrameResult::kComplete) {
        out->assign(parser_.payload().begin(), parser_.payload().end());
        return {};
      }
      if (result == protocol::FrameResult::kInvalid) return asio::error::message_size;  // over the limit
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return asio::error::timed_out;
    bool done = false;
    boost::system::error_code result;
    size_t n = 0;
    socket_.async_read_some(asio::buffer(rx_), [&](const boost::system::error_code& e, size_t bytes) {
      result = e;
      n = bytes;
      done = true;
    });
    const boost::system::error_code t = RunUntil(done, left);
    if (t) return t;
    if (result) return result;
    rx_pos_ = 0;
    rx_size_ = n;
  }
}

boost::system::error_code TcpConfigClient::Transact(snake::v1::MetaMessage request, snake::v1::MetaMessage* reply) {
  if (!socket_.is_open()) {
    if (const auto ec = Connect()) return ec;
  }
  // The protocol is stateless and answers only what is asked: ask for feedback when nothing
  // else is, so that every transaction is acknowledged.
  if (!request.request().info() && !request.request().feedback()) request.mutable_request()->set_feedback(true);
  snake::v1::Header* h = request.mutable_header();
  h->set_protocol_version(snake::v1::PROTOCOL_VERSION_1);
  h->set_sequence(++sequence_);
  h->set_client_id(options_.client_id);
  h->set_host_tx_time_us(static_cast<uint64_t>(MonotonicClock::Instance().NowNs() / 1000));
  std::vector<uint8_t> payload(options_.max_message_bytes);
  const protocol::MetaResult r = protocol::EncodeMeta(request, payload, options_.max_message_bytes);
  if (!r.ok()) {
    last_error_ = r.ToString();  // refused here: an invalid request never reaches the module
    return boost::system::errc::make_error_code(boost::system::errc::invalid_argument);
  }
  last_error_.clear();
  std::vector<uint8_t> frame(protocol::DelimitedMaxSize(r.size));
  const size_t n = protocol::EncodeDelimited(std::span<const uint8_t>(payload.data(), r.size), frame);
  bool done = false;
  boost::system::error_code result;
  asio::async_write(socket_, asio::buffer(frame.data(), n), [&](const boost::system::error_code& e, size_t) {
    result = e;
    done = true;
  });
  const auto deadline = std::chrono::steady_clock::now() + options_.reply_timeout;
  if (const auto t = RunUntil(done, options_.reply_timeout)) {
    Close();
    return t;
  }
  if (result) {
    Close();
    return result;
  }
  std::vector<uint8_t> in;
  for (;;) {
    if (const auto ec = ReadMessage(deadline, &in)) {
      Close();  // the stream position is unknown after an error
      return ec;
    }
    if (!protocol::DecodeMeta(in, reply, options_.max_message_bytes).ok()) {
      Close();
      return boost::system::errc::make_error_code(boost::system::errc::bad_message);
    }
    if (reply->header().ack_sequence() == sequence_) return {};
    // A reply to an earlier request that timed out: skip it.
  }
}

snake::v1::Info TcpConfigClient::ReadInfo() {
  snake::v1::MetaMessage request, reply;
  request.mutable_request()->set_info(true);
  if (const auto ec = Transact(request, &reply)) {
    throw std::runtime_error("tcp " + peer() + ": info request failed: " + ec.message());
  }
  if (reply.has_rejection()) {
    throw std::runtime_error("tcp " + peer() + ": info request rejected: " + reply.rejection().detail());
  }
  if (!reply.has_info()) throw std::runtime_error("tcp " + peer() + ": reply has no info");
  return reply.info();
}

}  // namespace snake::drivers
