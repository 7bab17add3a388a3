// Discovery and physical-order autonumbering on CAN against vcan_sim's modules: LSS fastscan,
// SDO reads of identity and neighbours, renumbering in chain order, and every failure report.
#include "snake/drivers/can_autonumber.h"

#include <chrono>
#include <cstdio>
#include <functional>
#include <memory>
#include <map>
#include <set>
#include <thread>

#include <gtest/gtest.h>

#include "can_sim_fixture.h"
#include "snake/testing/vcan.h"
#include "snake/drivers/can_group.h"
#include "snake/drivers/socketcan_bus.h"
#include "snake/vcan_sim/canopen_node.h"
#include "snake/vcan_sim/sim_can_bus.h"
#include "snake/vcan_sim/transports.h"

namespace snake::drivers {
namespace {

using testing::CanScenario;
using testing::CanSim;
namespace lss = protocol::lss;

std::vector<uint8_t> OneTo(int n) {
  std::vector<uint8_t> v;
  for (int i = 1; i <= n; ++i) v.push_back(static_cast<uint8_t>(i));
  return v;
}

std::vector<uint32_t> RegistryOrder(const Registry& r) {
  std::vector<uint32_t> s;
  for (const ModuleRecord* m : r.Ordered()) s.push_back(m->identity.serial);
  return s;
}

// Gives module `chain_index` another node-ID behind the master's back (LSS selective switch,
// configure, store, reset communication), as a module moved from another chain would be.
void SetNodeId(CanSim& sim, int chain_index, uint8_t node_id) {
  LssMaster lss(sim.master());
  const vcan_sim::ModuleIdentity& id = sim.chain().module(chain_index).identity();
  ASSERT_TRUE(lss.SwitchSelective({id.vendor_id, id.product_code, id.revision, id.serial}).ok());
  ASSERT_TRUE(lss.ConfigureNodeId(node_id).ok());
  ASSERT_TRUE(lss.StoreConfiguration().ok());
  ASSERT_TRUE(lss.SwitchGlobal(lss::Mode::kWaiting));
  ASSERT_TRUE(sim.master().SendNmt(protocol::canopen::NmtCommand::kResetCommunication, 0));
  sim.Run(0.02);
}

TEST(CanAutonumberTest, ShuffledSerialsGiveThePhysicalOrderInProcess) {
  for (uint64_t seed : {5u, 11u}) {
    CanSim sim(16, seed);
    const std::vector<uint32_t> truth = sim.PhysicalSerials();
    ASSERT_FALSE(std::is_sorted(truth.begin(), truth.end()));  // the order has to be found
    const AutonumberReport r = sim.Number();
    ASSERT_TRUE(r.ok) << r.Summary();
    EXPECT_EQ(r.found_by_fastscan, 16);
    EXPECT_EQ(r.found_configured, 0);
    EXPECT_TRUE(r.renumbered);
    EXPECT_EQ(r.order.order, truth);
    EXPECT_EQ(RegistryOrder(sim.registry()), truth);
    EXPECT_EQ(r.node_ids(), OneTo(16));
    for (int i = 0; i < 16; ++i) {
      // What the modules themselves hold: active and stored node-ID = chain index + 1.
      EXPECT_EQ(sim.node(i).node_id(), i + 1) << "chain index " << i;
      EXPECT_EQ(sim.node(i).lss().stored_node_id(), i + 1) << "chain index " << i;
      const ModuleRecord* m = sim.registry().Find(truth[static_cast<size_t>(i)]);
      ASSERT_NE(m, nullptr);
      EXPECT_EQ(m->node_id, i + 1);
      EXPECT_EQ(m->chain_index, i);
      EXPECT_EQ(m->identity.mac, sim.chain().module(i).identity().mac);
      EXPECT_EQ(m->firmware, sim.chain().module(i).identity().firmware_version);
    }
    // The head and tail types agree with the order found.
    EXPECT_EQ(sim.registry().Ordered().front()->identity.type, 1);
    EXPECT_EQ(sim.registry().Ordered().back()->identity.type, 3);
    // Known vendor, product and revision: 1 + 3 + 33 fastscan steps per module, plus the final
    // empty scan (CAN.md section 7).
    EXPECT_GE(r.lss_requests, 16 * 37 + 1);
  }
}

// Real time: the emulator runs paced on its own thread and the master talks to it over `bus`
// (the cross-process hub or SocketCAN) with the monotonic clock. Numbers the shuffled chain,
// then runs cyclic I/O on the same bus.
void NumberInRealTime(vcan_sim::Emulator& emu, const std::function<std::unique_ptr<CanBus>()>& connect) {
  emu.set_status_sink([](const std::string&) {});
  while (emu.now_s() < 0.3) emu.Tick();  // neighbour tables first, as fast as possible
  std::vector<uint32_t> truth;
  for (int i = 0; i < emu.chain().size(); ++i) truth.push_back(emu.chain().module(i).identity().serial);
  const int n = emu.chain().size();
  std::thread runner([&] { emu.Run(); });
  try {
    const std::unique_ptr<CanBus> bus = connect();
    CanopenMaster master(*bus, MonotonicClock::Instance());
    Registry registry;
    CanAutonumber::Options o;
    o.expected_count = n;
    const vcan_sim::ModuleIdentity& id = emu.chain().module(0).identity();
    o.lss.known = {id.vendor_id, id.product_code, id.revision, std::nullopt};
    // Real time on a shared, loaded machine (the emulator thread may be late by milliseconds):
    // wider LSS windows, more retries and longer SDO timeouts than a real bus needs.
    o.lss.fastscan_window_s = 0.01;
    o.fastscan_retries = 4;
    o.lss.response_timeout_s = 0.05;
    o.boot_wait_s = 0.1;
    o.sdo_retries = 3;
    CanAutonumber a(master, registry, o);
    // An overloaded host can starve the emulator thread for longer than an LSS window, and a
    // daemon then runs discovery again: a second Run() starts from what the first left (modules
    // on temporary node-IDs answer as configured ones).
    AutonumberReport r = a.Run();
    for (int attempt = 1; attempt < 3 && !r.ok; ++attempt) {
      std::printf("%s run %d did not number the chain (host overloaded?):\n%s", bus->name().c_str(), attempt,
                  r.Summary().c_str());
      r = a.Run();
    }
    EXPECT_TRUE(r.ok) << r.Summary();
    EXPECT_EQ(r.order.order, truth);
    EXPECT_EQ(r.node_ids(), OneTo(n));
    if (r.ok) {
      CanGroup::Options go;
      go.node_ids = r.node_ids();
      CanGroup group(master, go);
      group.Start();
      std::vector<JointCommand> cmd(static_cast<size_t>(n));
      std::vector<JointFeedback> fb(static_cast<size_t>(n));
      int ok = 0;
      for (int k = 0; k < 20; ++k) {
        const int64_t now = MonotonicClock::Instance().NowNs();
        ok += group.Cycle(cmd, now + 20'000'000, fb).status == CycleStatus::kOk;
      }
      EXPECT_GE(ok, 10);  // real time on a loaded machine: most, not necessarily all
    }
  } catch (const std::exception& e) {
    ADD_FAILURE() << e.what();
  }
  emu.Stop();
  runner.join();
  for (int i = 0; i < n; ++i) EXPECT_EQ(emu.can_network()->node(i).node_id(), i + 1);
}

TEST(CanAutonumberTest, ShuffledSerialsGiveThePhysicalOrderOverTheHub) {
  auto s = CanScenario(6, 23);
  s.set_realtime(true);
  const std::string path = ::testing::TempDir() + "snake-can-autonumber-" + std::to_string(::getpid()) + ".sock";
  s.mutable_transports()->mutable_can()->set_mode("hub");
  s.mutable_transports()->mutable_can()->set_hub_path(path);
  vcan_sim::Emulator emu(s);
  NumberInRealTime(emu, [&] { return std::make_unique<vcan_sim::UnixCanClient>(path); });
}

// The same over a real SocketCAN vcan interface: the emulator's modules on one raw socket, the
// master on another. Runs where vcan0 exists, and in the vcan suite (tests/vcan/run, which
// fails it when vcan0 is missing); skipped with the reason elsewhere.
TEST(CanAutonumberTest, ShuffledSerialsGiveThePhysicalOrderOnSocketCan) {
  const char* iface = "vcan0";
  SNAKE_REQUIRE_VCAN_INTERFACE(iface);
  auto s = CanScenario(6, 29);
  s.set_realtime(true);
  s.mutable_transports()->mutable_can()->set_mode("socketcan");
  s.mutable_transports()->mutable_can()->set_interface(iface);
  vcan_sim::Emulator emu(s);
  NumberInRealTime(emu, [&] {
    SocketCanBus::Options so;
    so.interface = iface;
    return std::make_unique<SocketCanBus>(so);
  });
}

TEST(CanAutonumberTest, BrokenChainIsReportedAsSegments) {
  auto s = CanScenario(8, 7);
  CanSim sim(s, 0.0);
  sim.chain().CutLinkAfter(2);  // before the first announcements: modules 0-2 and 3-7
  sim.Run(0.3);
  const AutonumberReport r = sim.Number();
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.has(IssueKind::kBrokenChain)) << r.Summary();
  ASSERT_EQ(r.order.segments.size(), 2u) << r.Summary();
  const std::vector<uint32_t> truth = sim.PhysicalSerials();
  EXPECT_EQ(r.order.segments[0], std::vector<uint32_t>(truth.begin(), truth.begin() + 3));
  EXPECT_EQ(r.order.segments[1], std::vector<uint32_t>(truth.begin() + 3, truth.end()));
  // Nothing renumbered or stored: the modules keep their temporary node-IDs until power-off.
  EXPECT_FALSE(r.renumbered);
  for (int i = 0; i < 8; ++i) {
    EXPECT_GE(sim.node(i).node_id(), 120);
    EXPECT_EQ(sim.node(i).lss().stored_node_id(), protocol::canopen::kUnconfiguredNodeId);
  }
}

TEST(CanAutonumberTest, MissingModuleIsReported) {
  CanSim sim(6, 8);
  // Module 3's CAN controller is off the bus (it cannot send); its serial links still work,
  // so its neighbours report it.
  ASSERT_TRUE(sim.can_bus().ForceBusOff("module-3", false));
  const AutonumberReport r = sim.Number();
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.found_by_fastscan, 5);
  EXPECT_TRUE(r.has(IssueKind::kMissingModule)) << r.Summary();
  EXPECT_NE(r.Summary().find(SerialText(sim.PhysicalSerials()[3])), std::string::npos) << r.Summary();
}

TEST(CanAutonumberTest, DisagreeingNeighbourReportsAreReported) {
  auto s = CanScenario(6, 9);
  CanSim sim(s, 0.0);
  // Module 2 hears module 3 on its distal port, but module 3 hears module 1 on its proximal
  // port: a miswired harness. The port that owns a link is the first one listing it.
  using vcan_sim::Port;
  using vcan_sim::SerialLink;
  std::vector<SerialLink>& w = *sim.chain().mutable_wiring();
  w.clear();
  w.push_back(SerialLink{{0, Port::kDistal}, {1, Port::kProximal}, false, {}});
  w.push_back(SerialLink{{2, Port::kDistal}, {2, Port::kDistal}, true, {}});       // 2 sends nowhere
  w.push_back(SerialLink{{3, Port::kProximal}, {2, Port::kDistal}, false, {}});    // 3 -> 2
  w.push_back(SerialLink{{1, Port::kDistal}, {3, Port::kProximal}, false, {}});    // 1 -> 3
  w.push_back(SerialLink{{3, Port::kDistal}, {4, Port::kProximal}, false, {}});
  w.push_back(SerialLink{{4, Port::kDistal}, {5, Port::kProximal}, false, {}});
  sim.Run(0.3);
  const AutonumberReport r = sim.Number();
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.has(IssueKind::kDisagreement)) << r.Summary();
  EXPECT_FALSE(r.renumbered);
}

TEST(CanAutonumberTest, DuplicateIdentityIsReported) {
  CanSim sim(5, 10);
  // A sixth module with module 2's serial but another revision: LSS tells them apart (the
  // 128-bit address differs), the registry's identity (the serial) does not.
  vcan_sim::ModuleIdentity twin = sim.chain().module(2).identity();
  twin.revision += 1;
  vcan_sim::Module module(vcan_sim::ModuleConfig{}, twin, 99);
  vcan_sim::CanopenNode node(&module, vcan_sim::CanNodeOptions{});
  vcan_sim::SimCanBus& bus = sim.can_bus();
  const int handle = bus.AddNode("twin", [&](const protocol::CanFrame& f, double t) { node.OnFrame(f, t); });
  node.set_send([&bus, handle](const protocol::CanFrame& f, double at) { return bus.NodeSend(handle, f, at); });
  const AutonumberReport r = sim.Number();
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.found_by_fastscan, 6);
  EXPECT_TRUE(r.has(CanIssueKind::kDuplicateIdentity)) << r.Summary();
  EXPECT_NE(r.Summary().find("both report serial " + SerialText(twin.serial)), std::string::npos) << r.Summary();
}

TEST(CanAutonumberTest, SharedFactoryNodeIdIsResolved) {
  // Every module ships with node-ID 5 and answers fastscan while it holds it.
  auto s = CanScenario(8, 12);
  s.mutable_transports()->mutable_can()->set_initial_node_id(5);
  s.mutable_transports()->mutable_can()->set_fastscan_node_id(5);
  CanSim sim(s);
  for (int i = 0; i < 8; ++i) ASSERT_EQ(sim.node(i).node_id(), 5);
  const AutonumberReport r = sim.Number();
  ASSERT_TRUE(r.ok) << r.Summary();
  EXPECT_TRUE(r.has(CanIssueKind::kDuplicateNodeId));  // reported, as a warning
  EXPECT_NE(r.Summary().find("node-ID 5 was held by 8 modules"), std::string::npos) << r.Summary();
  EXPECT_EQ(r.order.order, sim.PhysicalSerials());
  for (int i = 0; i < 8; ++i) EXPECT_EQ(sim.node(i).node_id(), i + 1);
}

TEST(CanAutonumberTest, SharedStoredNodeIdIsDetectedAndResolved) {
  CanSim sim(6, 13);
  ASSERT_TRUE(sim.Number().ok);
  SetNodeId(sim, 4, 2);  // modules 1 and 4 both hold node-ID 2 now, stored
  ASSERT_EQ(sim.node(1).node_id(), 2);
  ASSERT_EQ(sim.node(4).node_id(), 2);
  Registry fresh;  // a restart of the daemon
  CanAutonumber::Options o = sim.AutonumberOptions();
  CanAutonumber a(sim.master(), fresh, o);
  const AutonumberReport r = a.Run();
  ASSERT_TRUE(r.ok) << r.Summary();
  EXPECT_TRUE(r.has(CanIssueKind::kDuplicateNodeId));
  EXPECT_NE(r.Summary().find("node 2: SDO answers collide"), std::string::npos) << r.Summary();
  EXPECT_EQ(r.order.order, sim.PhysicalSerials());
  for (int i = 0; i < 6; ++i) EXPECT_EQ(sim.node(i).node_id(), i + 1);
}

TEST(CanAutonumberTest, SharedStoredNodeIdWhileArmedIsRefused) {
  CanSim sim(4, 14);
  ASSERT_TRUE(sim.Number().ok);
  sim.registry().Arm();
  SetNodeId(sim, 3, 1);
  CanAutonumber a(sim.master(), sim.registry(), sim.AutonumberOptions());
  const AutonumberReport r = a.Run();
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.has(CanIssueKind::kDuplicateNodeId)) << r.Summary();
  EXPECT_TRUE(r.has(CanIssueKind::kArmedRefused)) << r.Summary();
}

TEST(CanAutonumberTest, RestartWithStoredNodeIdsFindsConfiguredModules) {
  CanSim sim(8, 15);
  ASSERT_TRUE(sim.Number().ok);
  // Power cycle: every module comes back with its stored node-ID; none answers fastscan.
  for (int i = 0; i < 8; ++i) sim.chain().module(i).Reboot(sim.chain().time_s());
  sim.Run(0.2);
  for (int i = 0; i < 8; ++i) ASSERT_EQ(sim.node(i).node_id(), i + 1);
  Registry fresh;
  CanAutonumber a(sim.master(), fresh, sim.AutonumberOptions());
  const AutonumberReport r = a.Run();
  ASSERT_TRUE(r.ok) << r.Summary();
  EXPECT_EQ(r.found_by_fastscan, 0);
  EXPECT_EQ(r.found_configured, 8);
  EXPECT_FALSE(r.renumbered);
  EXPECT_EQ(RegistryOrder(fresh), sim.PhysicalSerials());
  EXPECT_EQ(r.node_ids(), OneTo(8));
}

TEST(CanAutonumberTest, RestartFindsConfiguredModulesBySdoProbe) {
  CanSim sim(6, 20);
  ASSERT_TRUE(sim.Number().ok);
  // No reset communication, and a wait too short for a heartbeat: only the probe finds them.
  Registry fresh;
  CanAutonumber::Options o = sim.AutonumberOptions();
  o.reset_communication_first = false;
  o.boot_wait_s = 0.005;
  o.probe_node_ids = {1, 2, 3, 4, 5, 6, 7, 8};
  CanAutonumber a(sim.master(), fresh, o);
  const AutonumberReport r = a.Run();
  ASSERT_TRUE(r.ok) << r.Summary();
  EXPECT_EQ(r.found_configured, 6);
  EXPECT_FALSE(r.renumbered);
  EXPECT_EQ(RegistryOrder(fresh), sim.PhysicalSerials());
}

TEST(CanAutonumberTest, RestartRenumbersOnlyWhenTheOrderDiffers) {
  CanSim sim(6, 16);
  ASSERT_TRUE(sim.Number().ok);
  SetNodeId(sim, 1, 5);  // swap the node-IDs of chain indices 1 and 4
  SetNodeId(sim, 4, 2);
  Registry fresh;
  CanAutonumber a(sim.master(), fresh, sim.AutonumberOptions());
  const AutonumberReport r = a.Run();
  ASSERT_TRUE(r.ok) << r.Summary();
  EXPECT_TRUE(r.renumbered);
  EXPECT_EQ(r.found_configured, 6);
  int changed = 0;
  for (const CanAssignment& c : r.assignments) changed += c.previous_node_id != c.node_id;
  EXPECT_EQ(changed, 2);  // only the two that were out of order
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(sim.node(i).node_id(), i + 1);
    EXPECT_EQ(sim.node(i).lss().stored_node_id(), i + 1);
  }
}

TEST(CanAutonumberTest, ArmedChainIsNeverRenumberedOrReordered) {
  CanSim sim(6, 17);
  ASSERT_TRUE(sim.Number().ok);
  sim.registry().Arm();
  std::map<uint32_t, int> indices;
  for (const ModuleRecord& m : sim.registry().modules()) indices[m.identity.serial] = m.chain_index;
  // Node-IDs out of physical order behind the master's back.
  SetNodeId(sim, 1, 5);
  SetNodeId(sim, 4, 2);
  CanAutonumber a(sim.master(), sim.registry(), sim.AutonumberOptions());
  AutonumberReport r = a.Run();
  EXPECT_FALSE(r.ok);
  EXPECT_FALSE(r.renumbered);
  EXPECT_TRUE(r.has(CanIssueKind::kArmedRefused)) << r.Summary();
  EXPECT_EQ(sim.node(1).node_id(), 5);  // untouched
  EXPECT_EQ(sim.node(4).node_id(), 2);
  // A physical change (a broken link) while armed: reported, the indices stay.
  sim.chain().CutLinkAfter(2);
  sim.Run(0.8);  // the neighbour entries expire (0.5 s)
  r = a.Run();
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.has(IssueKind::kBrokenChain)) << r.Summary();
  EXPECT_TRUE(r.has(CanIssueKind::kArmedRefused)) << r.Summary();
  for (const ModuleRecord& m : sim.registry().modules()) EXPECT_EQ(m.chain_index, indices[m.identity.serial]);
}

TEST(CanAutonumberTest, ModuleRemovedAndReAddedHasItsIdentityChecked) {
  CanSim sim(5, 18);
  ASSERT_TRUE(sim.Number().ok);
  sim.registry().Arm();
  CanAutonumber a(sim.master(), sim.registry(), sim.AutonumberOptions());
  for (uint8_t id = 1; id <= 5; ++id) ASSERT_TRUE(sim.master().SendNmt(protocol::canopen::NmtCommand::kStart, id));
  sim.Run(0.3);
  SupervisionReport quiet = a.Supervise();
  EXPECT_TRUE(quiet.issues.empty()) << quiet.Summary();
  // Removed: module 2 (node 3) goes silent.
  vcan_sim::Module& m2 = sim.chain().module(2);
  vcan_sim::ModuleFaults f = m2.faults();
  f.dead = true;
  m2.SetFaults(f);
  sim.Run(0.5);
  SupervisionReport s = a.Supervise();
  EXPECT_TRUE(s.has(CanIssueKind::kModuleLost)) << s.Summary();
  EXPECT_NE(s.Summary().find("node 3 (module " + SerialText(m2.identity().serial) + ", chain index 2)"), std::string::npos)
      << s.Summary();
  EXPECT_TRUE(sim.master().node(3).lost);
  // Re-added: it boots (boot-up from node 3), its identity is read again and matches.
  f.dead = false;
  m2.SetFaults(f);
  m2.Reboot(sim.chain().time_s());
  sim.Run(0.05);
  s = a.Supervise();
  EXPECT_EQ(s.rejoined, std::vector<uint8_t>{3}) << s.Summary();
  EXPECT_TRUE(s.has(CanIssueKind::kRebooted));
  sim.Run(0.3);
  EXPECT_EQ(sim.node(2).nmt_state(), protocol::canopen::NmtState::kOperational);
  EXPECT_FALSE(sim.master().node(3).lost);
  EXPECT_EQ(sim.registry().Find(m2.identity().serial)->chain_index, 2);

  // Another module turns up on a node-ID of the chain (module 4 removed, a stranger with
  // node-ID 5 plugged in): reported, and left stopped.
  vcan_sim::Module& m4 = sim.chain().module(4);
  f = m4.faults();
  f.dead = true;
  m4.SetFaults(f);
  vcan_sim::ModuleIdentity stranger_id;
  stranger_id.serial = 0x5a5a5a5a;
  vcan_sim::Module stranger(vcan_sim::ModuleConfig{}, stranger_id, 77);
  vcan_sim::CanNodeOptions no;
  no.initial_node_id = 5;
  vcan_sim::CanopenNode node(&stranger, no);
  vcan_sim::SimCanBus& bus = sim.can_bus();
  const int handle = bus.AddNode("stranger", [&](const protocol::CanFrame& fr, double t) { node.OnFrame(fr, t); });
  node.set_send([&bus, handle](const protocol::CanFrame& fr, double at) { return bus.NodeSend(handle, fr, at); });
  sim.Run(0.01);
  node.Poll(sim.chain().time_s());  // power-on: boot-up from node 5
  sim.Run(0.01);
  s = a.Supervise();
  EXPECT_EQ(s.refused, std::vector<uint8_t>{5}) << s.Summary();
  EXPECT_TRUE(s.has(CanIssueKind::kIdentityChanged)) << s.Summary();
  EXPECT_NE(s.Summary().find("serial 5a5a5a5a, expected " + SerialText(m4.identity().serial)), std::string::npos)
      << s.Summary();
  sim.Run(0.01);
  EXPECT_EQ(node.nmt_state(), protocol::canopen::NmtState::kStopped);
  EXPECT_EQ(sim.registry().Find(m4.identity().serial)->chain_index, 4);  // the registry is unchanged
}

TEST(CanAutonumberTest, BadOptionsAreRefusedWithTheirName) {
  CanSim sim(1, 19);
  CanAutonumber::Options o;
  o.first_node_id = 0;
  try {
    CanAutonumber a(sim.master(), sim.registry(), o);
    FAIL() << "accepted first_node_id 0";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "CanAutonumber::Options::first_node_id: 0 is outside 1..127");
  }
  o = {};
  o.probe_node_ids = {200};
  EXPECT_THROW(CanAutonumber(sim.master(), sim.registry(), o), std::invalid_argument);
}

}  // namespace
}  // namespace snake::drivers
