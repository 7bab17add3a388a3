// Every transport answers a client built from the protocol codecs alone (plain sockets, no
// daemon code), and the same message on each gives the same reply (T25).
#include "snake/vcan_sim/transports.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "snake/drivers/socketcan_bus.h"
#include "snake/protocol/lss.h"
#include "snake/testing/vcan.h"
#include "snake/vcan_sim/clients.h"
#include "snake/vcan_sim/emulator.h"

namespace snake::vcan_sim {
namespace {

using clients::Bytes;

Bytes Payload(const std::string& text) {
  Bytes out(protocol::kMaxMetaBytes);
  out.resize(protocol::EncodeMeta(protocol::ParseMetaText(text), out).size);
  return out;
}

v1::MetaMessage Decode(const Bytes& b) {
  v1::MetaMessage m;
  EXPECT_TRUE(protocol::DecodeMeta(b, &m).ok());
  return m;
}

// Each test gets its own addresses and ports: ctest runs tests in parallel processes.
sim::v1::Scenario Scenario(int slot, int modules = 4) {
  sim::v1::Scenario s;
  s.set_modules(static_cast<uint32_t>(modules));
  s.set_seed(5);
  s.set_realtime(false);
  auto* udp = s.mutable_transports()->mutable_udp();
  udp->set_first_address("127.0." + std::to_string(100 + slot) + ".10");
  udp->set_port(static_cast<uint32_t>(27100 + 10 * slot));
  udp->set_discovery_port(static_cast<uint32_t>(27101 + 10 * slot));
  s.mutable_transports()->mutable_tcp()->set_port(static_cast<uint32_t>(27102 + 10 * slot));
  return s;
}

using clients::Dotted;
using clients::SerialClient;
using clients::TcpClient;
using clients::UdpClient;

TEST(UdpTransportTest, EachModuleAnswersOnItsOwnAddress) {
  auto s = Scenario(1);
  s.mutable_transports()->mutable_udp()->set_enabled(true);
  Emulator emu(s);
  UdpClient client;
  for (int i = 0; i < emu.chain().size(); ++i) {
    const ModuleIdentity& id = emu.chain().module(i).identity();
    client.Send(Dotted(id.ipv4), 27110, Payload("header { sequence: 7 } request { info: true feedback: true }"));
    uint32_t from = 0;
    const Bytes reply = client.Receive(2000, &from);
    ASSERT_FALSE(reply.empty()) << "module " << i;
    const v1::MetaMessage m = Decode(reply);
    EXPECT_EQ(m.info().identity().serial(), id.serial);
    EXPECT_EQ(m.header().ack_sequence(), 7u);
    EXPECT_EQ(from, id.ipv4);
    EXPECT_TRUE(m.has_feedback());
  }
  // A command over UDP is applied at the next tick.
  const ModuleIdentity& id0 = emu.chain().module(0).identity();
  client.Send(Dotted(id0.ipv4), 27110, Payload("command { torque_nm: 0.25 }"));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  emu.Tick();
  EXPECT_NEAR(emu.chain().module(0).firmware_status().torque_command_Nm, 0.25, 1e-6);
  EXPECT_GE(emu.udp()->stats().received, 5u);
}

// io_busy_poll (real time only): the spinning I/O thread answers like the sleeping one and
// stops when the emulator goes away.
TEST(UdpTransportTest, BusyPollingIoThreadAnswersAndStops) {
  auto s = Scenario(10);
  s.set_realtime(true);
  s.mutable_transports()->mutable_udp()->set_enabled(true);
  s.mutable_transports()->set_io_busy_poll(true);
  auto emu = std::make_unique<Emulator>(s);
  UdpClient client;
  for (int round = 0; round < 3; ++round) {
    for (int i = 0; i < emu->chain().size(); ++i) {
      const ModuleIdentity& id = emu->chain().module(i).identity();
      client.Send(Dotted(id.ipv4), 27200, Payload("header { sequence: 9 } request { feedback: true }"));
      uint32_t from = 0;
      const Bytes reply = client.Receive(2000, &from);
      ASSERT_FALSE(reply.empty()) << "module " << i;
      EXPECT_EQ(Decode(reply).header().ack_sequence(), 9u);
      EXPECT_EQ(from, id.ipv4);
    }
  }
  emu.reset();  // joins the spinning thread
}

TEST(UdpTransportTest, DiscoveryByMulticastReachesEveryModule) {
  auto s = Scenario(2, 8);
  s.mutable_transports()->mutable_udp()->set_enabled(true);
  Emulator emu(s);
  if (!emu.udp()->discovery_warning().empty()) GTEST_SKIP() << emu.udp()->discovery_warning();
  UdpClient client;
  client.Send("239.255.83.78", 27121, Payload("request { info: true }"));
  std::set<uint32_t> serials, sources;
  for (int i = 0; i < 8; ++i) {
    uint32_t from = 0;
    const Bytes reply = client.Receive(2000, &from);
    ASSERT_FALSE(reply.empty()) << "only " << i << " of 8 modules answered";
    serials.insert(Decode(reply).info().identity().serial());
    sources.insert(from);
  }
  EXPECT_EQ(serials.size(), 8u);
  EXPECT_EQ(sources.size(), 8u);  // every module from its own address
}

TEST(UdpTransportTest, InjectedLossDropsReplies) {
  auto s = Scenario(3, 1);
  s.mutable_transports()->mutable_udp()->set_enabled(true);
  s.mutable_transports()->mutable_udp()->mutable_to_host()->set_loss(0.5);
  Emulator emu(s);
  UdpClient client;
  const std::string ip = Dotted(emu.chain().module(0).identity().ipv4);
  int got = 0;
  for (int i = 0; i < 200; ++i) {
    client.Send(ip, 27130, Payload("request { feedback: true }"));
    got += !client.Receive(20).empty();
  }
  EXPECT_NEAR(got / 200.0, 0.5, 0.12);
  EXPECT_GT(emu.udp()->stats().lost, 50u);
}

TEST(UdpTransportTest, InjectedDelayHoldsReplies) {
  auto s = Scenario(9, 1);
  s.mutable_transports()->mutable_udp()->set_enabled(true);
  s.mutable_transports()->mutable_udp()->mutable_to_host()->set_delay_ms(50);
  Emulator emu(s);
  UdpClient client;
  const std::string ip = Dotted(emu.chain().module(0).identity().ipv4);
  const auto t0 = std::chrono::steady_clock::now();
  client.Send(ip, 27190, Payload("request { feedback: true }"));
  EXPECT_TRUE(client.Receive(30).empty());  // not yet
  ASSERT_FALSE(client.Receive(2000).empty());
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(waited, 0.049);
  EXPECT_LT(waited, 0.5);
}

TEST(TcpTransportTest, DelimitedRequestsOnEachModule) {
  auto s = Scenario(4);
  s.mutable_transports()->mutable_tcp()->set_enabled(true);
  Emulator emu(s);
  for (int i = 0; i < emu.chain().size(); ++i) {
    const ModuleIdentity& id = emu.chain().module(i).identity();
    TcpClient c(Dotted(id.ipv4), 27142);
    ASSERT_TRUE(c.connected());
    c.Send(Payload("header { sequence: 3 } request { info: true }"));
    c.Send(Payload("header { sequence: 4 } request { feedback: true }"));
    const v1::MetaMessage a = Decode(c.Receive(2000));
    const v1::MetaMessage b = Decode(c.Receive(2000));
    EXPECT_EQ(a.info().identity().serial(), id.serial);
    EXPECT_EQ(a.header().ack_sequence(), 3u);
    EXPECT_EQ(b.header().ack_sequence(), 4u);
    EXPECT_TRUE(b.has_feedback());
  }
}

void RunFor(Emulator* emu, double seconds) {
  const double end = emu->chain().time_s() + seconds;
  while (emu->chain().time_s() < end) {
    emu->Tick();
    std::this_thread::sleep_for(std::chrono::microseconds(200));  // let the I/O thread run
  }
}

TEST(SerialTransportTest, PtyReachesEveryModuleThroughTheTail) {
  auto s = Scenario(5, 6);
  const std::string link = ::testing::TempDir() + "snake-sim-test.tty";
  s.mutable_transports()->mutable_serial()->set_enabled(true);
  s.mutable_transports()->mutable_serial()->set_link(link);
  Emulator emu(s);
  SerialClient client(link);
  ASSERT_TRUE(client.ok());
  RunFor(&emu, 0.05);
  client.Send(Payload("header { sequence: 9 destination_serial: 0xffffffff } request { info: true }"));
  std::vector<Bytes> replies;
  for (int i = 0; i < 400 && replies.size() < 6; ++i) {
    RunFor(&emu, 0.001);
    for (Bytes& b : client.Receive()) replies.push_back(std::move(b));
  }
  ASSERT_EQ(replies.size(), 6u);
  std::set<uint32_t> serials;
  for (const Bytes& b : replies) serials.insert(Decode(b).info().identity().serial());
  EXPECT_EQ(serials.size(), 6u);
}

TEST(CanHubTransportTest, ClientOnTheUnixSocketTalksToTheModules) {
  auto s = Scenario(6, 3);
  const std::string path = ::testing::TempDir() + "snake-sim-test-can.sock";
  s.mutable_transports()->mutable_can()->set_mode("hub");
  s.mutable_transports()->mutable_can()->set_hub_path(path);
  Emulator emu(s);
  UnixCanClient client(path);
  for (int i = 0; i < 50 && emu.can_hub()->clients() == 0; ++i) RunFor(&emu, 0.001);
  ASSERT_EQ(emu.can_hub()->clients(), 1u);
  ASSERT_TRUE(client.TrySend(protocol::lss::Fastscan(0, protocol::lss::kFastscanReset, 0, 0)));
  std::vector<drivers::CanRxFrame> rx(16);
  size_t n = 0;
  for (int i = 0; i < 200 && n == 0; ++i) {
    RunFor(&emu, 0.001);
    n = client.Poll(rx);
  }
  ASSERT_EQ(n, 1u);  // three identical answers merge on the bus
  EXPECT_EQ(protocol::FormatCanFrame(rx[0].frame), "7e4#4f00000000000000");
  EXPECT_THROW(UnixCanClient(::testing::TempDir() + "no-such-hub.sock"), std::runtime_error);
}

TEST(SocketCanTransportTest, ModulesOnAVcanInterface) {
  // Also run by the vcan suite (tests/vcan/CMakeLists.txt), where a missing vcan0 fails.
  SNAKE_REQUIRE_VCAN_INTERFACE("vcan0");
  auto s = Scenario(7, 2);
  s.mutable_transports()->mutable_can()->set_mode("socketcan");
  s.mutable_transports()->mutable_can()->set_interface("vcan0");
  std::unique_ptr<Emulator> emu;
  try {
    emu = std::make_unique<Emulator>(s);
  } catch (const std::runtime_error& e) {
    GTEST_SKIP() << e.what();
  }
  drivers::SocketCanBus::Options client_options;
  client_options.interface = "vcan0";
  drivers::SocketCanBus client(client_options);
  ASSERT_TRUE(client.TrySend(protocol::lss::Fastscan(0, protocol::lss::kFastscanReset, 0, 0)));
  std::vector<drivers::CanRxFrame> rx(16);
  size_t n = 0;
  for (int i = 0; i < 200 && n == 0; ++i) {
    RunFor(emu.get(), 0.001);
    n = client.Poll(rx);
  }
  ASSERT_GE(n, 1u);
  EXPECT_EQ(rx[0].frame.id(), 0x7e4u);
}

// T25: the same serialized message over UDP, TCP and the serial link leaves identical modules
// (three emulators, one seed) in the same state and gives the same reply payload, but for the
// routing field the serial chain adds.
TEST(TransportEquivalenceTest, SameMessageSameStateSameReplyT25) {
  const Bytes request = Payload(
      "header { sequence: 11 host_tx_time_us: 5 } command { gains { torque { kp: 0.6 } } command_lifetime_ms: 400 } "
      "request { info: true }");
  std::vector<Bytes> replies;
  std::vector<FirmwareConfig> configs;
  // UDP
  {
    auto s = Scenario(8, 1);
    s.mutable_transports()->mutable_udp()->set_enabled(true);
    Emulator emu(s);
    UdpClient c;
    c.Send(Dotted(emu.chain().module(0).identity().ipv4), 27180, request);
    replies.push_back(c.Receive(2000));
    emu.Tick();
    configs.push_back(emu.chain().module(0).firmware()->config());
  }
  // TCP
  {
    auto s = Scenario(8, 1);
    s.mutable_transports()->mutable_tcp()->set_enabled(true);
    s.mutable_transports()->mutable_tcp()->set_port(27183);
    Emulator emu(s);
    TcpClient c(Dotted(emu.chain().module(0).identity().ipv4), 27183);
    c.Send(request);
    replies.push_back(c.Receive(2000));
    emu.Tick();
    configs.push_back(emu.chain().module(0).firmware()->config());
  }
  // Serial (the frame reaches the module at a later simulated time; the reply must not differ
  // in anything but routing, so the emulator's clock is compared through the payload too).
  {
    auto s = Scenario(8, 1);
    const std::string link = ::testing::TempDir() + "snake-sim-t25.tty";
    s.mutable_transports()->mutable_serial()->set_enabled(true);
    s.mutable_transports()->mutable_serial()->set_link(link);
    Emulator emu(s);
    SerialClient c(link);
    c.Send(request);
    std::vector<Bytes> got;
    for (int i = 0; i < 200 && got.empty(); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      emu.Tick();
      got = c.Receive();
    }
    ASSERT_EQ(got.size(), 1u);
    replies.push_back(got[0]);
    emu.Tick();
    configs.push_back(emu.chain().module(0).firmware()->config());
  }
  ASSERT_EQ(replies.size(), 3u);
  std::vector<v1::MetaMessage> m;
  for (const Bytes& b : replies) {
    ASSERT_FALSE(b.empty());
    m.push_back(Decode(b));
  }
  // Times differ by when each transport delivered; the module's answer otherwise matches.
  for (auto& msg : m) {
    msg.mutable_header()->clear_source_serial();
    msg.mutable_header()->clear_module_rx_time_us();
    msg.mutable_header()->clear_module_tx_time_us();
    msg.mutable_info()->clear_uptime_ms();
  }
  EXPECT_EQ(m[0].SerializeAsString(), m[1].SerializeAsString());
  EXPECT_EQ(m[0].SerializeAsString(), m[2].SerializeAsString());
  for (const FirmwareConfig& c : configs) {
    EXPECT_FLOAT_EQ(static_cast<float>(c.torque.kp), 0.6f);
    EXPECT_EQ(c.command_lifetime_ms, 400u);
  }
}

}  // namespace
}  // namespace snake::vcan_sim
