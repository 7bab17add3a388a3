// The CiA 305 LSS master against vcan_sim's unconfigured modules, in simulated time: fastscan
// (with and without known identity words), selective switch, configure node-ID, store, inquire.
#include "snake/drivers/lss_master.h"

#include <set>
#include <tuple>

#include <gtest/gtest.h>

#include "can_sim_fixture.h"

namespace snake::drivers {
namespace {

using protocol::canopen::kUnconfiguredNodeId;
using protocol::canopen::NmtCommand;
using testing::CanSim;
namespace lss = protocol::lss;

lss::Identity IdentityOf(const vcan_sim::ModuleIdentity& m) {
  return {m.vendor_id, m.product_code, m.revision, m.serial};
}

std::set<std::tuple<uint32_t, uint32_t, uint32_t, uint32_t>> Keys(const std::vector<lss::Identity>& ids) {
  std::set<std::tuple<uint32_t, uint32_t, uint32_t, uint32_t>> s;
  for (const lss::Identity& i : ids) s.insert({i.vendor_id, i.product_code, i.revision, i.serial});
  return s;
}

TEST(LssMasterTest, FastscanFindsEveryUnconfiguredModuleWithKnownWords) {
  CanSim sim(4, 31);
  LssMaster lss(sim.master(), sim.KnownLss());
  std::vector<lss::Identity> found, truth;
  for (int i = 0; i < 4; ++i) truth.push_back(IdentityOf(sim.chain().module(i).identity()));
  for (int k = 0; k < 4; ++k) {
    const LssMaster::FastscanResult r = lss.Fastscan();
    ASSERT_TRUE(r.found()) << "scan " << k;
    EXPECT_EQ(r.requests, 1 + 3 + 33);  // reset, three known words, 32 bits + check of the serial
    found.push_back(r.identity);
    ASSERT_TRUE(lss.ConfigureNodeId(static_cast<uint8_t>(10 + k)).ok());
    ASSERT_TRUE(lss.SwitchGlobal(lss::Mode::kWaiting));
  }
  EXPECT_EQ(Keys(found), Keys(truth));
  EXPECT_EQ(lss.Fastscan().result, lss::FastscanMaster::Result::kNoSlave);
}

TEST(LssMasterTest, FastscanWithoutKnownWordsScansEveryBit) {
  CanSim sim(2, 32);
  LssMaster lss(sim.master());
  const int64_t t0 = sim.time().NowNs();
  const LssMaster::FastscanResult r = lss.Fastscan();
  ASSERT_TRUE(r.found());
  EXPECT_EQ(r.requests, 1 + 4 * 33);
  // Every step waits the whole 2 ms window: 133 x 2 ms of bus time (simulated).
  EXPECT_NEAR(static_cast<double>(sim.time().NowNs() - t0) * 1e-9, 133 * 0.002, 0.01);
  bool known = false;
  for (int i = 0; i < 2; ++i) known |= IdentityOf(sim.chain().module(i).identity()) == r.identity;
  EXPECT_TRUE(known);
}

TEST(LssMasterTest, ConfigureStoreAndInquire) {
  CanSim sim(3, 33);
  LssMaster lss(sim.master(), sim.KnownLss());
  const LssMaster::FastscanResult r = lss.Fastscan();
  ASSERT_TRUE(r.found());
  lss::Identity inquired;
  ASSERT_TRUE(lss.InquireIdentity(&inquired).ok());
  EXPECT_EQ(inquired, r.identity);
  uint8_t node = 0;
  ASSERT_TRUE(lss.InquireNodeId(&node).ok());
  EXPECT_EQ(node, kUnconfiguredNodeId);
  ASSERT_TRUE(lss.ConfigureNodeId(9).ok());
  ASSERT_TRUE(lss.StoreConfiguration().ok());
  ASSERT_TRUE(lss.SwitchGlobal(lss::Mode::kWaiting));
  int index = -1;
  for (int i = 0; i < 3; ++i) {
    if (IdentityOf(sim.chain().module(i).identity()) == r.identity) index = i;
  }
  ASSERT_GE(index, 0);
  EXPECT_EQ(sim.node(index).lss().stored_node_id(), 9);
  EXPECT_EQ(sim.node(index).node_id(), kUnconfiguredNodeId);  // not before reset communication
  ASSERT_TRUE(sim.master().SendNmt(NmtCommand::kResetCommunication, 0));
  sim.Run(0.01);
  EXPECT_EQ(sim.node(index).node_id(), 9);
  EXPECT_EQ(sim.master().node(9).boot_ups, 1u);
}

TEST(LssMasterTest, SelectiveSwitchAddressesOneModule) {
  CanSim sim(3, 34);
  LssMaster lss(sim.master());
  const lss::Identity target = IdentityOf(sim.chain().module(1).identity());
  ASSERT_TRUE(lss.SwitchSelective(target).ok());
  ASSERT_TRUE(lss.ConfigureNodeId(42).ok());
  ASSERT_TRUE(lss.SwitchGlobal(lss::Mode::kWaiting));
  ASSERT_TRUE(sim.master().SendNmt(NmtCommand::kResetCommunication, 0));
  sim.Run(0.01);
  EXPECT_EQ(sim.node(0).node_id(), kUnconfiguredNodeId);
  EXPECT_EQ(sim.node(1).node_id(), 42);
  EXPECT_EQ(sim.node(2).node_id(), kUnconfiguredNodeId);
  // An identity nobody has: no answer.
  lss::Identity nobody = target;
  nobody.serial ^= 0x1;
  EXPECT_EQ(lss.SwitchSelective(nobody).status, LssMaster::Status::kTimeout);
}

TEST(LssMasterTest, RefusalsAndSilenceAreTold) {
  CanSim sim(1, 35);
  LssMaster lss(sim.master());
  // Nobody in configuration mode: configure is not answered.
  const int64_t t0 = sim.time().NowNs();
  EXPECT_EQ(lss.ConfigureNodeId(3).status, LssMaster::Status::kTimeout);
  EXPECT_NEAR(static_cast<double>(sim.time().NowNs() - t0) * 1e-9, lss.options().response_timeout_s, 2e-4);
  // Node-ID 0 is out of range: the module answers with error 1.
  ASSERT_TRUE(lss.SwitchSelective(IdentityOf(sim.chain().module(0).identity())).ok());
  const LssMaster::Reply r = lss.ConfigureNodeId(0);
  EXPECT_EQ(r.status, LssMaster::Status::kRefused);
  EXPECT_EQ(r.error, 1);
  EXPECT_STREQ(ToString(r.status), "refused");
  // Options are checked.
  EXPECT_THROW(LssMaster(sim.master(), LssMaster::Options{0, 0.002, {}}), std::invalid_argument);
}

}  // namespace
}  // namespace snake::drivers
