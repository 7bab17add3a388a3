// The TCP meta link: discovery and the cyclic group over it against the emulator's TCP server,
// and its stream handling (reassembly, framing errors, refused and lost connections, flush)
// against a plain socket peer in the test.
#include "snake/drivers/tcp_link.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>
#include <optional>

#include <gtest/gtest.h>

#include "sim_fixture.h"
#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"
#include "snake/testing/limit_malloc.h"

namespace snake::drivers {
namespace {

using testing::RunningSim;
using testing::SimSlot;
using testing::SlotScenario;

constexpr int64_t kMs = 1000000;

int64_t Now() { return MonotonicClock::Instance().NowNs(); }

sim::v1::Scenario TcpScenario(const SimSlot& slot, int modules) {
  auto sc = SlotScenario(slot, modules);
  sc.mutable_transports()->mutable_udp()->set_enabled(false);  // addresses only: TCP serves them
  sc.mutable_transports()->mutable_tcp()->set_enabled(true);
  return sc;
}

DiscoveryOptions TcpDiscovery(const SimSlot& slot, int count, int extra = 0) {
  DiscoveryOptions o;
  o.groups.clear();  // TCP has no multicast: the configured addresses only
  AddressRange r = ParseAddressRange(slot.first_address() + "-" + std::to_string(10 + count + extra - 1));
  r.port = slot.tcp_port();
  o.addresses = {r};
  o.expected_count = count;
  return o;
}

Registry Number(const DiscoveryResult& d, int n) {
  Registry reg;
  for (const ModuleRecord& m : d.modules) reg.Update(m);
  EXPECT_TRUE(reg.Number(n).complete());
  return reg;
}

// Cycles at `period_ns`, each with a deadline `deadline_ns` after its start; `fill` sets the
// commands. Returns the number of cycles every module answered.
int RunCycles(GroupIo& g, std::vector<JointCommand>& commands, std::vector<JointFeedback>& feedback, int cycles,
              int64_t period_ns, int64_t deadline_ns, float position_rad = 0.0f) {
  int ok = 0;
  int64_t next = Now();
  for (int c = 0; c < cycles; ++c) {
    MonotonicClock::Instance().SleepUntilNs(next);
    const int64_t start = Now();
    for (auto& cmd : commands) {
      cmd.position_rad = position_rad;
      cmd.expires_ns = start + 100 * kMs;
    }
    ok += g.Cycle(commands, start + deadline_ns, feedback).status == CycleStatus::kOk;
    next += period_ns;
  }
  return ok;
}

TEST(TcpLinkTest, DiscoversAndNumbersTheChainInPhysicalOrder) {
  const SimSlot slot{22};
  RunningSim sim(TcpScenario(slot, 16));
  TcpLink link;
  // Two addresses past the chain: nobody listens there, and the report says so.
  const DiscoveryResult d = Discover(link, TcpDiscovery(slot, 16, 2));
  ASSERT_TRUE(d.order.complete()) << d.Summary();
  EXPECT_EQ(d.order.order, sim.TruthOrder());
  ASSERT_EQ(d.silent_addresses.size(), 2u);
  EXPECT_EQ(d.silent_addresses[0], "127.0.172.26:" + std::to_string(slot.tcp_port()));
  EXPECT_EQ(link.established(), 16u);
  EXPECT_EQ(link.connections(), 18u);
  EXPECT_GE(link.tcp_stats().connect_failures, 2u);
  EXPECT_EQ(link.tcp_stats().disconnects, 0u);
  EXPECT_EQ(link.tcp_stats().framing_errors, 0u);
  // After numbering, only the modules keep a stream; the cycles run on them as before.
  const Registry reg = Number(d, 16);
  std::vector<MetaAddress> members;
  for (const ModuleRecord* m : reg.Ordered()) members.push_back(m->address);
  link.CloseExcept(members);
  EXPECT_EQ(link.connections(), 16u);
  EXPECT_EQ(link.established(), 16u);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  std::vector<JointCommand> commands(16);
  std::vector<JointFeedback> feedback(16);
  EXPECT_GE(RunCycles(group, commands, feedback, 20, 5 * kMs, 4 * kMs), 18);
}

// More addresses than the process may open files: the connects past the limit are counted as
// such (the daemon refuses such a chain at start: chain_connection.cc).
TEST(TcpLinkTest, RunningOutOfDescriptorsIsCounted) {
  rlimit saved{};
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &saved), 0);
  rlimit low = saved;
  low.rlim_cur = 64;
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &low), 0);
  TcpLink link;
  const uint8_t hello[] = {1};
  for (uint32_t i = 0; i < 100; ++i) link.Send(MetaAddress{0x7f00b000u + i, 9, 0}, hello);  // 127.0.176.x:9
  EXPECT_GT(link.tcp_stats().out_of_descriptors, 0u);
  link.CloseExcept({});
  EXPECT_EQ(link.connections(), 0u);
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &saved), 0);
}

TEST(TcpLinkTest, GroupCyclesCloseThePositionLoopWithoutAllocating) {
  const SimSlot slot{23};
  RunningSim sim(TcpScenario(slot, 16));
  TcpLink link;
  const Registry reg = Number(Discover(link, TcpDiscovery(slot, 16)), 16);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  std::vector<JointCommand> commands(16);
  std::vector<JointFeedback> feedback(16);
  // 200 Hz for 1 s, every joint to 0.2 rad (the SEA's compliant position loop gets within
  // 0.03 rad of it in that time, as over UDP in meta_group_test).
  const int ok = RunCycles(group, commands, feedback, 200, 5 * kMs, 4 * kMs, 0.2f);
  EXPECT_GE(ok, 190) << "cycles with every module answering";
  for (int i = 0; i < 16; ++i) {
    EXPECT_TRUE(feedback[static_cast<size_t>(i)].fresh) << i;
    EXPECT_NEAR(sim.emulator().chain().module(i).firmware_status().position_command_rad, 0.2, 1e-6) << i;
  }
  EXPECT_NEAR(feedback[5].position_rad, 0.2, 0.05);
  EXPECT_EQ(group.link_stats(5).commands_sent, 200u);
  EXPECT_GT(group.link_stats(5).round_trip.QuantileNs(0.5), 0);

  long allocations = 0;
  int fresh = 0;
  for (int c = 0; c < 50; ++c) {
    const int64_t now = Now();
    for (auto& cmd : commands) cmd.expires_ns = now + 50 * kMs;
    snake::testing::LimitMalloc guard;
    fresh += group.Cycle(commands, now + 10 * kMs, feedback).fresh;
    allocations += guard.allocations();
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_GT(fresh, 700);  // the cycles did real work
}

// busy_poll: MetaGroup never waits in the link (MetaGroup::Options::busy_poll), so the link
// must complete its connects within Receive.
void LostStreamsAreReopened(const SimSlot& slot, bool busy_poll) {
  const auto scenario = TcpScenario(slot, 4);
  TcpLink::Options lo;
  lo.reconnect_period_s = 0.05;
  TcpLink link(lo);
  std::optional<RunningSim> sim(std::in_place, scenario);
  const Registry reg = Number(Discover(link, TcpDiscovery(slot, 4)), 4);
  MetaGroup::Options go;
  go.busy_poll = busy_poll;
  MetaGroup group(&link, MetaGroup::MembersFrom(reg), go);
  std::vector<JointCommand> commands(4);
  std::vector<JointFeedback> feedback(4);
  EXPECT_GE(RunCycles(group, commands, feedback, 20, 5 * kMs, 4 * kMs), 18);

  sim.reset();  // every module goes: the streams close under the link
  EXPECT_EQ(RunCycles(group, commands, feedback, 20, 5 * kMs, 4 * kMs), 0);
  EXPECT_EQ(link.tcp_stats().disconnects, 4u);
  EXPECT_EQ(link.established(), 0u);

  sim.emplace(scenario);  // the same modules at the same addresses, rebooted
  const int ok = RunCycles(group, commands, feedback, 100, 5 * kMs, 4 * kMs);
  EXPECT_GE(ok, 80) << "the group answers again once the link has reconnected";
  EXPECT_EQ(link.established(), 4u);
  EXPECT_GE(link.tcp_stats().connected, 8u);
}

TEST(TcpLinkTest, LostStreamsAreReopenedAndTheCyclesResume) { LostStreamsAreReopened(SimSlot{24}, false); }

TEST(TcpLinkTest, LostStreamsAreReopenedUnderABusyPollingGroup) { LostStreamsAreReopened(SimSlot{27}, true); }

// A plain TCP peer on 127.0.0.1: the test plays the module.
class Peer {
 public:
  Peer() {
    listen_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(listen_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    EXPECT_EQ(::listen(listen_, 4), 0);
    socklen_t len = sizeof a;
    ::getsockname(listen_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
  }
  ~Peer() {
    if (conn_ >= 0) ::close(conn_);
    ::close(listen_);
  }
  MetaAddress address() const { return MetaAddress{INADDR_LOOPBACK, port_, 0}; }
  /// Accepts the link's connection, pumping the link meanwhile (its connect completes in it).
  bool Accept(TcpLink& link) {
    for (int i = 0; i < 200; ++i) {
      link.WaitReadable(Now() + 5 * kMs);
      pollfd p{listen_, POLLIN, 0};
      if (::poll(&p, 1, 0) == 1) {
        conn_ = ::accept(listen_, nullptr, nullptr);
        return conn_ >= 0;
      }
    }
    return false;
  }
  void Write(std::span<const uint8_t> bytes) { ASSERT_EQ(::write(conn_, bytes.data(), bytes.size()), static_cast<ssize_t>(bytes.size())); }
  void Close() {
    ::close(conn_);
    conn_ = -1;
  }
  int fd() const { return conn_; }

 private:
  int listen_ = -1;
  int conn_ = -1;
  uint16_t port_ = 0;
};

std::vector<uint8_t> Delimited(std::span<const uint8_t> payload) {
  std::vector<uint8_t> out(protocol::DelimitedMaxSize(payload.size()));
  out.resize(protocol::EncodeDelimited(payload, out));
  return out;
}

// Waits up to 1 s for the next received payload.
std::optional<std::vector<uint8_t>> ReceiveOne(TcpLink& link, MetaRx* rx) {
  const int64_t end = Now() + 1000 * kMs;
  while (Now() < end) {
    if (link.Receive(rx)) return std::vector<uint8_t>(rx->payload.begin(), rx->payload.end());
    link.WaitReadable(std::min(end, Now() + 10 * kMs));
  }
  return std::nullopt;
}

TEST(TcpLinkTest, ReassemblesFramesFedOneByteAtATime) {
  Peer peer;
  TcpLink link;
  const uint8_t hello[] = {1};
  ASSERT_TRUE(link.Send(peer.address(), hello));
  ASSERT_TRUE(peer.Accept(link));
  const std::vector<uint8_t> a = {0x0a, 0x03, 'a', 'b', 'c'};
  std::vector<uint8_t> b(300, 0x5c);  // a two-byte length prefix
  std::vector<uint8_t> stream = Delimited(a);
  const std::vector<uint8_t> fb = Delimited(b);
  stream.insert(stream.end(), fb.begin(), fb.end());
  MetaRx rx;
  for (size_t i = 0; i + 1 < stream.size(); ++i) {
    peer.Write(std::span<const uint8_t>(&stream[i], 1));
    if (i + 1 == Delimited(a).size()) {
      const auto got = ReceiveOne(link, &rx);
      ASSERT_TRUE(got.has_value());
      EXPECT_EQ(*got, a);
      EXPECT_EQ(rx.source_ipv4, INADDR_LOOPBACK);
      EXPECT_EQ(rx.source_port, peer.address().port);
      EXPECT_GT(rx.rx_ns, 0);
    } else {
      usleep(200);
      EXPECT_FALSE(link.Receive(&rx)) << "a frame reported before its last byte, at byte " << i;
    }
  }
  peer.Write(std::span<const uint8_t>(&stream.back(), 1));
  const auto got = ReceiveOne(link, &rx);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(*got, b);
  EXPECT_EQ(link.stats().received, 2u);
  EXPECT_EQ(link.stats().receive_errors, 0u);
}

TEST(TcpLinkTest, AnOversizeFrameIsSkippedAndABrokenPrefixClosesTheStream) {
  Peer peer;
  TcpLink::Options o;
  o.max_message_bytes = 1024;
  TcpLink link(o);
  const uint8_t hello[] = {1};
  ASSERT_TRUE(link.Send(peer.address(), hello));
  ASSERT_TRUE(peer.Accept(link));
  // 2000 bytes announced where 1024 are allowed: skipped whole, and the next frame is read.
  std::vector<uint8_t> stream = Delimited(std::vector<uint8_t>(2000, 7));
  const std::vector<uint8_t> next = {0x0a, 0x01, 'x'};
  const std::vector<uint8_t> fn = Delimited(next);
  stream.insert(stream.end(), fn.begin(), fn.end());
  peer.Write(stream);
  MetaRx rx;
  const auto got = ReceiveOne(link, &rx);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(*got, next);
  EXPECT_EQ(link.stats().receive_errors, 1u);
  EXPECT_TRUE(link.IsConnected(peer.address()));

  const uint8_t not_a_varint[] = {0xff, 0xff, 0xff, 0xff, 0xff, 1, 2, 3};
  peer.Write(not_a_varint);
  EXPECT_FALSE(ReceiveOne(link, &rx).has_value());
  EXPECT_EQ(link.tcp_stats().framing_errors, 1u);
  EXPECT_EQ(link.tcp_stats().disconnects, 1u);
  EXPECT_FALSE(link.IsConnected(peer.address()));
  // The peer sees the stream end.
  char byte;
  pollfd p{peer.fd(), POLLIN, 0};
  ASSERT_EQ(::poll(&p, 1, 1000), 1);
  ssize_t n = ::read(peer.fd(), &byte, 1);
  while (n > 0) n = ::read(peer.fd(), &byte, 1);  // the hello frame, then the end
  EXPECT_EQ(n, 0);
}

TEST(TcpLinkTest, ARefusedAddressIsRetriedOncePerReconnectPeriod) {
  MetaAddress nobody;
  {
    Peer gone;  // a port that was just free: nobody listens once it is closed
    nobody = gone.address();
  }
  TcpLink::Options o;
  o.reconnect_period_s = 0.1;
  TcpLink link(o);
  const uint8_t hello[] = {1};
  link.Send(nobody, hello);
  link.WaitReadable(Now() + 50 * kMs);
  EXPECT_EQ(link.tcp_stats().connects_started, 1u);
  EXPECT_EQ(link.tcp_stats().connect_failures, 1u);
  EXPECT_FALSE(link.IsConnected(nobody));
  // Within the period the send is refused at once, without another connect.
  EXPECT_FALSE(link.Send(nobody, hello));
  EXPECT_EQ(link.tcp_stats().connects_started, 1u);
  EXPECT_GE(link.stats().send_errors, 1u);
  usleep(120000);
  link.Send(nobody, hello);
  link.WaitReadable(Now() + 50 * kMs);
  EXPECT_EQ(link.tcp_stats().connects_started, 2u);
  EXPECT_EQ(link.tcp_stats().connect_failures, 2u);
}

TEST(TcpLinkTest, FlushDropsQueuedFramesButKeepsTheStreamFramed) {
  Peer peer;
  TcpLink link;
  const uint8_t hello[] = {0};
  ASSERT_TRUE(link.Send(peer.address(), hello));
  ASSERT_TRUE(peer.Accept(link));
  // The peer reads nothing: the kernel's buffers fill, then the link's own, then Send refuses.
  std::vector<uint8_t> payload(1000);
  uint32_t accepted = 0;
  for (uint32_t seq = 1; seq < 100000; ++seq) {
    std::memcpy(payload.data(), &seq, sizeof seq);
    std::fill(payload.begin() + 4, payload.end(), static_cast<uint8_t>(seq));
    if (!link.Send(peer.address(), payload)) break;
    accepted = seq;
  }
  ASSERT_GT(accepted, 0u);
  ASSERT_LT(accepted, 99999u) << "Send never refused: the peer's buffers did not fill";
  link.FlushQueues();
  // A frame after the flush: it must arrive whole right after the last frame kept.
  const uint32_t marker = 0xabcd1234;
  std::memcpy(payload.data(), &marker, sizeof marker);
  std::fill(payload.begin() + 4, payload.end(), static_cast<uint8_t>(marker));
  ASSERT_TRUE(link.Send(peer.address(), payload));
  // Now the peer reads all: every frame whole and in order, and the queued ones gone.
  ::shutdown(peer.fd(), SHUT_WR);
  protocol::DelimitedParser parser(2048);
  std::vector<uint8_t> buf(1 << 16);
  uint32_t expected = 0;  // the hello frame carries 0
  bool whole = true;
  bool marker_seen = false;
  for (;;) {
    link.WaitReadable(Now() + 1 * kMs);  // lets the link finish the frame it had begun
    pollfd p{peer.fd(), POLLIN, 0};
    if (::poll(&p, 1, 200) != 1) break;
    const ssize_t n = ::read(peer.fd(), buf.data(), buf.size());
    if (n <= 0) break;
    const uint8_t* at = buf.data();
    const uint8_t* end = at + n;
    while (at != end) {
      const auto [result, next] = parser.Consume(at, end);
      at = next;
      if (result == protocol::FrameResult::kInvalid) whole = false;
      if (result != protocol::FrameResult::kComplete) continue;
      const auto f = parser.payload();
      uint32_t seq = 0;
      std::memcpy(&seq, f.data(), std::min<size_t>(4, f.size()));
      if (expected == 0) seq = f[0];
      if (seq == marker) {
        marker_seen = true;
        for (size_t i = 4; i < f.size(); ++i) whole &= f[i] == static_cast<uint8_t>(seq);
        continue;
      }
      EXPECT_FALSE(marker_seen) << "a frame after the marker";
      EXPECT_EQ(seq, expected) << "frames out of order or torn";
      if (f.size() == 1000) {
        for (size_t i = 4; i < f.size(); ++i) whole &= f[i] == static_cast<uint8_t>(seq);
      }
      ++expected;
    }
  }
  EXPECT_TRUE(whole);
  EXPECT_TRUE(marker_seen);
  const uint32_t delivered = expected - 1;  // data frames, without the hello
  EXPECT_GT(delivered, 0u);
  EXPECT_LT(delivered, accepted) << "the frames still queued in the link were dropped";
  // The link's buffer holds 8 frames of 1000 bytes: at most that many were dropped.
  EXPECT_GE(delivered + 9, accepted);
}

TEST(TcpLinkTest, BadOptionsAreNamed) {
  TcpLink::Options o;
  o.connect_timeout_s = 0;
  EXPECT_THROW(
      {
        try {
          TcpLink link(o);
        } catch (const std::invalid_argument& e) {
          EXPECT_STREQ(e.what(), "tcp link: connect_timeout_s must be > 0");
          throw;
        }
      },
      std::invalid_argument);
  o = {};
  o.tx_buffer_bytes = 100;
  EXPECT_THROW(TcpLink link(o), std::invalid_argument);
}

}  // namespace
}  // namespace snake::drivers
