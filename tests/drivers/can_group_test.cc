// Cyclic group I/O over CANopen (SYNC + PDOs) against vcan_sim's modules on the bit-timed bus:
// commands and feedback, stale commands, frame loss, reboots, bus-off, Flush, the bus budget,
// and a malloc guard around Cycle().
#include "snake/drivers/can_group.h"

#include <cmath>
#include <functional>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "can_sim_fixture.h"
#include "snake/drivers/can_autonumber.h"
#include "snake/protocol/pdo.h"
#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/transports.h"

namespace snake::drivers {
namespace {

using protocol::CanFrame;
using testing::CanScenario;
using testing::CanSim;
namespace canopen = protocol::canopen;

constexpr int64_t kMs = 1'000'000;

// A numbered chain with a started group on it.
class CanGroupTest : public ::testing::Test {
 protected:
  void Make(int modules, uint64_t seed = 41) {
    sim_ = std::make_unique<CanSim>(modules, seed);
    const AutonumberReport r = sim_->Number();
    ASSERT_TRUE(r.ok) << r.Summary();
    CanGroup::Options o;
    o.node_ids = r.node_ids();
    group_ = std::make_unique<CanGroup>(sim_->master(), o);
    group_->Start();
    commands_.assign(static_cast<size_t>(modules), JointCommand{});
    feedback_.assign(static_cast<size_t>(modules), JointFeedback{});
  }
  // One cycle at a 10 ms period: commands live 50 ms, the deadline is 5 ms after the start.
  CycleResult Step(float position_rad = 0.1f) {
    const int64_t start = sim_->time().NowNs();
    for (JointCommand& c : commands_) {
      c.position_rad = position_rad;
      c.expires_ns = start + 50 * kMs;
    }
    const CycleResult r = group_->Cycle(commands_, start + 5 * kMs, feedback_);
    sim_->time().SleepUntilNs(start + 10 * kMs);
    return r;
  }
  std::vector<CanEvent> Events() {
    std::vector<CanEvent> e(64);
    e.resize(sim_->master().TakeEvents(e));
    return e;
  }

  std::unique_ptr<CanSim> sim_;
  std::unique_ptr<CanGroup> group_;
  std::vector<JointCommand> commands_;
  std::vector<JointFeedback> feedback_;
};

std::vector<uint8_t> Ids(int n) {
  std::vector<uint8_t> v;
  for (int i = 1; i <= n; ++i) v.push_back(static_cast<uint8_t>(i));
  return v;
}

TEST(CanGroupBudgetTest, AdmissionRefusesARateTheBusCannotCarry) {
  CanSim sim(1);
  CanGroup::Options o;
  o.node_ids = Ids(16);
  o.rate_hz = 200;
  try {
    CanGroup g(sim.master(), o);
    FAIL() << "16 modules at 200 Hz were admitted";
  } catch (const std::invalid_argument& e) {
    // 6807 bits per cycle (CAN.md section 3) x 200 Hz = 136 % of 1 Mbit/s; 0.75 x 146.9 Hz.
    EXPECT_STREQ(e.what(),
                 "CanGroup 'can': 16 modules at 200 Hz need 136 % of 1 Mbit/s; the highest rate within 75 % is 110.2 Hz");
  }
  o.bitrate_bps = 500e3;
  o.rate_hz = 60;
  EXPECT_EQ(CanBudgetRefusal({16, 500e3, 60, 10, 0.75}),
            "16 modules at 60 Hz need 82 % of 500 kbit/s; the highest rate within 75 % is 55.1 Hz");
  EXPECT_THROW(CanGroup(sim.master(), o), std::invalid_argument);
  o.bitrate_bps = 1e6;
  o.rate_hz = 100;
  CanGroup g(sim.master(), o);
  EXPECT_EQ(g.budget().bits_per_cycle, 6807);
  EXPECT_NEAR(g.budget().frames_per_cycle, 52.2, 1e-9);
  EXPECT_NEAR(g.budget().utilisation, 0.6807, 1e-4);
  // The limit is configurable.
  o.rate_hz = 120;
  EXPECT_THROW(CanGroup(sim.master(), o), std::invalid_argument);
  o.utilisation_limit = 0.85;
  EXPECT_NO_THROW(CanGroup(sim.master(), o));
}

TEST(CanGroupBudgetTest, BadGainWriteOptionsAreRefused) {
  CanSim sim(2);
  const auto refuse = [&](const std::function<void(CanGroup::Options&)>& change, const std::string& field) {
    CanGroup::Options o;
    o.node_ids = Ids(2);
    change(o);
    try {
      CanGroup g(sim.master(), o);
      ADD_FAILURE() << "no error for " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  refuse([](CanGroup::Options& o) { o.gain_writes_per_cycle = 0; }, "gain_writes_per_cycle");
  refuse([](CanGroup::Options& o) { o.gain_write_timeout_s = -1; }, "gain_write_timeout_s");
  refuse([](CanGroup::Options& o) { o.gain_write_retries = 300; }, "gain_write_retries");
}

TEST(CanGroupBudgetTest, BadOptionsAreRefusedWithTheirName) {
  CanSim sim(1);
  CanGroup::Options o;
  const auto message = [&] {
    try {
      CanGroup g(sim.master(), o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(message(), "CanGroup::Options::node_ids: empty: a group needs at least one module");
  o.node_ids = {1, 2, 1};
  EXPECT_EQ(message(), "CanGroup::Options::node_ids: node-ID 1 appears twice (chain indices 0 and 2)");
  o.node_ids = {1, 128};
  EXPECT_EQ(message(), "CanGroup::Options::node_ids: chain index 1: node-ID 128 is outside 1..127");
  o.node_ids = {1};
  o.slow_divider = 0;
  EXPECT_EQ(message(), "CanGroup::Options::slow_divider: 0 is outside 1..240 (CiA 301 transmission types)");
}

TEST_F(CanGroupTest, CyclesCarryCommandsAndFeedback) {
  Make(8);
  // Two cycles without commands: feedback only.
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(group_->Cycle(commands_, sim_->time().NowNs() + 5 * kMs, feedback_).status, CycleStatus::kOk);
  }
  int ok = 0;
  for (int k = 0; k < 100; ++k) ok += Step(0.1f).status == CycleStatus::kOk;
  EXPECT_EQ(ok, 100);
  for (int i = 0; i < 8; ++i) {
    const JointFeedback& f = feedback_[static_cast<size_t>(i)];
    const ModuleLinkStats& l = group_->link_stats(i);
    EXPECT_TRUE(f.fresh);
    EXPECT_EQ(l.commands_sent, 100u);
    EXPECT_EQ(l.late, 0u);
    EXPECT_EQ(l.duplicates, 0u);
    EXPECT_EQ(l.reordered, 0u);
    EXPECT_EQ(group_->can_stats(i).commands_unacknowledged, 0u);
    EXPECT_EQ(group_->can_stats(i).tpdo1_lost, 0u);
    EXPECT_EQ(sim_->node(i).stats().rpdos, 100u);
    // Round trip from the SYNC to TPDO1: behind 8 RPDO1s and the SYNC (about 1 ms at 1 Mbit/s),
    // the module's 50 us, and the TPDO1s of lower node-IDs; well under the 5 ms deadline.
    EXPECT_EQ(l.round_trip.count(), 102u);
    EXPECT_GT(l.round_trip.QuantileNs(0.5), 50'000);
    EXPECT_LT(l.round_trip.QuantileNs(0.99), 3 * kMs);
    // The module moves toward the commanded 0.1 rad (position loop, 1 s).
    EXPECT_NEAR(f.position_rad, 0.1, 0.05) << "chain index " << i;
    // A module at rest feels gravity: |a| = 9.81 m/s^2 (sensor noise 0.3, 0.04 resolution).
    const double a = std::hypot(f.accel_m_s2[0], f.accel_m_s2[1], f.accel_m_s2[2]);
    EXPECT_NEAR(a, 9.81, 1.0);
    // TPDO3 every 10th SYNC: the 48 V supply (with some droop), temperatures near ambient.
    EXPECT_NEAR(f.bus_voltage_V, 48.0, 2.0);
    EXPECT_GT(group_->can_stats(i).power, 8u);
    EXPECT_GT(group_->can_stats(i).spring, 8u);
    EXPECT_EQ(f.fault_flags, 0u);
  }
  EXPECT_EQ(group_->stats().syncs_sent, 102u);
}

// Split phase: a 16-module cycle is longer on the bus than a 2 ms control period. The bits, at
// 1 Mbit/s and without stuffing: 16 RPDO1 and the SYNC (16 x 111 + 47 = 1.8 ms) before the
// first answer, then 16 TPDO1 and 16 TPDO2 (3.6 ms): 5.4 ms, so the cycle completes in the third
// period. Begin() sends and returns at once, Collect() waits within one period at a time, and
// End() gives what Cycle() gives.
TEST_F(CanGroupTest, SplitPhaseSpansControlPeriodsAndEndsLikeCycle) {
  Make(16);
  ASSERT_TRUE(group_->SupportsSplitPhase());
  constexpr int64_t kPeriod = 2 * kMs;
  for (int round = 0; round < 20; ++round) {
    const int64_t start = sim_->time().NowNs();
    for (JointCommand& c : commands_) {
      c.position_rad = 0.1f;
      c.expires_ns = start + 50 * kMs;
    }
    const CycleResult begun = group_->Begin(commands_, feedback_);
    EXPECT_EQ(begun.status, CycleStatus::kOk);
    EXPECT_LT(sim_->time().NowNs() - start, kPeriod / 10) << "Begin() waited";
    int periods = 0;
    bool done = false;
    while (!done && periods < 8) {
      done = group_->Collect(start + periods * kPeriod + kPeriod * 85 / 100, feedback_);
      ++periods;
      if (!done) sim_->time().SleepUntilNs(start + periods * kPeriod);
    }
    EXPECT_TRUE(done);
    EXPECT_GE(periods, 3) << "round " << round;
    EXPECT_LE(periods, 4) << "round " << round;
    const CycleResult r = group_->End(feedback_);
    EXPECT_EQ(r.status, CycleStatus::kOk);
    EXPECT_EQ(r.fresh, 16);
    EXPECT_EQ(r.missing, 0);
    for (const JointFeedback& f : feedback_) EXPECT_TRUE(f.fresh);
    sim_->time().SleepUntilNs(start + 5 * kPeriod);
  }
  // An End() without a cycle open, and a Begin() that closes an open one first.
  EXPECT_EQ(group_->End(feedback_).status, CycleStatus::kNotConfigured);
  EXPECT_EQ(group_->Begin(commands_, feedback_).status, CycleStatus::kOk);
  const int64_t t = sim_->time().NowNs();
  EXPECT_EQ(group_->Begin(commands_, feedback_).status, CycleStatus::kOk);
  EXPECT_FALSE(group_->Collect(t, feedback_));
  EXPECT_EQ(group_->stats().syncs_sent, 22u);
  EXPECT_EQ(group_->End(feedback_).status, CycleStatus::kNoFeedback);  // nothing could answer yet
}

TEST_F(CanGroupTest, NotStartedFlushedOrWrongSizeIsRefused) {
  Make(3);
  CanGroup::Options o;
  o.node_ids = {1, 2, 3};
  CanGroup unstarted(sim_->master(), o);
  EXPECT_EQ(unstarted.Cycle(commands_, 0, feedback_).status, CycleStatus::kNotConfigured);
  std::vector<JointCommand> two(2);
  EXPECT_EQ(group_->Cycle(two, 0, feedback_).status, CycleStatus::kNotConfigured);
  group_->Flush();
  EXPECT_EQ(Step().status, CycleStatus::kNotConfigured);
  group_->Resume();
  EXPECT_EQ(Step().status, CycleStatus::kOk);
}

TEST_F(CanGroupTest, StaleCommandIsNeverSent) {
  Make(4);
  auto sniffer = sim_->emulator().ConnectCan("sniffer");
  int expired = 0;
  for (int k = 0; k < 20; ++k) {
    const int64_t start = sim_->time().NowNs();
    for (JointCommand& c : commands_) {
      c.position_rad = 0.05f;
      c.expires_ns = start + 20 * kMs;
    }
    commands_[2].expires_ns = start - 1;  // computed for an earlier cycle: stale
    commands_[3].expires_ns = 0;          // nothing to say to module 3 this cycle
    const CycleResult r = group_->Cycle(commands_, start + 5 * kMs, feedback_);
    expired += r.expired_commands;
    EXPECT_EQ(r.status, CycleStatus::kOk);  // feedback is still asked of everyone
    sim_->time().SleepUntilNs(start + 10 * kMs);
  }
  EXPECT_EQ(expired, 20);
  EXPECT_EQ(group_->link_stats(2).commands_expired, 20u);
  EXPECT_EQ(group_->link_stats(2).commands_sent, 0u);
  EXPECT_EQ(group_->link_stats(3).commands_sent, 0u);
  EXPECT_EQ(group_->link_stats(2).fresh, 20u);
  EXPECT_EQ(sim_->node(2).stats().rpdos, 0u);  // nothing reached the module
  EXPECT_EQ(sim_->node(3).stats().rpdos, 0u);
  EXPECT_EQ(sim_->node(1).stats().rpdos, 20u);
  std::vector<CanRxFrame> rx(4096);
  const size_t n = sniffer->Poll(rx);
  int rpdo_to_2 = 0;
  for (size_t i = 0; i < n; ++i) rpdo_to_2 += rx[i].frame.id() == canopen::CobId(canopen::FunctionCode::kRpdo1, 3);
  EXPECT_EQ(rpdo_to_2, 0);
}

TEST_F(CanGroupTest, FrameLossGivesPartialFeedbackAndNeverStalls) {
  Make(8);
  for (int k = 0; k < 5; ++k) Step();
  sim_->can_bus().SetLoss(0.2, 1234);
  int fresh = 0, partial = 0, total = 0;
  for (int k = 0; k < 200; ++k) {
    const int64_t start = sim_->time().NowNs();
    for (JointCommand& c : commands_) {
      c.position_rad = 0.1f;
      c.expires_ns = start + 50 * kMs;
    }
    const CycleResult r = group_->Cycle(commands_, start + 5 * kMs, feedback_);
    EXPECT_LE(r.finished_ns, start + 5 * kMs + 100'000);  // never beyond the deadline (+ a poll step)
    EXPECT_NE(r.status, CycleStatus::kSendFailed);
    EXPECT_EQ(r.fresh + r.missing, 8);
    for (const JointFeedback& f : feedback_) EXPECT_EQ(f.fresh, f.missed_cycles == 0);
    fresh += r.fresh;
    total += 8;
    partial += r.status == CycleStatus::kPartial;
    sim_->time().SleepUntilNs(start + 10 * kMs);
  }
  // Fresh needs the SYNC at the module and its TPDO1 at the host: 0.8 x 0.8 = 0.64.
  EXPECT_NEAR(static_cast<double>(fresh) / total, 0.64, 0.06);
  EXPECT_GT(partial, 150);  // P(all 8 fresh) = 0.64^8 = 2.8 %
  uint64_t lost = 0, late = 0, unack = 0;
  for (int i = 0; i < 8; ++i) {
    lost += group_->can_stats(i).tpdo1_lost;
    late += group_->link_stats(i).late;
    unack += group_->can_stats(i).commands_unacknowledged;
  }
  EXPECT_GT(lost, 0u);   // counter gaps seen
  EXPECT_GT(unack, 0u);  // lost RPDO1s seen through the acknowledged sequence
  EXPECT_EQ(late, 0u);   // the deadline is ample: nothing is late
  // Back to a clean bus: every cycle complete again.
  sim_->can_bus().SetLoss(0, 1);
  Step();
  EXPECT_EQ(Step().status, CycleStatus::kOk);
}

TEST_F(CanGroupTest, LateAndDuplicateAnswersAreCounted) {
  Make(8);
  for (int k = 0; k < 3; ++k) ASSERT_EQ(Step().status, CycleStatus::kOk);
  // A deadline shorter than the exchange: 8 RPDO1s, SYNC and 16 TPDOs take about 3 ms at
  // 1 Mbit/s, so the later modules answer after 1.5 ms and are taken as late next cycle.
  uint64_t missed = 0;
  int missing_last = 0;
  for (int k = 0; k < 20; ++k) {
    const int64_t start = sim_->time().NowNs();
    for (JointCommand& c : commands_) c.expires_ns = start + 50 * kMs;
    const CycleResult r = group_->Cycle(commands_, start + 1'500'000, feedback_);
    EXPECT_EQ(r.status, CycleStatus::kPartial);
    missed += static_cast<uint64_t>(r.missing);
    missing_last = r.missing;
    sim_->time().SleepUntilNs(start + 10 * kMs);
  }
  uint64_t late = 0;
  for (int i = 0; i < 8; ++i) late += group_->link_stats(i).late;
  EXPECT_EQ(late, missed - static_cast<uint64_t>(missing_last));  // every miss came in late
  EXPECT_GT(group_->link_stats(0).fresh, 20u);  // the head's answer is first on the bus
  // Late answers inside the next cycle's window: a short cycle, then at once a normal one. The
  // answers still queued in the modules win arbitration over its RPDO1s, so they arrive before
  // any answer to its SYNC could; its own answers all come in time.
  Step();
  const uint64_t late_before = [&] {
    uint64_t n = 0;
    for (int i = 0; i < 8; ++i) n += group_->link_stats(i).late;
    return n;
  }();
  missed = 0;
  for (int k = 0; k < 10; ++k) {
    const int64_t start = sim_->time().NowNs();
    for (JointCommand& c : commands_) c.expires_ns = start + 50 * kMs;
    const CycleResult shortened = group_->Cycle(commands_, start + 1'500'000, feedback_);
    missed += static_cast<uint64_t>(shortened.missing);
    const CycleResult normal = group_->Cycle(commands_, sim_->time().NowNs() + 8 * kMs, feedback_);
    EXPECT_EQ(normal.status, CycleStatus::kOk);
    sim_->time().SleepUntilNs(start + 20 * kMs);
  }
  late = 0;
  for (int i = 0; i < 8; ++i) late += group_->link_stats(i).late;
  EXPECT_GT(missed, 20u);
  EXPECT_EQ(late - late_before, missed);
  // A replayed TPDO1 (the same frame twice) is a duplicate.
  auto sniffer = sim_->emulator().ConnectCan("replayer");
  ASSERT_EQ(Step().status, CycleStatus::kOk);
  std::vector<CanRxFrame> rx(256);
  CanFrame copy;
  for (size_t n = sniffer->Poll(rx), i = 0; i < n; ++i) {
    if (rx[i].frame.id() == canopen::CobId(canopen::FunctionCode::kTpdo1, 1)) copy = rx[i].frame;
  }
  ASSERT_EQ(copy.id(), 0x181u);
  ASSERT_TRUE(sniffer->TrySend(copy));  // on the bus during the next cycle
  const uint64_t before = group_->link_stats(0).duplicates;
  Step();
  EXPECT_EQ(group_->link_stats(0).duplicates, before + 1);
}

TEST_F(CanGroupTest, ModuleRebootMidRunIsDetected) {
  Make(5);
  CanAutonumber supervisor(sim_->master(), sim_->registry(), sim_->AutonumberOptions());
  for (int k = 0; k < 10; ++k) ASSERT_EQ(Step().status, CycleStatus::kOk);
  supervisor.Supervise();
  sim_->chain().module(3).Reboot(sim_->chain().time_s());
  int reboots = 0;
  int missing_3 = 0;
  for (int k = 0; k < 5; ++k) {
    const CycleResult r = Step();
    reboots += r.reboots_detected;
    missing_3 += !feedback_[3].fresh;
  }
  EXPECT_EQ(reboots, 1);
  EXPECT_EQ(group_->link_stats(3).reboots, 1u);
  EXPECT_EQ(group_->link_stats(2).reboots, 0u);
  EXPECT_GE(missing_3, 4);  // pre-operational after its boot: no PDOs until started again
  // The supervisor checks its identity and starts it again.
  const SupervisionReport s = supervisor.Supervise();
  EXPECT_EQ(s.rejoined, std::vector<uint8_t>{4}) << s.Summary();
  Step();
  EXPECT_EQ(Step().status, CycleStatus::kOk);
  EXPECT_TRUE(feedback_[3].fresh);
}

// Module gains by SDO from the cycle: every module of the chain takes them, two transfers
// started per cycle (5 modules x 3 gains = 15 writes: 8 cycles), with the cyclic exchange
// going on meanwhile; a set with one gain left out keeps the others; a rebooted module (its
// stored gains back) gets the whole set again; a gain the module refuses (kp above its range,
// 0x2100:1 is at most 1000 in the dictionary) is counted and given up, not sent for ever.
TEST_F(CanGroupTest, GainsGoBySdoToEveryModuleAndAgainAfterAReboot) {
  Make(5);
  CanAutonumber supervisor(sim_->master(), sim_->registry(), sim_->AutonumberOptions());
  for (int k = 0; k < 3; ++k) ASSERT_EQ(Step().status, CycleStatus::kOk);
  ASSERT_TRUE(group_->SupportsGains());
  GainsRequest g;
  g.position_kp_Nm_rad = 9.0f;
  g.position_kd_Nms_rad = 0.25f;
  g.velocity_kp_Nms_rad = 0.3f;
  ASSERT_TRUE(group_->SetGains(g));
  EXPECT_EQ(group_->GainsPending(), 5);
  int cycles = 0, ok = 0;
  while (group_->GainsPending() > 0 && cycles < 50) {
    ok += Step().status == CycleStatus::kOk;
    ++cycles;
  }
  EXPECT_EQ(group_->GainsPending(), 0);
  EXPECT_GE(cycles, 8);   // 15 writes, 2 started per cycle
  EXPECT_LE(cycles, 10);  // each answered within its cycle
  EXPECT_EQ(ok, cycles);  // the cyclic exchange went on
  const auto gains = [&](int i) {
    std::array<double, 3> out{};
    sim_->chain().module(i).WithConfig([&](vcan_sim::FirmwareConfig* c) {
      out = {c->position.kp, c->position.kd, c->velocity.kp};
    });
    return out;
  };
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(gains(i)[0], 9.0, 1e-6) << i;
    EXPECT_NEAR(gains(i)[1], 0.25, 1e-6) << i;
    EXPECT_NEAR(gains(i)[2], 0.3, 1e-6) << i;
    EXPECT_EQ(group_->can_stats(i).gain_writes, 3u) << i;
  }
  // kd alone: one write per module, kp 9 stays.
  GainsRequest kd;
  kd.position_kd_Nms_rad = 0.1f;
  ASSERT_TRUE(group_->SetGains(kd));
  for (int k = 0; k < 5; ++k) Step();
  EXPECT_EQ(group_->GainsPending(), 0);
  EXPECT_NEAR(gains(2)[1], 0.1, 1e-6);
  EXPECT_NEAR(gains(2)[0], 9.0, 1e-6);
  EXPECT_EQ(group_->can_stats(2).gain_writes, 4u);
  // Module 3 forgets them and reboots: detected, restarted by the supervisor, and given the
  // whole set again (kp, kd and the velocity kp).
  supervisor.Supervise();
  sim_->chain().module(3).WithConfig([](vcan_sim::FirmwareConfig* c) { c->position.kp = 5.0; });
  sim_->chain().module(3).Reboot(sim_->chain().time_s());
  for (int k = 0; k < 5; ++k) Step();
  supervisor.Supervise();
  for (int k = 0; k < 10; ++k) Step();
  EXPECT_EQ(group_->link_stats(3).reboots, 1u);
  EXPECT_EQ(group_->GainsPending(), 0);
  EXPECT_NEAR(gains(3)[0], 9.0, 1e-6);
  EXPECT_GE(group_->can_stats(3).gain_writes, 7u);
  EXPECT_EQ(group_->can_stats(2).gain_writes, 4u);  // the others are left alone
  // Refused by the modules: counted, given up.
  GainsRequest huge;
  huge.position_kp_Nm_rad = 5000.0f;
  ASSERT_TRUE(group_->SetGains(huge));
  for (int k = 0; k < 10; ++k) Step();
  EXPECT_EQ(group_->GainsPending(), 0);
  for (int i = 0; i < 5; ++i) EXPECT_EQ(group_->can_stats(i).gain_writes_refused, 1u) << i;
  EXPECT_NEAR(gains(0)[0], 9.0, 1e-6);
  // Invalid sets are refused by the group itself.
  GainsRequest bad;
  bad.velocity_kp_Nms_rad = -1.0f;
  EXPECT_FALSE(group_->SetGains(bad));
  EXPECT_FALSE(group_->SetGains(GainsRequest{}));
}

// Gain writes that go unanswered: sent again after the timeout and a quiet period, and given
// up after the retries (1 + 3 sends, 100 ms apart: 350 ms), so GainsPending() cannot stay
// above 0 for ever and GainsFailed() says who has not taken them. A later set is judged afresh.
TEST_F(CanGroupTest, UnansweredGainWritesAreRetriedThenGivenUp) {
  Make(4);
  for (int k = 0; k < 3; ++k) ASSERT_EQ(Step().status, CycleStatus::kOk);
  GainsRequest g;
  g.position_kp_Nm_rad = 8.0f;
  ASSERT_TRUE(group_->SetGains(g));
  sim_->can_bus().SetLoss(1.0, 3);  // nothing arrives anywhere
  for (int k = 0; k < 30; ++k) Step();
  EXPECT_EQ(group_->GainsPending(), 4);  // at 300 ms: still retrying
  for (int k = 0; k < 20; ++k) Step();
  EXPECT_EQ(group_->GainsPending(), 0);
  EXPECT_EQ(group_->GainsFailed(), 4);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(group_->can_stats(i).gain_writes, 4u) << i;  // 1 + 3 retries
    EXPECT_EQ(group_->can_stats(i).gain_writes_timed_out, 4u) << i;
    EXPECT_EQ(group_->can_stats(i).gain_writes_given_up, 1u) << i;
  }
  // The bus back: a new set goes and is taken by all.
  sim_->can_bus().SetLoss(0, 3);
  for (int k = 0; k < 5; ++k) Step();
  GainsRequest again;
  again.position_kp_Nm_rad = 8.5f;
  ASSERT_TRUE(group_->SetGains(again));
  EXPECT_EQ(group_->GainsFailed(), 0);
  for (int k = 0; k < 5; ++k) Step();
  EXPECT_EQ(group_->GainsPending(), 0);
  EXPECT_EQ(group_->GainsFailed(), 0);
  double kp = 0;
  sim_->chain().module(3).WithConfig([&](vcan_sim::FirmwareConfig* c) { kp = c->position.kp; });
  EXPECT_NEAR(kp, 8.5, 1e-6);
}

TEST_F(CanGroupTest, BusOffIsDetectedAndRecovered) {
  Make(3);
  for (int k = 0; k < 3; ++k) ASSERT_EQ(Step().status, CycleStatus::kOk);
  Events();
  ASSERT_TRUE(sim_->can_bus().ForceBusOff("host", true));  // automatic restart after 100 ms
  EXPECT_EQ(Step().status, CycleStatus::kSendFailed);
  EXPECT_EQ(group_->bus_state(), CanBusState::kBusOff);
  std::vector<CanEvent> e = Events();
  ASSERT_FALSE(e.empty());
  EXPECT_EQ(e[0].kind, CanEvent::Kind::kBusState);
  EXPECT_EQ(e[0].bus_state, CanBusState::kBusOff);
  int failed = 1;
  while (Step().status == CycleStatus::kSendFailed && failed < 100) ++failed;
  EXPECT_GE(failed, 9);  // 100 ms at 10 ms per cycle
  EXPECT_LE(failed, 12);
  EXPECT_EQ(group_->bus_state(), CanBusState::kErrorActive);
  EXPECT_EQ(Step().status, CycleStatus::kOk);
  bool recovered = false;
  for (const CanEvent& ev : Events()) recovered |= ev.kind == CanEvent::Kind::kBusState && ev.bus_state == CanBusState::kErrorActive;
  EXPECT_TRUE(recovered);
  EXPECT_GT(group_->stats().sync_refused, 8u);
}

// The yarp-devices #246 failure: frames queued before a stop must not reach a module after the
// restart.
TEST_F(CanGroupTest, FlushDropsQueuedFramesAndNothingStaleReachesAModule) {
  Make(6);
  for (int k = 0; k < 3; ++k) ASSERT_EQ(Step().status, CycleStatus::kOk);  // sequences 1..3
  auto sniffer = sim_->emulator().ConnectCan("sniffer");
  // Cycle 4 with a deadline the bus cannot meet: after 0.25 ms most of its RPDO1s and the SYNC
  // are still queued.
  const int64_t start = sim_->time().NowNs();
  for (JointCommand& c : commands_) {
    c.position_rad = 0.9f;  // a command that must never be applied
    c.expires_ns = start + 50 * kMs;
  }
  const CycleResult stale = group_->Cycle(commands_, start + 250'000, feedback_);
  EXPECT_EQ(stale.status, CycleStatus::kNoFeedback);
  group_->Flush();
  const int64_t flushed_at = sim_->time().NowNs();
  EXPECT_GE(group_->stats().frames_flushed, 4u);  // of 6 RPDO1s + 1 SYNC
  sim_->Run(0.05);  // time in which the queue would have drained
  group_->Resume();
  // The first cycle after Resume: a command for module 0 only.
  const int64_t t = sim_->time().NowNs();
  for (JointCommand& c : commands_) c.expires_ns = 0;
  commands_[0].position_rad = 0.0f;
  commands_[0].expires_ns = t + 50 * kMs;
  EXPECT_EQ(group_->Cycle(commands_, t + 5 * kMs, feedback_).status, CycleStatus::kOk);
  EXPECT_EQ(group_->stats().releases_sent, 5u);
  for (int k = 0; k < 3; ++k) Step(0.0f);
  std::vector<CanRxFrame> rx(4096);
  const size_t n = sniffer->Poll(rx);
  int stale_before = 0, stale_after = 0, syncs_after = 0, acked_stale = 0;
  for (size_t i = 0; i < n; ++i) {
    const CanFrame& f = rx[i].frame;
    const canopen::CobIdInfo info = canopen::ClassifyCobId(f.id());
    // The frame on the wire when Flush() came ends after it (a controller cannot abort a frame
    // mid-transmission): 135 us at most.
    if (info.service == canopen::Service::kRpdo && f.data[6] == 4) {
      (rx[i].timestamp_ns <= flushed_at + 135'000 ? stale_before : stale_after)++;
    }
    if (info.service == canopen::Service::kSync && rx[i].timestamp_ns > flushed_at) ++syncs_after;
    if (info.service == canopen::Service::kTpdo && info.pdo_number == 1 && rx[i].timestamp_ns > flushed_at &&
        f.data[6] == 4) {
      ++acked_stale;
    }
  }
  EXPECT_GE(stale_before, 1);  // some of cycle 4 reached modules before the stop: buffered there
  EXPECT_EQ(stale_after, 0);   // nothing queued before the stop went out after it
  EXPECT_EQ(syncs_after, 4);   // only the SYNCs of the cycles after Resume
  EXPECT_EQ(acked_stale, 0);   // and no module ever applied sequence 4
  for (int i = 0; i < 6; ++i) {
    const double p = sim_->chain().module(i).firmware_status().position_command_rad;
    EXPECT_FALSE(std::abs(p - 0.9) < 1e-3) << "chain index " << i;  // NaN (released) or 0
  }
}

TEST(CanGroupHubTest, FlushTxDropsWhatTheHubStillHolds) {
  // Real time through the Unix-socket hub: a babbling node holds the bus, so what the client
  // sends waits in the hub's queue; FlushTx drops it there.
  auto s = CanScenario(2, 43);
  s.set_realtime(true);
  const std::string path = ::testing::TempDir() + "snake-can-flush-" + std::to_string(::getpid()) + ".sock";
  s.mutable_transports()->mutable_can()->set_mode("hub");
  s.mutable_transports()->mutable_can()->set_hub_path(path);
  vcan_sim::Emulator emu(s);
  emu.set_status_sink([](const std::string&) {});
  auto sniffer = emu.can_bus()->Connect("sniffer");
  std::thread runner([&] { emu.Run(); });
  {
    vcan_sim::UnixCanClient client(path);
    for (int i = 0; i < 200 && emu.can_hub()->clients() == 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    ASSERT_EQ(emu.can_hub()->clients(), 1u);
    emu.can_bus()->AddBabbler(protocol::MakeCanFrame(0x001, {0xff, 0xff}), emu.can_bus()->now_s(), 0.1);
    for (uint8_t k = 0; k < 10; ++k) ASSERT_TRUE(client.TrySend(protocol::MakeCanFrame(0x123, {k})));
    client.FlushTx();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(client.TrySend(protocol::MakeCanFrame(0x124, {0xaa})));  // after the flush: goes out
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  emu.Stop();
  runner.join();
  std::vector<CanRxFrame> rx(1 << 16);
  int stale = 0, fresh = 0;
  for (;;) {
    const size_t n = sniffer->Poll(rx);
    for (size_t i = 0; i < n; ++i) {
      stale += rx[i].frame.id() == 0x123;
      fresh += rx[i].frame.id() == 0x124;
    }
    if (n < rx.size()) break;
  }
  EXPECT_EQ(sniffer->stats().rx_dropped, 0u);  // the sniffer saw everything
  EXPECT_EQ(stale, 0);
  EXPECT_EQ(fresh, 1);
}

// Decorators that keep the emulator's own allocations (simulated time advancing, the in-process
// bus's queues) out of the count: the guard measures CanGroup and CanopenMaster only.
class UncountedBus final : public CanBus {
 public:
  explicit UncountedBus(CanBus& inner) : inner_(inner) {}
  bool TrySend(const CanFrame& f) override {
    snake::testing::UncountedScope u;
    return inner_.TrySend(f);
  }
  size_t Poll(std::span<CanRxFrame> out) override {
    snake::testing::UncountedScope u;
    return inner_.Poll(out);
  }
  size_t FlushTx() override {
    snake::testing::UncountedScope u;
    return inner_.FlushTx();
  }
  CanBusStats stats() const override {
    snake::testing::UncountedScope u;
    return inner_.stats();
  }
  std::string name() const override { return inner_.name(); }

 private:
  CanBus& inner_;
};

class UncountedTime final : public TimeSource {
 public:
  explicit UncountedTime(TimeSource& inner) : inner_(inner) {}
  int64_t NowNs() override { return inner_.NowNs(); }
  void SleepUntilNs(int64_t t) override {
    snake::testing::UncountedScope u;
    inner_.SleepUntilNs(t);
  }

 private:
  TimeSource& inner_;
};

TEST(CanGroupAllocationTest, CycleAllocatesNothing) {
  CanSim sim(6, 44);
  const AutonumberReport r = sim.Number();
  ASSERT_TRUE(r.ok) << r.Summary();
  UncountedBus bus(sim.bus());
  UncountedTime time(sim.time());
  CanopenMaster master(bus, time);
  CanGroup::Options o;
  o.node_ids = r.node_ids();
  CanGroup group(master, o);
  group.Start();
  std::vector<JointCommand> cmd(6);
  std::vector<JointFeedback> fb(6);
  std::array<CanEvent, 16> events;
  const auto cycles = [&](int n) {
    for (int k = 0; k < n; ++k) {
      const int64_t start = time.NowNs();
      for (JointCommand& c : cmd) {
        c.torque_Nm = 0.01f;
        c.expires_ns = k % 7 == 3 ? start - 1 : start + 50 * kMs;  // some stale ones too
      }
      group.Cycle(cmd, start + 5 * kMs, fb);
      master.TakeEvents(events);
      time.SleepUntilNs(start + 10 * kMs);
    }
  };
  cycles(3);
  {
    snake::testing::LimitMalloc guard;
    cycles(30);
    sim.can_bus().SetLoss(0.2, 5);  // partial cycles, counter gaps, lost commands
    cycles(30);
    sim.can_bus().SetLoss(0, 5);
    sim.chain().module(2).Reboot(sim.chain().time_s());  // boot-up event and reboot detection
    cycles(10);
    GainsRequest g;
    g.position_kp_Nm_rad = 7.0f;
    EXPECT_TRUE(group.SetGains(g));  // SDO writes from the cycle
    cycles(10);
    group.Flush();
    group.Resume();
    cycles(5);
    EXPECT_EQ(guard.allocations(), 0);
  }
  EXPECT_EQ(group.link_stats(2).reboots, 1u);
  EXPECT_EQ(group.stats().flushes, 1u);
  EXPECT_EQ(group.GainsPending(), 0);
}

}  // namespace
}  // namespace snake::drivers
