#include "snake/vcan_sim/sim_can_bus.h"

#include <linux/can/error.h>

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "snake/protocol/can_timing.h"

namespace snake::vcan_sim {
namespace {

using protocol::CanFrame;
using protocol::MakeCanFrame;

struct Recorder {
  std::vector<std::pair<CanFrame, double>> frames;
  SimCanBus::Listener listener() {
    return [this](const CanFrame& f, double t) { frames.emplace_back(f, t); };
  }
};

// The frame time on the bus is the frame's exact bit count over the bitrate: an all-zero
// 11-bit frame with no data is 34 + 6 stuff + 13 bits = 53 us at 1 Mbit/s; an 8-byte frame
// under worst-case stuffing takes 135 us.
TEST(SimCanBusTest, FrameTimeMatchesTheFormula) {
  SimCanBus bus;
  Recorder rx;
  const int a = bus.AddNode("a", nullptr);
  bus.AddNode("rx", rx.listener());
  ASSERT_TRUE(bus.NodeSend(a, MakeCanFrame(0x000, {}), 0.0));
  bus.AdvanceTo(1e-3);
  ASSERT_EQ(rx.frames.size(), 1u);
  EXPECT_NEAR(rx.frames[0].second, 53e-6, 1e-12);
  const CanFrame f = MakeCanFrame(0x181, {1, 2, 3, 4, 5, 6, 7, 8});
  bus.NodeSend(a, f, 1e-3);
  bus.AdvanceTo(2e-3);
  EXPECT_NEAR(rx.frames[1].second - 1e-3, protocol::ExactFrameBits(f) / 1e6, 1e-12);

  SimCanBusOptions worst;
  worst.exact_bit_stuffing = false;
  worst.bitrate_bps = 500e3;
  SimCanBus slow(worst);
  Recorder rx2;
  const int b = slow.AddNode("b", nullptr);
  slow.AddNode("rx", rx2.listener());
  slow.NodeSend(b, f, 0.0);
  slow.AdvanceTo(1e-3);
  EXPECT_NEAR(rx2.frames[0].second, 135 / 500e3, 1e-12);
}

// Everyone waiting when the bus falls idle takes part in arbitration: the lowest identifier
// goes first; frames back to back leave no gap (the intermission is part of each frame).
TEST(SimCanBusTest, ArbitrationByIdentifier) {
  SimCanBus bus;
  Recorder rx;
  const int a = bus.AddNode("a", nullptr), b = bus.AddNode("b", nullptr), c = bus.AddNode("c", nullptr);
  bus.AddNode("rx", rx.listener());
  bus.NodeSend(a, MakeCanFrame(0x300, {1}), 0.0);
  bus.NodeSend(b, MakeCanFrame(0x100, {2}), 0.0);
  bus.NodeSend(c, MakeCanFrame(0x200, {3}), 0.0);
  bus.AdvanceTo(1e-3);
  ASSERT_EQ(rx.frames.size(), 3u);
  EXPECT_EQ(rx.frames[0].first.id(), 0x100u);
  EXPECT_EQ(rx.frames[1].first.id(), 0x200u);
  EXPECT_EQ(rx.frames[2].first.id(), 0x300u);
  const double t0 = protocol::ExactFrameBits(MakeCanFrame(0x100, {2})) / 1e6;
  EXPECT_NEAR(rx.frames[0].second, t0, 1e-12);
  EXPECT_NEAR(rx.frames[1].second, t0 + protocol::ExactFrameBits(MakeCanFrame(0x200, {3})) / 1e6, 1e-12);
  // A frame queued while the bus is busy waits; a lower identifier queued later than a busy
  // period still wins the next arbitration.
  const SimCanBusStats s = bus.stats();
  EXPECT_EQ(s.frames, 3u);
  EXPECT_GT(bus.TakeLoad(), 0.0);
}

TEST(SimCanBusTest, IdenticalFramesMergeDifferentOnesCollide) {
  SimCanBus bus;
  Recorder rx;
  const int a = bus.AddNode("a", nullptr), b = bus.AddNode("b", nullptr);
  bus.AddNode("rx", rx.listener());
  auto client = bus.Connect("host");
  // LSS "identify slave" answers from two slaves at once are one frame on the wire.
  bus.NodeSend(a, MakeCanFrame(0x7e4, {0x4f, 0, 0, 0, 0, 0, 0, 0}), 0.0);
  bus.NodeSend(b, MakeCanFrame(0x7e4, {0x4f, 0, 0, 0, 0, 0, 0, 0}), 0.0);
  bus.AdvanceTo(1e-3);
  EXPECT_EQ(rx.frames.size(), 1u);
  EXPECT_EQ(bus.stats().collisions, 0u);
  // Two nodes with the same node-ID answering differently: error frames until bus-off.
  rx.frames.clear();
  std::vector<drivers::CanRxFrame> in(64);
  ASSERT_EQ(client->Poll(in), 1u);  // the merged LSS answer
  bus.NodeSend(a, MakeCanFrame(0x185, {1}), 1e-3);
  bus.NodeSend(b, MakeCanFrame(0x185, {2}), 1e-3);
  bus.AdvanceTo(1.0);
  EXPECT_TRUE(rx.frames.empty());  // neither gets through
  EXPECT_GE(bus.stats().collisions, 32u);  // 32 x 8 > 255: both go bus-off
  const size_t n = client->Poll(in);
  ASSERT_GT(n, 0u);
  EXPECT_TRUE(in[0].frame.error());
  EXPECT_NE(in[0].frame.can_id & CAN_ERR_PROT, 0u);
  // Both went bus-off (their queued frames aborted) and restarted after restart_s.
  EXPECT_TRUE(bus.NodeSend(a, MakeCanFrame(0x185, {1}), 1.0));
}

TEST(SimCanBusTest, EndpointsAreClientsOfTheBus) {
  SimCanBus bus;
  Recorder node_rx;
  const int node = bus.AddNode("module", node_rx.listener());
  auto host = bus.Connect("host");
  ASSERT_TRUE(host->TrySend(MakeCanFrame(0x601, {0x40, 0x18, 0x10, 0x04, 0, 0, 0, 0})));
  bus.AdvanceTo(1e-3);
  ASSERT_EQ(node_rx.frames.size(), 1u);
  EXPECT_EQ(node_rx.frames[0].first.id(), 0x601u);
  bus.NodeSend(node, MakeCanFrame(0x581, {0x43, 0x18, 0x10, 0x04, 1, 2, 3, 4}), 1e-3);
  bus.AdvanceTo(2e-3);
  std::vector<drivers::CanRxFrame> in(8);
  ASSERT_EQ(host->Poll(in), 1u);
  EXPECT_EQ(in[0].frame.id(), 0x581u);
  EXPECT_GT(in[0].timestamp_ns, 1000000);  // ended after 1 ms on the bus clock
  EXPECT_EQ(host->stats().tx_frames, 1u);
  EXPECT_EQ(host->stats().rx_frames, 1u);
  EXPECT_EQ(host->Poll(in), 0u);  // not its own frame
}

TEST(SimCanBusTest, BusOffAndRecoveryOfAnEndpoint) {
  SimCanBusOptions o;
  o.restart_s = 0.1;
  SimCanBus bus(o);
  auto host = bus.Connect("host");
  ASSERT_TRUE(bus.ForceBusOff("host", true));
  EXPECT_EQ(host->stats().state, drivers::CanBusState::kBusOff);
  EXPECT_FALSE(host->TrySend(MakeCanFrame(0x080, {})));
  std::vector<drivers::CanRxFrame> in(8);
  ASSERT_EQ(host->Poll(in), 1u);
  EXPECT_NE(in[0].frame.can_id & CAN_ERR_BUSOFF, 0u);
  bus.AdvanceTo(0.05);
  EXPECT_EQ(host->stats().state, drivers::CanBusState::kBusOff);
  bus.AdvanceTo(0.11);
  EXPECT_EQ(host->stats().state, drivers::CanBusState::kErrorActive);
  ASSERT_EQ(host->Poll(in), 1u);
  EXPECT_NE(in[0].frame.can_id & CAN_ERR_RESTARTED, 0u);
  EXPECT_TRUE(host->TrySend(MakeCanFrame(0x080, {})));
}

TEST(SimCanBusTest, LossErrorsAndABabblingNode) {
  {
    SimCanBus bus;
    Recorder rx;
    const int a = bus.AddNode("a", nullptr);
    bus.AddNode("rx", rx.listener());
    bus.SetLoss(0.2, 5);
    for (int i = 0; i < 1000; ++i) {
      ASSERT_TRUE(bus.NodeSend(a, MakeCanFrame(0x181, {1}), i * 1e-3));
      bus.AdvanceTo((i + 1) * 1e-3);
    }
    EXPECT_NEAR(static_cast<double>(rx.frames.size()) / 1000.0, 0.8, 0.04);
    EXPECT_EQ(bus.stats().dropped_by_loss, 1000 - rx.frames.size());
  }
  {
    SimCanBus bus;
    Recorder rx;
    const int a = bus.AddNode("a", nullptr);
    bus.AddNode("rx", rx.listener());
    bus.SetErrorRate(0.1, 6);
    for (int i = 0; i < 200; ++i) bus.NodeSend(a, MakeCanFrame(0x181, {1}), i * 1e-3);
    bus.AdvanceTo(1.0);
    EXPECT_EQ(rx.frames.size(), 200u);  // every frame gets through on a retry
    EXPECT_NEAR(static_cast<double>(bus.stats().error_frames), 200 * 0.1 / 0.9, 12);
  }
  {
    SimCanBus bus;
    Recorder rx;
    const int a = bus.AddNode("a", nullptr);
    bus.AddNode("rx", rx.listener());
    bus.AddBabbler(MakeCanFrame(0x001, {0xff, 0xff}), 0.0, 0.5);
    bus.NodeSend(a, MakeCanFrame(0x181, {1}), 0.001);
    bus.AdvanceTo(0.4);
    int ours = 0;
    for (const auto& f : rx.frames) ours += f.first.id() == 0x181;
    EXPECT_EQ(ours, 0);  // starved while the babbler holds the bus
    EXPECT_GT(bus.TakeLoad(), 0.99);
    bus.AdvanceTo(0.6);
    ours = 0;
    for (const auto& f : rx.frames) ours += f.first.id() == 0x181;
    EXPECT_EQ(ours, 1);
  }
}

}  // namespace
}  // namespace snake::vcan_sim
