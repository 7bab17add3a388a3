#include "snake/protocol/lss.h"

#include <algorithm>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "snake/protocol/canopen.h"

namespace snake::protocol::lss {
namespace {

std::string Hex(const CanFrame& f) { return FormatCanFrame(f); }

constexpr uint8_t kUnconfigured = canopen::kUnconfiguredNodeId;

TEST(LssCodecTest, GoldenRequests) {
  EXPECT_EQ(Hex(SwitchGlobal(Mode::kConfiguration)), "7e5#0401000000000000");
  EXPECT_EQ(Hex(SwitchGlobal(Mode::kWaiting)), "7e5#0400000000000000");
  const auto sel = SwitchSelective({0x53454153, 0x00000001, 0x00010000, 0x12345678});
  EXPECT_EQ(Hex(sel[0]), "7e5#4053414553000000");
  EXPECT_EQ(Hex(sel[1]), "7e5#4101000000000000");
  EXPECT_EQ(Hex(sel[2]), "7e5#4200000100000000");
  EXPECT_EQ(Hex(sel[3]), "7e5#4378563412000000");
  EXPECT_EQ(Hex(ConfigureNodeId(5)), "7e5#1105000000000000");
  EXPECT_EQ(Hex(StoreConfiguration()), "7e5#1700000000000000");
  EXPECT_EQ(Hex(Inquire(Cs::kInquireSerial)), "7e5#5d00000000000000");
  EXPECT_EQ(Hex(Fastscan(0, kFastscanReset, 0, 0)), "7e5#5100000000800000");
  EXPECT_EQ(Hex(Fastscan(0x12340000, 16, 3, 3)), "7e5#5100003412100303");
}

TEST(LssCodecTest, GoldenResponsesFromTheSlave) {
  Slave slave({0x53454153, 1, 0x00010000, 0x12345678}, kUnconfigured);
  CanFrame reply;
  ASSERT_TRUE(slave.OnFrame(Fastscan(0, kFastscanReset, 0, 0), &reply));
  EXPECT_EQ(Hex(reply), "7e4#4f00000000000000");
  EXPECT_FALSE(slave.OnFrame(SwitchGlobal(Mode::kConfiguration), &reply));  // no answer
  ASSERT_TRUE(slave.OnFrame(ConfigureNodeId(5), &reply));
  EXPECT_EQ(Hex(reply), "7e4#1100000000000000");
  ASSERT_TRUE(slave.OnFrame(ConfigureNodeId(0), &reply));
  EXPECT_EQ(Hex(reply), "7e4#1101000000000000");  // error 1: out of range
  ASSERT_TRUE(slave.OnFrame(Inquire(Cs::kInquireSerial), &reply));
  EXPECT_EQ(Hex(reply), "7e4#5d78563412000000");
  ASSERT_TRUE(slave.OnFrame(Inquire(Cs::kInquireVendor), &reply));
  EXPECT_EQ(Hex(reply), "7e4#5a53414553000000");
  ASSERT_TRUE(slave.OnFrame(Inquire(Cs::kInquireNodeId), &reply));
  EXPECT_EQ(Hex(reply), "7e4#5eff000000000000");  // still unconfigured until NMT reset
  ASSERT_TRUE(slave.OnFrame(StoreConfiguration(), &reply));
  EXPECT_EQ(Hex(reply), "7e4#1700000000000000");
}

TEST(LssCodecTest, DecodeRejectsBadFrames) {
  Message m;
  EXPECT_EQ(DecodeRequest(ParseCanFrame("7e4#0401000000000000"), &m), DecodeStatus::kWrongId);
  EXPECT_EQ(DecodeRequest(ParseCanFrame("7e5#0401"), &m), DecodeStatus::kBadLength);
  EXPECT_EQ(DecodeRequest(ParseCanFrame("7e5#9900000000000000"), &m), DecodeStatus::kUnsupported);
  EXPECT_EQ(DecodeRequest(ParseCanFrame("7e5#5100000000200000"), &m), DecodeStatus::kOutOfRange);
  EXPECT_EQ(DecodeRequest(ParseCanFrame("7e5#5100000000000400"), &m), DecodeStatus::kOutOfRange);
}

TEST(LssSlaveTest, NodeIdTakesEffectOnResetAndSurvivesPowerCycleOnlyWhenStored) {
  Slave slave({1, 2, 3, 4}, kUnconfigured);
  CanFrame reply;
  slave.OnFrame(SwitchGlobal(Mode::kConfiguration), &reply);
  slave.OnFrame(ConfigureNodeId(9), &reply);
  EXPECT_EQ(slave.pending_node_id(), 9);
  EXPECT_EQ(slave.active_node_id(), kUnconfigured);
  slave.ApplyPendingNodeId();
  EXPECT_EQ(slave.active_node_id(), 9);
  slave.PowerCycle();  // not stored: back to unconfigured
  EXPECT_EQ(slave.active_node_id(), kUnconfigured);

  slave.OnFrame(SwitchGlobal(Mode::kConfiguration), &reply);
  slave.OnFrame(ConfigureNodeId(9), &reply);
  slave.OnFrame(StoreConfiguration(), &reply);
  EXPECT_EQ(slave.store_count(), 1u);
  slave.PowerCycle();
  EXPECT_EQ(slave.active_node_id(), 9);
  EXPECT_EQ(slave.mode(), Mode::kWaiting);
}

TEST(LssSlaveTest, ConfigurationServicesNeedConfigurationMode) {
  Slave slave({1, 2, 3, 4}, kUnconfigured);
  CanFrame reply;
  EXPECT_FALSE(slave.OnFrame(ConfigureNodeId(9), &reply));
  EXPECT_FALSE(slave.OnFrame(Inquire(Cs::kInquireSerial), &reply));
  EXPECT_FALSE(slave.OnFrame(StoreConfiguration(), &reply));
  EXPECT_EQ(slave.pending_node_id(), kUnconfigured);
}

TEST(LssSlaveTest, StoreNotSupportedIsReported) {
  Slave::Options o;
  o.can_store = false;
  Slave slave({1, 2, 3, 4}, kUnconfigured, o);
  CanFrame reply;
  slave.OnFrame(SwitchGlobal(Mode::kConfiguration), &reply);
  ASSERT_TRUE(slave.OnFrame(StoreConfiguration(), &reply));
  EXPECT_EQ(Hex(reply), "7e4#1701000000000000");
}

TEST(LssSlaveTest, SelectiveSwitchPicksExactlyOneSlave) {
  std::vector<Slave> slaves;
  for (uint32_t s = 1; s <= 4; ++s) slaves.emplace_back(Identity{7, 8, 9, s}, kUnconfigured);
  int answers = 0;
  for (const CanFrame& f : SwitchSelective({7, 8, 9, 3})) {
    for (auto& s : slaves) {
      CanFrame reply;
      if (s.OnFrame(f, &reply)) {
        ++answers;
        EXPECT_EQ(Hex(reply), "7e4#4400000000000000");
      }
    }
  }
  EXPECT_EQ(answers, 1);
  EXPECT_EQ(slaves[2].mode(), Mode::kConfiguration);
  EXPECT_EQ(slaves[0].mode(), Mode::kWaiting);
  // Out of order words select nobody.
  const auto sel = SwitchSelective({7, 8, 9, 1});
  CanFrame reply;
  EXPECT_FALSE(slaves[0].OnFrame(sel[0], &reply));
  EXPECT_FALSE(slaves[0].OnFrame(sel[2], &reply));
  EXPECT_FALSE(slaves[0].OnFrame(sel[3], &reply));
  EXPECT_EQ(slaves[0].mode(), Mode::kWaiting);
}

// Runs fastscan rounds against `slaves` until none is left; after each find, the master gives
// the slave the next node-ID (as the drivers will), which takes it out of later scans.
struct ScanResult {
  std::vector<Identity> found;
  FastscanMaster::Result last = FastscanMaster::Result::kRunning;
  int requests = 0;
};
ScanResult ScanAll(std::vector<Slave>& slaves, FastscanMaster::Options options, int max_rounds) {
  ScanResult result;
  double now = 0;
  for (int round = 0; round < max_rounds; ++round) {
    FastscanMaster master(options);
    CanFrame out;
    auto step = master.Start(now, &out);
    while (step.result == FastscanMaster::Result::kRunning) {
      if (step.send) {
        for (auto& s : slaves) {
          CanFrame reply;
          if (s.OnFrame(out, &reply)) master.OnFrame(reply, now, &out);
        }
      }
      now += options.response_timeout_s;
      step = master.Poll(now, &out);
    }
    result.requests += master.requests_sent();
    result.last = step.result;
    if (step.result != FastscanMaster::Result::kFound) break;
    result.found.push_back(master.identity());
    CanFrame reply;
    int configuring = 0;
    for (auto& s : slaves) {
      if (s.mode() == Mode::kConfiguration) {
        ++configuring;
        s.OnFrame(ConfigureNodeId(static_cast<uint8_t>(10 + result.found.size())), &reply);
      }
    }
    EXPECT_EQ(configuring, 1) << "fastscan must leave exactly one slave in configuration mode";
    for (auto& s : slaves) s.OnFrame(SwitchGlobal(Mode::kWaiting), &reply);
  }
  return result;
}

class FastscanTest : public ::testing::TestWithParam<int> {};

TEST_P(FastscanTest, FindsEveryUnconfiguredSlaveInIdentityOrder) {
  const int n = GetParam();
  std::mt19937 rng(static_cast<unsigned>(1000 + n));
  std::vector<Identity> ids;
  std::vector<Slave> slaves;
  for (int i = 0; i < n; ++i) {
    // Full 128-bit identities, all different.
    Identity id{static_cast<uint32_t>(rng()), static_cast<uint32_t>(rng()),
                static_cast<uint32_t>(rng()), static_cast<uint32_t>(rng())};
    ids.push_back(id);
    slaves.emplace_back(id, kUnconfigured);
  }
  const ScanResult r = ScanAll(slaves, {}, n + 1);
  EXPECT_EQ(r.last, FastscanMaster::Result::kNoSlave);
  std::sort(ids.begin(), ids.end(), [](const Identity& a, const Identity& b) {
    for (int w = 0; w < 4; ++w) {
      if (a.word(w) != b.word(w)) return a.word(w) < b.word(w);
    }
    return false;
  });
  EXPECT_EQ(r.found, ids);
  // Per slave: one reset, 4 x 32 bit steps and 4 verifications; one final empty reset.
  EXPECT_EQ(r.requests, n * (1 + 4 * 33) + 1);
  for (const auto& s : slaves) EXPECT_NE(s.pending_node_id(), kUnconfigured);
}

INSTANTIATE_TEST_SUITE_P(ChainSizes, FastscanTest, ::testing::Values(1, 2, 16));

TEST(FastscanKnownWordsTest, SixtyFourModulesOfOneProductLine) {
  std::mt19937 rng(64);
  std::vector<Slave> slaves;
  std::vector<uint32_t> serials;
  for (int i = 0; i < 64; ++i) {
    serials.push_back(static_cast<uint32_t>(rng()));
    slaves.emplace_back(Identity{0x53454153, 1, 0x00010000, serials.back()}, kUnconfigured);
  }
  FastscanMaster::Options o;
  o.known = {0x53454153u, 1u, 0x00010000u, std::nullopt};
  const ScanResult r = ScanAll(slaves, o, 65);
  ASSERT_EQ(r.found.size(), 64u);
  std::sort(serials.begin(), serials.end());
  for (size_t i = 0; i < 64; ++i) EXPECT_EQ(r.found[i].serial, serials[i]);
  // Known words cost one verification each: 1 + 3 + 33 requests per module.
  EXPECT_EQ(r.requests, 64 * 37 + 1);
}

TEST(FastscanKnownWordsTest, WrongKnownVendorIsAMismatch) {
  std::vector<Slave> slaves;
  slaves.emplace_back(Identity{1, 2, 3, 4}, kUnconfigured);
  FastscanMaster::Options o;
  o.known = {99u, std::nullopt, std::nullopt, std::nullopt};
  const ScanResult r = ScanAll(slaves, o, 2);
  EXPECT_TRUE(r.found.empty());
  EXPECT_EQ(r.last, FastscanMaster::Result::kMismatch);
}

TEST(FastscanKnownWordsTest, ConfiguredSlavesStayOutUnlessTold) {
  std::vector<Slave> slaves;
  slaves.emplace_back(Identity{1, 2, 3, 4}, 5);  // already node 5
  EXPECT_EQ(ScanAll(slaves, {}, 2).last, FastscanMaster::Result::kNoSlave);

  // Modules that all ship with node-ID 1: while they keep it they answer fastscan; once given
  // their own IDs they drop out, so every module is found exactly once.
  Slave::Options so;
  so.fastscan_node_id = 1;
  std::vector<Slave> dupes;
  dupes.emplace_back(Identity{1, 2, 3, 40}, 1, so);
  dupes.emplace_back(Identity{1, 2, 3, 30}, 1, so);
  dupes.emplace_back(Identity{1, 2, 3, 50}, 1, so);
  const ScanResult r = ScanAll(dupes, {}, 4);
  ASSERT_EQ(r.found.size(), 3u);
  EXPECT_EQ(r.found[0].serial, 30u);
  EXPECT_EQ(r.found[1].serial, 40u);
  EXPECT_EQ(r.found[2].serial, 50u);
  EXPECT_EQ(r.last, FastscanMaster::Result::kNoSlave);
}

}  // namespace
}  // namespace snake::protocol::lss
