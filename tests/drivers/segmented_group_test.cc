// One snake on two chains: the emulator's 16 modules on two address blocks (7 + 9), each
// discovered and numbered as a segment over its own link, and the two groups cycled as one.
#include "snake/drivers/segmented_group.h"

#include <cmath>
#include <functional>

#include <gtest/gtest.h>

#include "sim_fixture.h"
#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"
#include "snake/drivers/tcp_link.h"
#include "snake/testing/limit_malloc.h"

namespace snake::drivers {
namespace {

using testing::RunningSim;
using testing::SimSlot;
using testing::SlotScenario;

constexpr int64_t kMs = 1000000;
constexpr int kFront = 7, kRear = 9, kAll = kFront + kRear;

int64_t Now() { return MonotonicClock::Instance().NowNs(); }

sim::v1::Scenario SplitScenario(const SimSlot& slot, bool tcp = false) {
  auto sc = SlotScenario(slot, kAll);
  sc.mutable_transports()->mutable_udp()->add_address_blocks(kFront);
  sc.mutable_transports()->mutable_udp()->add_address_blocks(kRear);
  sc.mutable_transports()->mutable_tcp()->set_enabled(tcp);
  return sc;
}

UdpLink::Options Loopback() {
  UdpLink::Options o;
  o.local_address = "127.0.0.1";
  return o;
}

// One segment: the addresses of its block, discovered and numbered in segment mode.
struct Segment {
  Registry registry;
  ChainOrder order;
};

Segment DiscoverSegment(MetaLink& link, const SimSlot& slot, int first_host, int count, uint16_t port) {
  DiscoveryOptions o;
  o.groups.clear();
  AddressRange r = ParseAddressRange(slot.first_address().substr(0, slot.first_address().rfind('.') + 1) +
                                     std::to_string(first_host) + "-" + std::to_string(first_host + count - 1));
  r.port = port;
  o.addresses = {r};
  o.expected_count = count;
  o.segment = true;
  const DiscoveryResult d = Discover(link, o);
  Segment s;
  s.order = RefreshRegistry(s.registry, d, count, true).order;
  EXPECT_TRUE(s.order.complete()) << d.Summary() << s.order.Summary();
  return s;
}

SegmentEnds Ends(const std::string& name, const ChainOrder& o) {
  return SegmentEnds{name, o.order.front(), o.order.back(), o.beyond_head, o.beyond_tail};
}

struct Loop {
  std::vector<JointCommand> commands = std::vector<JointCommand>(kAll);
  std::vector<JointFeedback> feedback = std::vector<JointFeedback>(kAll);
};

// Cycles at 100 Hz with a 20 ms deadline, module i commanded to target(i). Returns the cycles
// in which every module answered.
int RunCycles(GroupIo& g, Loop& loop, int cycles, const std::function<float(int)>& target) {
  int ok = 0;
  int64_t next = Now();
  for (int c = 0; c < cycles; ++c) {
    MonotonicClock::Instance().SleepUntilNs(next);
    const int64_t start = Now();
    for (int i = 0; i < kAll; ++i) {
      loop.commands[static_cast<size_t>(i)].position_rad = target(i);
      loop.commands[static_cast<size_t>(i)].expires_ns = start + 100 * kMs;
    }
    ok += g.Cycle(loop.commands, start + 20 * kMs, loop.feedback).status == CycleStatus::kOk;
    next += 10 * kMs;
  }
  return ok;
}

TEST(SegmentedGroupTest, TwoUdpChainsNumberAsSegmentsAndCycleAsOneSnake) {
  const SimSlot slot{28};
  RunningSim sim(SplitScenario(slot));
  const std::vector<uint32_t> truth = sim.TruthOrder();
  UdpLink front_link(Loopback()), rear_link(Loopback());
  const Segment front = DiscoverSegment(front_link, slot, 10, kFront, slot.module_port());
  const Segment rear = DiscoverSegment(rear_link, slot, 10 + kFront, kRear, slot.module_port());
  ASSERT_TRUE(front.order.complete() && rear.order.complete());
  // Each chain is its own part of the body, in physical order, and they join.
  EXPECT_EQ(front.order.order, std::vector<uint32_t>(truth.begin(), truth.begin() + kFront));
  EXPECT_EQ(rear.order.order, std::vector<uint32_t>(truth.begin() + kFront, truth.end()));
  EXPECT_EQ(SegmentJoins({Ends("front", front.order), Ends("rear", rear.order)}), "");
  EXPECT_NE(SegmentJoins({Ends("rear", rear.order), Ends("front", front.order)}), "");

  MetaGroup a(&front_link, MetaGroup::MembersFrom(front.registry));
  MetaGroup b(&rear_link, MetaGroup::MembersFrom(rear.registry));
  SegmentedGroup snake({&a, &b}, SegmentedGroup::Options{});
  ASSERT_EQ(snake.size(), kAll);
  EXPECT_EQ(snake.offset(1), kFront);
  Loop loop;
  // Module 3 (front) and module 11 (rear) to their own angles, every other joint at 0.
  const auto target = [](int i) { return i == 3 ? 0.3f : (i == 11 ? -0.25f : 0.0f); };
  const int ok = RunCycles(snake, loop, 150, target);
  EXPECT_GE(ok, 145);
  EXPECT_NEAR(loop.feedback[3].position_rad, 0.3, 0.03);
  EXPECT_NEAR(loop.feedback[11].position_rad, -0.25, 0.03);
  EXPECT_NEAR(loop.feedback[10].position_rad, 0.0, 0.03);
  // The snake's index 11 is the emulator's module 11: the rear chain's module 4.
  EXPECT_NEAR(sim.emulator().chain().module(11).firmware_status().position_command_rad, -0.25, 1e-6);
  EXPECT_NEAR(sim.emulator().chain().module(3).firmware_status().position_command_rad, 0.3, 1e-6);
  EXPECT_EQ(&snake.link_stats(11), &b.link_stats(4));
  EXPECT_EQ(snake.link_stats(11).requests, 150u);

  // Gains go to every module of both chains.
  GainsRequest g;
  g.position_kp_Nm_rad = 6.5f;
  ASSERT_TRUE(snake.SupportsGains());
  ASSERT_TRUE(snake.SetGains(g));
  EXPECT_EQ(snake.GainsPending(), kAll);
  RunCycles(snake, loop, 10, target);
  EXPECT_EQ(snake.GainsPending(), 0);
  for (const int i : {0, kFront - 1, kFront, kAll - 1}) {
    double kp = 0;
    sim.emulator().chain().module(i).WithConfig([&](vcan_sim::FirmwareConfig* c) { kp = c->position.kp; });
    EXPECT_NEAR(kp, 6.5, 1e-6) << i;
  }

  // Flush stops both chains until Resume.
  snake.Flush();
  EXPECT_EQ(snake.Cycle(loop.commands, Now() + 5 * kMs, loop.feedback).status, CycleStatus::kNotConfigured);
  snake.Resume();
  EXPECT_GE(RunCycles(snake, loop, 5, target), 4);
}

TEST(SegmentedGroupTest, AUdpAndATcpChainCollectTogetherWithoutAllocating) {
  const SimSlot slot{29};
  RunningSim sim(SplitScenario(slot, /*tcp=*/true));
  UdpLink front_link(Loopback());
  TcpLink rear_link(TcpLink::Options{});
  const Segment front = DiscoverSegment(front_link, slot, 10, kFront, slot.module_port());
  const Segment rear = DiscoverSegment(rear_link, slot, 10 + kFront, kRear, slot.tcp_port());
  ASSERT_TRUE(front.order.complete() && rear.order.complete());
  EXPECT_EQ(SegmentJoins({Ends("udp", front.order), Ends("tcp", rear.order)}), "");
  MetaGroup a(&front_link, MetaGroup::MembersFrom(front.registry));
  MetaGroup b(&rear_link, MetaGroup::MembersFrom(rear.registry));
  SegmentedGroup snake({&a, &b}, SegmentedGroup::Options{});
  Loop loop;
  RunCycles(snake, loop, 5, [](int) { return 0.0f; });  // warm: protobuf's buffers, the TCP streams
  long allocations = 0;
  int ok = 0;
  for (int c = 0; c < 50; ++c) {
    const int64_t now = Now();
    for (auto& cmd : loop.commands) {
      cmd.position_rad = 0.1f;
      cmd.expires_ns = now + 50 * kMs;
    }
    snake::testing::LimitMalloc guard;
    const CycleResult r = snake.Cycle(loop.commands, now + 10 * kMs, loop.feedback);
    allocations += guard.allocations();
    ok += r.status == CycleStatus::kOk && r.fresh == kAll;
    MonotonicClock::Instance().SleepUntilNs(now + 5 * kMs);
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_GE(ok, 45);
}

TEST(SegmentedGroupTest, ASilentChainLeavesTheOtherFreshAndIsCountedMissing) {
  const SimSlot slot{30};
  RunningSim sim(SplitScenario(slot));
  UdpLink front_link(Loopback()), rear_link(Loopback());
  const Segment front = DiscoverSegment(front_link, slot, 10, kFront, slot.module_port());
  const Segment rear = DiscoverSegment(rear_link, slot, 10 + kFront, kRear, slot.module_port());
  ASSERT_TRUE(front.order.complete() && rear.order.complete());
  MetaGroup a(&front_link, MetaGroup::MembersFrom(front.registry));
  // The rear chain's members on a port nobody serves: its modules never answer.
  std::vector<MetaMember> deaf = MetaGroup::MembersFrom(rear.registry);
  for (MetaMember& m : deaf) m.address.port = static_cast<uint16_t>(slot.module_port() + 7);
  MetaGroup b(&rear_link, deaf);
  SegmentedGroup snake({&a, &b}, SegmentedGroup::Options{});
  Loop loop;
  for (auto& cmd : loop.commands) cmd.expires_ns = Now() + 100 * kMs;
  CycleResult r;
  for (int c = 0; c < 3; ++c) r = snake.Cycle(loop.commands, Now() + 5 * kMs, loop.feedback);
  EXPECT_EQ(r.status, CycleStatus::kPartial);
  EXPECT_EQ(r.fresh, kFront);
  EXPECT_EQ(r.missing, kRear);
  EXPECT_TRUE(loop.feedback[0].fresh);
  EXPECT_FALSE(loop.feedback[kFront].fresh);
  EXPECT_EQ(loop.feedback[kAll - 1].missed_cycles, 3u);
  EXPECT_EQ(loop.feedback[kFront - 1].missed_cycles, 0u);
}

// A group with Cycle() only, for the construction check.
class CycleOnly final : public GroupIo {
 public:
  int size() const override { return 2; }
  CycleResult Cycle(std::span<const JointCommand>, int64_t, std::span<JointFeedback>) override { return {}; }
  void Flush() override {}
  void Resume() override {}
  const ModuleLinkStats& link_stats(int) const override { return stats_; }
  std::string name() const override { return "cycle-only"; }

 private:
  ModuleLinkStats stats_;
};

// A split-phase group of two modules for the composition checks: no gains, and a Begin that
// fails as a bus refusing every send would (its modules count as missed).
class FakeSegment final : public GroupIo {
 public:
  int size() const override { return 2; }
  CycleResult Cycle(std::span<const JointCommand>, int64_t, std::span<JointFeedback>) override { return {}; }
  bool SupportsSplitPhase() const override { return true; }
  CycleResult Begin(std::span<const JointCommand>, std::span<JointFeedback> feedback) override {
    CycleResult r;
    r.status = CycleStatus::kSendFailed;
    r.missing = 2;
    for (auto& f : feedback) {
      f.fresh = false;
      ++f.missed_cycles;
    }
    return r;
  }
  void Flush() override {}
  void Resume() override {}
  const ModuleLinkStats& link_stats(int) const override { return stats_; }
  std::string name() const override { return "fake"; }

 private:
  ModuleLinkStats stats_;
};

// A segment whose bus refuses every send while the other answers: the cycle is partial, and
// it says that a part of the transport failed (the daemon's bus state). A segment without
// gains makes the whole group refuse them: none of the others takes a set alone.
TEST(SegmentedGroupTest, ASegmentThatCannotSendIsReportedAndGainsGoToAllOrNone) {
  const SimSlot slot{31};
  RunningSim sim(SlotScenario(slot, 4));
  UdpLink link(Loopback());
  const Segment front = DiscoverSegment(link, slot, 10, 4, slot.module_port());
  ASSERT_TRUE(front.order.complete());
  MetaGroup a(&link, MetaGroup::MembersFrom(front.registry));
  FakeSegment b;
  SegmentedGroup snake({&a, &b}, SegmentedGroup::Options{});
  std::vector<JointCommand> cmd(6);
  std::vector<JointFeedback> fb(6);
  for (auto& c : cmd) c.expires_ns = Now() + 100 * kMs;
  CycleResult r;
  for (int c = 0; c < 3; ++c) r = snake.Cycle(cmd, Now() + 5 * kMs, fb);
  EXPECT_EQ(r.status, CycleStatus::kPartial);
  EXPECT_TRUE(r.any_send_failed);
  EXPECT_EQ(r.fresh, 4);
  EXPECT_EQ(r.missing, 2);
  EXPECT_EQ(fb[5].missed_cycles, 3u);
  // Every segment failing: the failures together, not only the first one's.
  FakeSegment c2;
  SegmentedGroup dead({&b, &c2}, SegmentedGroup::Options{});
  std::vector<JointCommand> cmd4(4);
  std::vector<JointFeedback> fb4(4);
  const CycleResult d = dead.Cycle(cmd4, Now() + 5 * kMs, fb4);
  EXPECT_EQ(d.status, CycleStatus::kSendFailed);
  EXPECT_EQ(d.missing, 4);
  EXPECT_TRUE(d.any_send_failed);
  // Gains: the fake cannot take them, so the group refuses and the UDP segment gets nothing.
  EXPECT_FALSE(snake.SupportsGains());
  GainsRequest g;
  g.position_kp_Nm_rad = 6.0f;
  EXPECT_FALSE(snake.SetGains(g));
  EXPECT_EQ(a.GainsPending(), 0);
  ASSERT_TRUE(a.SetGains(g));  // the segment alone would have taken it
  EXPECT_EQ(a.GainsPending(), 4);
}

TEST(SegmentedGroupTest, BadConstructionIsNamed) {
  const auto message = [](std::vector<GroupIo*> g, SegmentedGroup::Options o = {}) {
    try {
      SegmentedGroup s(std::move(g), o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message({}).find("no segments"), std::string::npos);
  EXPECT_NE(message({nullptr}).find("segment 0 is null"), std::string::npos);
  CycleOnly c;
  EXPECT_NE(message({&c}).find("segment 0 (cycle-only) has no split phase"), std::string::npos) << message({&c});
}

}  // namespace
}  // namespace snake::drivers
