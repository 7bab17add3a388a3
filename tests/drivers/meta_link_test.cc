// The UDP and serial meta links on real sockets and ptys.
#include "snake/drivers/meta_link.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <pty.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "snake/drivers/time_source.h"
#include "snake/protocol/framing.h"

namespace snake::drivers {
namespace {

std::vector<uint8_t> Bytes(std::initializer_list<uint8_t> b) { return b; }

uint16_t PortOf(const UdpLink& link) {
  const std::string n = link.name();
  return static_cast<uint16_t>(std::stoi(n.substr(n.rfind(':') + 1)));
}

TEST(UdpLinkTest, DeliversPayloadSourceAndMonotonicReceiveTime) {
  UdpLink a({"127.0.0.1", 0, "127.0.0.1", 1 << 16});
  UdpLink b({"127.0.0.1", 0, "127.0.0.1", 1 << 16});
  const auto payload = Bytes({1, 2, 3, 0, 255});
  const int64_t before = MonotonicClock::Instance().NowNs();
  ASSERT_TRUE(a.Send(MetaAddress{0x7f000001, PortOf(b), 0}, payload));
  b.WaitReadable(before + 1000000000);
  MetaRx rx;
  ASSERT_TRUE(b.Receive(&rx));
  const int64_t after = MonotonicClock::Instance().NowNs();
  EXPECT_EQ(std::vector<uint8_t>(rx.payload.begin(), rx.payload.end()), payload);
  EXPECT_EQ(rx.source_ipv4, 0x7f000001u);
  EXPECT_EQ(rx.source_port, PortOf(a));
  // The kernel stamp, moved onto CLOCK_MONOTONIC, lies between send and receive.
  EXPECT_GE(rx.rx_ns, before - 1000000);  // 1 ms slack for the realtime/monotonic offset read
  EXPECT_LE(rx.rx_ns, after + 1000000);
  EXPECT_FALSE(b.Receive(&rx));
  EXPECT_EQ(a.stats().sent, 1u);
  EXPECT_EQ(b.stats().received, 1u);
}

TEST(UdpLinkTest, FlushQueuesDropsWaitingReplies) {
  UdpLink a({"127.0.0.1", 0, "127.0.0.1", 1 << 16});
  UdpLink b({"127.0.0.1", 0, "127.0.0.1", 1 << 16});
  for (int i = 0; i < 5; ++i) ASSERT_TRUE(a.Send(MetaAddress{0x7f000001, PortOf(b), 0}, Bytes({7})));
  b.WaitReadable(MonotonicClock::Instance().NowNs() + 1000000000);
  usleep(10000);
  b.FlushQueues();
  MetaRx rx;
  EXPECT_FALSE(b.Receive(&rx));
}

TEST(UdpLinkTest, BindErrorsNameTheAddress) {
  UdpLink a({"127.0.0.1", 0, "127.0.0.1", 1 << 16});
  const uint16_t taken = PortOf(a);
  try {
    UdpLink b({"127.0.0.1", taken, "127.0.0.1", 1 << 16});
    FAIL() << "bound a port in use";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("udp link: cannot bind 127.0.0.1:" + std::to_string(taken)), std::string::npos)
        << e.what();
  }
  try {
    UdpLink c({"300.0.0.1", 0, "127.0.0.1", 1 << 16});
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "udp link: '300.0.0.1' is not an IPv4 address");
  }
}

TEST(UdpLinkTest, WaitReadableReturnsAtTheDeadline) {
  UdpLink a({"127.0.0.1", 0, "127.0.0.1", 1 << 16});
  const int64_t deadline = MonotonicClock::Instance().NowNs() + 2000000;
  a.WaitReadable(deadline);
  EXPECT_GE(MonotonicClock::Instance().NowNs(), deadline);
}

class PtyPair {
 public:
  PtyPair() {
    int slave = -1;
    char name[256];
    EXPECT_EQ(::openpty(&master_, &slave, name, nullptr, nullptr), 0);
    path_ = name;
    slave_ = slave;  // keep open so the master never sees EIO
    ::fcntl(master_, F_SETFL, ::fcntl(master_, F_GETFL) | O_NONBLOCK);
  }
  ~PtyPair() {
    ::close(master_);
    ::close(slave_);
  }
  int master() const { return master_; }
  const std::string& path() const { return path_; }

 private:
  int master_ = -1;
  int slave_ = -1;
  std::string path_;
};

std::vector<uint8_t> Frame(const std::vector<uint8_t>& payload) {
  std::vector<uint8_t> f(protocol::SerialFrameMaxSize(payload.size()));
  f.resize(protocol::EncodeSerialFrame(payload, f));
  return f;
}

TEST(SerialLinkTest, ParsesFramesFedOneByteAtATime) {
  PtyPair pty;
  SerialLink link({pty.path(), 115200});
  const auto p1 = Bytes({0x0a, 0x02, 0x10, 0x01});
  const auto p2 = Bytes({0x00, 0x00, 0x7f});
  auto bytes = Frame(p1);
  const auto f2 = Frame(p2);
  bytes.insert(bytes.end(), f2.begin(), f2.end());
  for (uint8_t b : bytes) ASSERT_EQ(::write(pty.master(), &b, 1), 1);
  std::vector<std::vector<uint8_t>> got;
  const int64_t deadline = MonotonicClock::Instance().NowNs() + 1000000000;
  while (got.size() < 2 && MonotonicClock::Instance().NowNs() < deadline) {
    MetaRx rx;
    if (link.Receive(&rx)) {
      got.emplace_back(rx.payload.begin(), rx.payload.end());
    } else {
      link.WaitReadable(deadline);
    }
  }
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0], p1);
  EXPECT_EQ(got[1], p2);
}

TEST(SerialLinkTest, CorruptFramesAreCountedAndSkipped) {
  PtyPair pty;
  SerialLink link({pty.path(), 1000000});
  auto bad = Frame(Bytes({1, 2, 3}));
  bad[1] ^= 0x40;  // CRC no longer matches
  const auto good = Frame(Bytes({9}));
  ASSERT_EQ(::write(pty.master(), bad.data(), bad.size()), static_cast<ssize_t>(bad.size()));
  ASSERT_EQ(::write(pty.master(), good.data(), good.size()), static_cast<ssize_t>(good.size()));
  MetaRx rx;
  const int64_t deadline = MonotonicClock::Instance().NowNs() + 1000000000;
  bool ok = false;
  while (!ok && MonotonicClock::Instance().NowNs() < deadline) {
    ok = link.Receive(&rx);
    if (!ok) link.WaitReadable(deadline);
  }
  ASSERT_TRUE(ok);
  EXPECT_EQ(std::vector<uint8_t>(rx.payload.begin(), rx.payload.end()), Bytes({9}));
  EXPECT_EQ(link.stats().receive_errors, 1u);
}

TEST(SerialLinkTest, SendsCobsCrcFramesAndFlushDropsPendingInput) {
  PtyPair pty;
  SerialLink link({pty.path(), 1000000});
  const auto payload = Bytes({0, 1, 2, 0});
  ASSERT_TRUE(link.Send(MetaAddress{}, payload));
  usleep(10000);
  uint8_t buf[64];
  const ssize_t n = ::read(pty.master(), buf, sizeof buf);
  ASSERT_GT(n, 0);
  protocol::SerialFrameParser parser;
  const auto [r, next] = parser.Consume(buf, buf + n);
  ASSERT_EQ(r, protocol::FrameResult::kComplete);
  EXPECT_EQ(std::vector<uint8_t>(parser.payload().begin(), parser.payload().end()), payload);

  const auto f = Frame(Bytes({5, 5}));
  ASSERT_EQ(::write(pty.master(), f.data(), f.size()), static_cast<ssize_t>(f.size()));
  usleep(10000);
  link.FlushQueues();
  MetaRx rx;
  EXPECT_FALSE(link.Receive(&rx));
}

TEST(SerialLinkTest, OpenErrorsNameTheDevice) {
  try {
    SerialLink link({"/nonexistent/tty", 1000000});
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("serial link: cannot open /nonexistent/tty"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace snake::drivers
