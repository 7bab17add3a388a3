// SocketCAN on a real vcan interface (label vcan): SNAKE_VCAN, default vcan0; SNAKE_VCAN_FD names
// one with MTU 72 (default vcan1). The vcan suite (tests/vcan/run) runs them on this machine's
// vcan where the kernel has it, else in a VM; run by hand without vcan, each test is skipped.
#include "snake/drivers/socketcan_bus.h"

#include <linux/can.h>
#include <linux/can/error.h>
#include <unistd.h>

#include <cstdlib>

#include <gtest/gtest.h>

#include "snake/drivers/time_source.h"
#include "snake/testing/vcan.h"

namespace snake::drivers {
namespace {

using testing::VcanInterface;
#define REQUIRE_INTERFACE(name) SNAKE_REQUIRE_VCAN_INTERFACE(name)

SocketCanBus::Options On(const std::string& iface) {
  SocketCanBus::Options o;
  o.interface = iface;
  return o;
}

size_t PollFor(SocketCanBus& bus, std::vector<CanRxFrame>* got, size_t want, int64_t timeout_ns = 500000000) {
  const int64_t end = MonotonicClock::Instance().NowNs() + timeout_ns;
  std::array<CanRxFrame, 64> buf;
  while (got->size() < want && MonotonicClock::Instance().NowNs() < end) {
    const size_t n = bus.Poll(buf);
    got->insert(got->end(), buf.begin(), buf.begin() + static_cast<ptrdiff_t>(n));
    if (n == 0) usleep(200);
  }
  return got->size();
}

TEST(SocketCanBusTest, FramesArriveWithMonotonicReceiveTimes) {
  const std::string iface = VcanInterface("SNAKE_VCAN", "vcan0");
  REQUIRE_INTERFACE(iface);
  SocketCanBus a(On(iface)), b(On(iface));
  const int64_t before = MonotonicClock::Instance().NowNs();
  ASSERT_TRUE(a.TrySend(protocol::MakeCanFrame(0x181, {1, 2, 3, 4, 5, 6, 7, 8})));
  std::vector<CanRxFrame> got;
  ASSERT_EQ(PollFor(b, &got, 1), 1u);
  const int64_t after = MonotonicClock::Instance().NowNs();
  EXPECT_EQ(protocol::FormatCanFrame(got[0].frame), "181#0102030405060708");
  EXPECT_GE(got[0].timestamp_ns, before - 1000000);
  EXPECT_LE(got[0].timestamp_ns, after + 1000000);
  EXPECT_EQ(a.stats().tx_frames, 1u);
  EXPECT_EQ(b.stats().rx_frames, 1u);
}

TEST(SocketCanBusTest, KernelFiltersPassOnlyMatchingIdentifiers) {
  const std::string iface = VcanInterface("SNAKE_VCAN", "vcan0");
  REQUIRE_INTERFACE(iface);
  SocketCanBus::Options o = On(iface);
  o.filters = {{0x180, 0x780}};  // TPDO1 of every node
  SocketCanBus a(On(iface)), b(o);
  for (uint32_t id : {0x181u, 0x201u, 0x185u, 0x701u}) ASSERT_TRUE(a.TrySend(protocol::MakeCanFrame(id, {0})));
  std::vector<CanRxFrame> got;
  PollFor(b, &got, 2);
  usleep(20000);
  PollFor(b, &got, 3, 20000000);  // nothing more may come
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].frame.id(), 0x181u);
  EXPECT_EQ(got[1].frame.id(), 0x185u);
}

TEST(SocketCanBusTest, KernelDropsAreCountedWithRxqOvfl) {
  const std::string iface = VcanInterface("SNAKE_VCAN", "vcan0");
  REQUIRE_INTERFACE(iface);
  SocketCanBus::Options small = On(iface);
  small.receive_buffer_bytes = 0;  // the kernel minimum: a handful of frames
  SocketCanBus a(On(iface)), b(small);
  const auto send = [&](int i) {
    // vcan delivers at once; retry when our own short send queue is momentarily full.
    for (int k = 0; k < 100; ++k) {
      if (a.TrySend(protocol::MakeCanFrame(0x100, {static_cast<uint8_t>(i)}))) return 1;
      usleep(50);
    }
    return 0;
  };
  int sent = 0;
  for (int i = 0; i < 2000; ++i) sent += send(i);
  std::vector<CanRxFrame> got;
  PollFor(b, &got, 2000, 100000000);
  // The kernel stamps its cumulative drop count on each frame it queues, so the count shows up
  // with the first frame received after the drops.
  sent += send(0);
  PollFor(b, &got, got.size() + 1, 100000000);
  const CanBusStats s = b.stats();
  EXPECT_GT(s.rx_dropped, 0u);
  EXPECT_EQ(got.size() + s.rx_dropped, static_cast<size_t>(sent));
}

TEST(SocketCanBusTest, ErrorFramesDriveTheBusStateAndAreNotDelivered) {
  const std::string iface = VcanInterface("SNAKE_VCAN", "vcan0");
  REQUIRE_INTERFACE(iface);
  SocketCanBus a(On(iface)), b(On(iface));
  // vcan passes error frames written by a raw socket: stand in for a controller's reports.
  protocol::CanFrame busoff;
  busoff.can_id = CAN_ERR_FLAG | CAN_ERR_BUSOFF;
  busoff.len = CAN_ERR_DLC;
  protocol::CanFrame restarted = busoff;
  restarted.can_id = CAN_ERR_FLAG | CAN_ERR_RESTARTED;
  ASSERT_TRUE(a.TrySend(busoff));
  ASSERT_TRUE(a.TrySend(protocol::MakeCanFrame(0x701, {5})));
  std::vector<CanRxFrame> got;
  PollFor(b, &got, 1);
  usleep(10000);
  PollFor(b, &got, 2, 10000000);
  ASSERT_EQ(got.size(), 1u);  // the heartbeat; the error frame went to the state machine
  EXPECT_EQ(got[0].frame.id(), 0x701u);
  EXPECT_EQ(b.stats().state, CanBusState::kBusOff);
  EXPECT_EQ(b.stats().bus_offs, 1u);
  ASSERT_TRUE(a.TrySend(restarted));
  usleep(10000);
  PollFor(b, &got, 2, 10000000);
  EXPECT_EQ(b.stats().state, CanBusState::kErrorActive);
  EXPECT_EQ(b.stats().restarts, 1u);
}

TEST(SocketCanBusTest, CanFdIsOptInAndNeedsAnFdInterface) {
  const std::string iface = VcanInterface("SNAKE_VCAN", "vcan0");
  REQUIRE_INTERFACE(iface);
  SocketCanBus::Options o = On(iface);
  o.fd = true;
  try {
    SocketCanBus bus(o);
    GTEST_SKIP() << iface << " is an FD interface; the classic-interface check needs MTU 16";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("CAN FD asked for, but the interface's MTU is 16"), std::string::npos) << e.what();
  }
  const std::string fd_iface = VcanInterface("SNAKE_VCAN_FD", "vcan1");
  REQUIRE_INTERFACE(fd_iface);
  o.interface = fd_iface;
  SocketCanBus a(o), b(o);
  protocol::CanFdFrame small{};
  small.can_id = 0x181;
  small.len = 8;
  small.data[0] = 0xaa;
  protocol::CanFdFrame big = small;
  big.len = 64;
  ASSERT_TRUE(a.TrySendFd(big));
  ASSERT_TRUE(a.TrySendFd(small));
  std::vector<CanRxFrame> got;
  PollFor(b, &got, 1);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].frame.len, 8);
  EXPECT_EQ(got[0].frame.data[0], 0xaa);
  EXPECT_EQ(b.fd_frames_skipped(), 1u);  // the 64-byte frame: counted, not delivered
}

TEST(SocketCanBusTest, MissingInterfaceIsNamed) {
  std::string why;
  if (!SocketCanBus::KernelSupportsCan(&why)) {
    // Without AF_CAN the constructor still names the interface and the reason.
    try {
      SocketCanBus bus(On("vcan9"));
      FAIL();
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("socketcan: interface 'vcan9': cannot open a raw CAN socket"), std::string::npos)
          << e.what();
    }
    return;
  }
  try {
    SocketCanBus bus(On("nosuchcan7"));
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("socketcan: interface 'nosuchcan7': no such interface"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace snake::drivers
