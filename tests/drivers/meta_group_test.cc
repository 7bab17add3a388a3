// Cyclic group I/O over UDP and the serial chain, in closed loop against the emulator.
#include "snake/drivers/meta_group.h"

#include <time.h>

#include <cmath>
#include <functional>

#include <gtest/gtest.h>

#include "sim_fixture.h"
#include "snake/drivers/discovery.h"
#include "snake/testing/limit_malloc.h"

namespace snake::drivers {
namespace {

using testing::RunningSim;
using testing::SimSlot;
using testing::SlotScenario;

constexpr int64_t kMs = 1000000;

int64_t Now() { return MonotonicClock::Instance().NowNs(); }

// Discovers and numbers the chain, returning the registry (asserts success).
Registry NumberedChain(MetaLink& link, const SimSlot& slot, int n, bool routed = false) {
  DiscoveryOptions o;
  if (!routed) {
    o.groups.clear();
    AddressRange r = ParseAddressRange(slot.first_address() + "-" + std::to_string(10 + n - 1));
    r.port = slot.module_port();
    o.addresses = {r};
  }
  o.expected_count = n;
  const DiscoveryResult d = Discover(link, o);
  EXPECT_TRUE(d.order.complete()) << d.Summary();
  Registry reg;
  for (const ModuleRecord& m : d.modules) reg.Update(m);
  EXPECT_TRUE(reg.Number(n).complete());
  return reg;
}

UdpLink::Options Loopback() {
  UdpLink::Options o;
  o.local_address = "127.0.0.1";
  return o;
}

struct Loop {
  std::vector<JointCommand> commands;
  std::vector<JointFeedback> feedback;
  explicit Loop(int n) : commands(static_cast<size_t>(n)), feedback(static_cast<size_t>(n)) {}
};

// Runs `cycles` cycles at `period_ns`, each with `deadline_ns` after its start. Returns the
// results.
std::vector<CycleResult> RunCycles(GroupIo& g, Loop& loop, int cycles, int64_t period_ns, int64_t deadline_ns,
                             const std::function<void(Loop&, int64_t)>& fill = {}) {
  std::vector<CycleResult> out;
  int64_t next = Now();
  for (int c = 0; c < cycles; ++c) {
    MonotonicClock::Instance().SleepUntilNs(next);
    const int64_t start = Now();
    if (fill) fill(loop, start);
    out.push_back(g.Cycle(loop.commands, start + deadline_ns, loop.feedback));
    next += period_ns;
  }
  return out;
}

TEST(MetaGroupTest, UdpCyclesReachEveryModuleAndCloseThePositionLoop) {
  const SimSlot slot{11};
  RunningSim sim(SlotScenario(slot, 16));
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 16);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  ASSERT_EQ(group.size(), 16);
  Loop loop(16);
  // 100 Hz with 100 ms command lifetimes: every joint held at 0 for 0.3 s (the straight chain at
  // rest: its accelerometers read gravity alone, averaged over cycles 5-29), then module 4 to
  // 0.3 rad for 1.5 s. (The SEA's position loop is compliant: 1.5 s after the step the joint
  // still moves at ~0.3 rad/s, so the readings then include its motion.)
  constexpr int kRest = 30, kCycles = kRest + 150;
  int cycle = 0, averaged = 0;
  double accel_sum[3] = {0, 0, 0};
  const auto results = RunCycles(group, loop, kCycles, 10 * kMs, 20 * kMs, [&](Loop& l, int64_t now) {
    if (cycle >= 5 && cycle < kRest && l.feedback[4].fresh) {  // the feedback of the cycle before
      for (int k = 0; k < 3; ++k) accel_sum[k] += static_cast<double>(l.feedback[4].accel_m_s2[static_cast<size_t>(k)]);
      ++averaged;
    }
    for (size_t i = 0; i < l.commands.size(); ++i) {
      l.commands[i].position_rad = i == 4 && cycle >= kRest ? 0.3f : 0.0f;
      l.commands[i].expires_ns = now + 100 * kMs;
    }
    ++cycle;
  });
  int ok = 0;
  for (const CycleResult& r : results) ok += r.status == CycleStatus::kOk;
  EXPECT_GE(ok, kCycles - 5) << "cycles with every module answering";
  EXPECT_TRUE(loop.feedback[4].fresh);
  EXPECT_NEAR(loop.feedback[4].position_rad, 0.3, 0.03);
  EXPECT_NEAR(loop.feedback[3].position_rad, 0.0, 0.03);
  // The feedback came from the module the registry put at index 4: the emulator agrees.
  EXPECT_NEAR(sim.emulator().chain().module(4).firmware_status().position_command_rad, 0.3, 1e-6);
  const ModuleLinkStats& s = group.link_stats(4);
  EXPECT_EQ(s.requests, static_cast<uint64_t>(kCycles));
  EXPECT_EQ(s.commands_sent, static_cast<uint64_t>(kCycles));
  EXPECT_EQ(s.fresh + s.missed, static_cast<uint64_t>(kCycles));
  EXPECT_EQ(s.round_trip.count(), s.fresh);
  EXPECT_GT(s.round_trip.QuantileNs(0.5), 0);
  EXPECT_LT(loop.feedback[4].bus_voltage_V, 60.f);
  EXPECT_GT(loop.feedback[4].bus_voltage_V, 40.f);
  // At rest the accelerometer reads gravity. The emulator's noise is 0.3 m/s^2 per axis, so the
  // mean of ~24 readings has sigma 0.06 m/s^2: 0.25 is 4 sigma.
  ASSERT_GE(averaged, 20);
  const double g = std::hypot(accel_sum[0], accel_sum[1], accel_sum[2]) / static_cast<double>(averaged);
  EXPECT_NEAR(g, 9.81, 0.25);
}

TEST(MetaGroupTest, ExpiredCommandsAreNeverSent) {
  const SimSlot slot{12};
  RunningSim sim(SlotScenario(slot, 4));
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 4);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(4);
  const auto results = RunCycles(group, loop, 20, 5 * kMs, 20 * kMs, [](Loop& l, int64_t now) {
    for (auto& c : l.commands) c = JointCommand{};
    l.commands[1].position_rad = 0.5f;
    l.commands[1].expires_ns = now - 1;  // already stale when the cycle runs
    l.commands[2].position_rad = 0.2f;
    l.commands[2].expires_ns = now + 50 * kMs;
  });
  for (const CycleResult& r : results) EXPECT_EQ(r.expired_commands, 1);
  EXPECT_EQ(group.link_stats(1).commands_expired, 20u);
  EXPECT_EQ(group.link_stats(1).commands_sent, 0u);
  EXPECT_EQ(group.link_stats(2).commands_sent, 20u);
  // Feedback is still requested from the module whose command expired.
  EXPECT_GE(group.link_stats(1).fresh, 19u);
  EXPECT_TRUE(std::isnan(sim.emulator().chain().module(1).firmware_status().position_command_rad));
  EXPECT_NEAR(sim.emulator().chain().module(2).firmware_status().position_command_rad, 0.2, 1e-6);
}

TEST(MetaGroupTest, TwentyPercentLossGivesPartialFeedbackAndNoStall) {
  const SimSlot slot{13};
  auto sc = SlotScenario(slot, 16);
  RunningSim sim(sc);
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 16);
  // Loss both ways from now on: a reply arrives with probability 0.8 x 0.8 = 0.64.
  vcan_sim::LinkImpairment loss;
  loss.loss = 0.2;
  sim.emulator().udp()->SetImpairment(loss, loss);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(16);
  const int cycles = 400;
  const auto results = RunCycles(group, loop, cycles, 4 * kMs, 3 * kMs);
  int partial = 0, fresh = 0;
  int64_t worst_overrun = 0;
  for (const CycleResult& r : results) {
    partial += r.status == CycleStatus::kPartial;
    fresh += r.fresh;
    EXPECT_EQ(r.fresh + r.missing, 16);
    worst_overrun = std::max(worst_overrun, r.finished_ns - (r.started_ns + 3 * kMs));
  }
  const double rate = fresh / (16.0 * cycles);
  EXPECT_NEAR(rate, 0.64, 0.04);  // binomial sd over 6400 replies is 0.006
  EXPECT_GT(partial, cycles * 9 / 10);  // P(all 16 answer) = 0.64^16 < 0.1 %
  // No stall: a cycle ends at its deadline (generous bound for a loaded 2-core machine).
  EXPECT_LT(worst_overrun, 20 * kMs);
  uint64_t missed = 0;
  for (int i = 0; i < 16; ++i) missed += group.link_stats(i).missed;
  EXPECT_EQ(missed, static_cast<uint64_t>(16 * cycles - fresh));
}

TEST(MetaGroupTest, LateAndDuplicatedRepliesAreToldApartFromFreshOnes) {
  const SimSlot slot{14};
  RunningSim sim(SlotScenario(slot, 4));
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 4);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(4);
  vcan_sim::LinkImpairment delay;
  delay.delay_s = 0.008;  // replies arrive 8 ms late; the deadline is 3 ms
  sim.emulator().udp()->SetImpairment({}, delay);
  // SetImpairment takes effect on the emulator's I/O thread, later: give it time (a loaded
  // machine) before the first cycle, or its reply may still come undelayed.
  usleep(100000);
  link.FlushQueues();
  auto results = RunCycles(group, loop, 30, 5 * kMs, 3 * kMs);
  for (size_t c = 0; c < results.size(); ++c) EXPECT_EQ(results[c].status, CycleStatus::kNoFeedback) << c;
  EXPECT_GE(group.link_stats(0).late, 25u);
  EXPECT_EQ(group.link_stats(0).fresh, 0u);

  vcan_sim::LinkImpairment dup;
  dup.duplicate = 1.0;  // every reply twice
  sim.emulator().udp()->SetImpairment({}, dup);
  usleep(100000);
  link.FlushQueues();
  results = RunCycles(group, loop, 30, 5 * kMs, 10 * kMs);
  int ok = 0;
  for (const CycleResult& r : results) ok += r.status == CycleStatus::kOk;
  EXPECT_GE(ok, 28);
  // The second copy of a reply arrives after the cycle ended or within it; either way it is
  // never counted as fresh twice.
  EXPECT_LE(group.link_stats(0).fresh, 30u);
  EXPECT_GE(group.link_stats(0).duplicates + group.link_stats(0).late, 20u);
}

TEST(MetaGroupTest, ModuleRebootMidRunIsDetectedBySequenceAndUptime) {
  const SimSlot slot{15};
  auto sc = SlotScenario(slot, 6);
  auto* f = sc.add_faults();
  f->set_at_s(1.0);  // 0.3 s warm-up, then about 0.7 s of cycles before the reboot
  f->mutable_reboot()->add_modules(2);
  RunningSim sim(sc);
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 6);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(6);
  int detected = 0;
  const auto results = RunCycles(group, loop, 150, 10 * kMs, 8 * kMs);
  for (const CycleResult& r : results) detected += r.reboots_detected;
  ASSERT_GE(sim.emulator().now_s(), 1.1) << "the reboot was not reached";
  EXPECT_EQ(detected, 1);
  EXPECT_EQ(group.link_stats(2).reboots, 1u);
  for (int i : {0, 1, 3, 4, 5}) EXPECT_EQ(group.link_stats(i).reboots, 0u) << i;
}

TEST(MetaGroupTest, FlushStopsAllTrafficUntilResume) {
  const SimSlot slot{16};
  RunningSim sim(SlotScenario(slot, 4));
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 4);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(4);
  RunCycles(group, loop, 5, 5 * kMs, 10 * kMs);
  group.Flush();
  const uint64_t before = sim.emulator().chain().module(0).stats().messages;
  const auto stopped = RunCycles(group, loop, 5, 5 * kMs, 10 * kMs);
  for (const CycleResult& r : stopped) EXPECT_EQ(r.status, CycleStatus::kNotConfigured);
  usleep(20000);
  EXPECT_EQ(sim.emulator().chain().module(0).stats().messages, before);
  group.Resume();
  const auto resumed = RunCycles(group, loop, 5, 5 * kMs, 10 * kMs);
  for (const CycleResult& r : resumed) EXPECT_EQ(r.status, CycleStatus::kOk);
}

// A command is the whole set of setpoints for its cycle: a loop left NaN is switched off at
// the module, whose firmware otherwise holds a setpoint until it is replaced (spec 5.3). A
// release (torque 0 and nothing else) after a position gait must leave no position loop on.
TEST(MetaGroupTest, ALoopLeftNaNIsSwitchedOffAtTheModule) {
  const SimSlot slot{26};
  RunningSim sim(SlotScenario(slot, 3));
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 3);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(3);
  RunCycles(group, loop, 10, 10 * kMs, 8 * kMs, [](Loop& l, int64_t now) {
    for (auto& c : l.commands) {
      c = JointCommand{};
      c.position_rad = 0.2f;
      c.expires_ns = now + 100 * kMs;
    }
  });
  ASSERT_NEAR(sim.emulator().chain().module(1).firmware_status().position_command_rad, 0.2, 1e-6);
  RunCycles(group, loop, 10, 10 * kMs, 8 * kMs, [](Loop& l, int64_t now) {
    for (auto& c : l.commands) {
      c = JointCommand{};
      c.torque_Nm = 0.0f;
      c.expires_ns = now + 100 * kMs;
    }
  });
  for (int i = 0; i < 3; ++i) {
    const auto st = sim.emulator().chain().module(i).firmware_status();
    EXPECT_TRUE(std::isnan(st.position_command_rad)) << i << ": " << st.position_command_rad;
    EXPECT_TRUE(std::isnan(st.velocity_command_rad_s)) << i;
    EXPECT_EQ(st.torque_command_Nm, 0.0) << i;
  }
}

// The position loop's P and D gains of one module, as its firmware has them.
std::pair<double, double> PositionGains(vcan_sim::Module& m) {
  std::pair<double, double> out;
  m.WithConfig([&](vcan_sim::FirmwareConfig* c) { out = {c->position.kp, c->position.kd}; });
  return out;
}

TEST(MetaGroupTest, GainsReachEveryModuleAndGoAgainToARebootedOne) {
  const SimSlot slot{25};
  auto sc = SlotScenario(slot, 6);
  auto* f = sc.add_faults();
  f->set_at_s(1.2);  // 0.3 s warm-up, discovery and 15 cycles come first
  f->mutable_reboot()->add_modules(2);
  RunningSim sim(sc);
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 6);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  ASSERT_TRUE(group.SupportsGains());
  Loop loop(6);
  RunCycles(group, loop, 5, 10 * kMs, 8 * kMs);
  EXPECT_EQ(group.GainsPending(), 0);
  GainsRequest g;
  g.position_kp_Nm_rad = 20.0f;
  g.position_kd_Nms_rad = 0.5f;
  ASSERT_TRUE(group.SetGains(g));
  EXPECT_EQ(group.GainsPending(), 6);
  // Gains only: no setpoint goes with them, so nothing moves and no command is counted.
  RunCycles(group, loop, 10, 10 * kMs, 8 * kMs);
  EXPECT_EQ(group.GainsPending(), 0);
  for (int i = 0; i < 6; ++i) {
    auto& m = sim.emulator().chain().module(i);
    // Settings apply at the module's next 1 ms tick: 10 ms cycles leave time.
    EXPECT_NEAR(PositionGains(m).first, 20.0, 1e-6) << i;
    EXPECT_NEAR(PositionGains(m).second, 0.5, 1e-6) << i;
    double velocity_kp = 0;
    m.WithConfig([&](vcan_sim::FirmwareConfig* c) { velocity_kp = c->velocity.kp; });
    EXPECT_NEAR(velocity_kp, 0.5, 1e-9) << "an absent gain is left as the module has it";
    EXPECT_EQ(group.link_stats(i).commands_sent, 0u) << i;
    EXPECT_TRUE(std::isnan(m.firmware_status().position_command_rad)) << i;
  }
  // A set with kd alone merges into the one the group keeps: kp 20 stays in it.
  GainsRequest kd;
  kd.position_kd_Nms_rad = 0.3f;
  ASSERT_TRUE(group.SetGains(kd));
  RunCycles(group, loop, 5, 10 * kMs, 8 * kMs);
  EXPECT_EQ(group.GainsPending(), 0);
  EXPECT_NEAR(PositionGains(sim.emulator().chain().module(0)).second, 0.3, 1e-6);
  // Module 2 forgets them (as unsaved settings are on real firmware) and reboots at 1.2 s: the
  // group sees the reboot and sends the whole set again (kp 20 too, not only the last kd).
  sim.emulator().chain().module(2).WithConfig([](vcan_sim::FirmwareConfig* c) { c->position.kp = 5.0; });
  ASSERT_LT(sim.emulator().now_s(), 1.15) << "too slow a machine: the reboot came before the test was ready";
  RunCycles(group, loop, 100, 10 * kMs, 8 * kMs);
  ASSERT_GE(sim.emulator().now_s(), 1.3) << "the reboot was not reached";
  EXPECT_EQ(group.link_stats(2).reboots, 1u);
  EXPECT_EQ(group.GainsPending(), 0);
  EXPECT_NEAR(PositionGains(sim.emulator().chain().module(2)).first, 20.0, 1e-6);
  // Negative or non-finite gains, or none at all, are refused; nothing changes.
  GainsRequest bad;
  bad.position_kp_Nm_rad = -1.0f;
  EXPECT_FALSE(group.SetGains(bad));
  EXPECT_FALSE(group.SetGains(GainsRequest{}));
  EXPECT_EQ(group.GainsPending(), 0);
}

TEST(MetaGroupTest, CycleDoesNotAllocate) {
  const SimSlot slot{17};
  RunningSim sim(SlotScenario(slot, 16));
  UdpLink link(Loopback());
  const Registry reg = NumberedChain(link, slot, 16);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(16);
  for (auto& c : loop.commands) c.position_rad = 0;
  RunCycles(group, loop, 5, 5 * kMs, 10 * kMs);  // warm: first replies size protobuf's buffers
  long allocations = 0;
  int fresh = 0;
  GainsRequest gains;
  gains.position_kp_Nm_rad = 6.0f;
  gains.velocity_kp_Nms_rad = 0.4f;
  for (int c = 0; c < 50; ++c) {
    const int64_t now = Now();
    for (auto& cmd : loop.commands) cmd.expires_ns = now + 50 * kMs;
    snake::testing::LimitMalloc guard;
    if (c == 10) {
      EXPECT_TRUE(group.SetGains(gains));  // the next cycles carry gains too
    }
    const CycleResult r = group.Cycle(loop.commands, now + 10 * kMs, loop.feedback);
    allocations += guard.allocations();
    fresh += r.fresh;
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_GT(fresh, 700);  // the cycles did real work
  EXPECT_EQ(group.GainsPending(), 0);
}

TEST(MetaGroupTest, SerialChainCyclesThroughTheTail) {
  const SimSlot slot{18};
  auto sc = SlotScenario(slot, 8);
  const std::string path = ::testing::TempDir() + "snake-group-" + std::to_string(::getpid()) + ".tty";
  sc.mutable_transports()->mutable_serial()->set_enabled(true);
  sc.mutable_transports()->mutable_serial()->set_link(path);
  RunningSim sim(sc);
  SerialLink link({path, 1000000});
  const Registry reg = NumberedChain(link, slot, 8, true);
  MetaGroup group(&link, MetaGroup::MembersFrom(reg));
  Loop loop(8);
  // Eight ~100-byte replies share the tail's 1 Mbaud link: about 10 ms per cycle. The deadline
  // leaves 8x that, because the emulator's pty relay is a realtime thread that a loaded 2-core
  // machine (ctest -j2) can hold off for tens of milliseconds.
  const auto results = RunCycles(group, loop, 40, 100 * kMs, 80 * kMs, [](Loop& l, int64_t now) {
    for (size_t i = 0; i < l.commands.size(); ++i) {
      l.commands[i].position_rad = i == 0 ? -0.2f : 0.0f;
      l.commands[i].expires_ns = now + 200 * kMs;
    }
  });
  int ok = 0;
  for (const CycleResult& r : results) ok += r.status == CycleStatus::kOk;
  EXPECT_GE(ok, 38);
  EXPECT_NEAR(loop.feedback[0].position_rad, -0.2, 0.03);
  EXPECT_NEAR(sim.emulator().chain().module(0).firmware_status().position_command_rad, -0.2, 1e-6);
  // Round trip through up to 8 hops.
  EXPECT_GT(group.link_stats(0).round_trip.QuantileNs(0.5), group.link_stats(7).round_trip.QuantileNs(0.5));
}

int64_t ThreadCpuNs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

// busy_poll spins through the collection window instead of sleeping in ppoll: against a module
// that never answers (a bound, silent socket) each cycle runs to its deadline, burning the
// thread's CPU for it with busy_poll and almost none without.
TEST(MetaGroupTest, BusyPollSpinsThroughTheCollectionWindow) {
  boost::asio::io_context io;
  boost::asio::ip::udp::socket silent(io, {boost::asio::ip::make_address_v4("127.0.0.1"), 0});
  const MetaMember m{{0x7f000001, silent.local_endpoint().port(), 0}, 7, "silent module"};
  double cpu_fraction[2] = {0, 0};
  for (const bool busy : {false, true}) {
    UdpLink link(Loopback());
    MetaGroup::Options o;
    o.busy_poll = busy;
    MetaGroup group(&link, {m}, o);
    Loop loop(1);
    int64_t wall = 0;
    const int64_t cpu0 = ThreadCpuNs();
    for (int c = 0; c < 20; ++c) {
      const int64_t now = Now();
      loop.commands[0].expires_ns = now + 50 * kMs;
      const CycleResult r = group.Cycle(loop.commands, now + 5 * kMs, loop.feedback);
      EXPECT_EQ(r.missing, 1);
      EXPECT_GE(r.finished_ns, now + 5 * kMs);  // waited for the deadline either way
      wall += r.finished_ns - r.started_ns;
    }
    cpu_fraction[busy] = static_cast<double>(ThreadCpuNs() - cpu0) / static_cast<double>(wall);
  }
  // What a plain spin gets of this thread's wall time right now: a loaded machine preempts any
  // spin, so the busy cycle is judged against it rather than against 1.
  const int64_t spin_cpu0 = ThreadCpuNs(), spin_wall0 = Now();
  while (Now() - spin_wall0 < 100 * kMs) {
  }
  const double available = static_cast<double>(ThreadCpuNs() - spin_cpu0) / static_cast<double>(Now() - spin_wall0);
  EXPECT_LT(cpu_fraction[0], 0.1) << "sleeping in ppoll";
  EXPECT_GT(cpu_fraction[1], 0.5 * available) << "spinning; a plain spin got " << available;
  EXPECT_GT(cpu_fraction[1], 3 * cpu_fraction[0]);
}

TEST(MetaGroupTest, BadConstructionIsNamed) {
  UdpLink link(Loopback());
  EXPECT_THROW(MetaGroup(&link, {}), std::invalid_argument);
  MetaMember m{{0x7f000001, 7100, 0}, 5, "module 0"};
  try {
    MetaGroup g(&link, {m, m});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("module 0 appears twice"), std::string::npos) << e.what();
  }
  EXPECT_THROW(MetaGroup::MembersFrom(Registry{}), std::invalid_argument);
}

}  // namespace
}  // namespace snake::drivers
