// The CiA 301 master against vcan_sim's modules on the bit-timed in-process bus, in simulated
// time: SDO (expedited, segmented, timeout, aborts), NMT, the heartbeat consumer, EMCY and the
// bus state.
#include "snake/drivers/canopen_master.h"

#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "can_sim_fixture.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/protocol/pdo.h"

namespace snake::drivers {
namespace {

using protocol::CanFrame;
using protocol::FaultCode;
using protocol::canopen::NmtCommand;
using protocol::canopen::NmtState;
using protocol::sdo::Abort;
using testing::CanScenario;
using testing::CanSim;
namespace od = protocol::od;

constexpr uint8_t kNode = 5;

// One module that holds node-ID 5 from power-on.
sim::v1::Scenario OneModule(uint64_t seed = 3) {
  auto s = CanScenario(1, seed);
  s.mutable_transports()->mutable_can()->set_initial_node_id(kNode);
  return s;
}

std::vector<CanEvent> Events(CanopenMaster& m) {
  std::vector<CanEvent> out(64);
  out.resize(m.TakeEvents(out));
  return out;
}

bool Has(const std::vector<CanEvent>& events, CanEvent::Kind kind, uint8_t node) {
  for (const CanEvent& e : events) {
    if (e.kind == kind && e.node_id == node) return true;
  }
  return false;
}

TEST(CanopenMasterTest, SdoExpeditedReadAndWriteReachTheFirmware) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  uint32_t v = 0;
  ASSERT_TRUE(m.ReadUnsigned(kNode, od::kIdentity, 4, &v).ok());
  EXPECT_EQ(v, sim.chain().module(0).identity().serial);
  ASSERT_TRUE(m.ReadUnsigned(kNode, od::kHeartbeatTime, 0, &v).ok());
  EXPECT_EQ(v, 100u);  // the default producer time, ms
  ASSERT_TRUE(m.WriteUnsigned(kNode, od::kCommandLifetime, 0, 400, 2).ok());
  ASSERT_TRUE(m.ReadUnsigned(kNode, od::kCommandLifetime, 0, &v).ok());
  EXPECT_EQ(v, 400u);
  EXPECT_EQ(sim.chain().module(0).firmware()->config().command_lifetime_ms, 400u);
}

TEST(CanopenMasterTest, SdoSegmentedUploadOfStrings) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  const vcan_sim::ModuleIdentity& id = sim.chain().module(0).identity();
  std::string s;
  ASSERT_TRUE(m.ReadString(kNode, od::kModuleInfo, 2, &s).ok());
  EXPECT_EQ(s, id.firmware_version);  // 15 bytes: initiate + 3 segments
  ASSERT_TRUE(m.ReadString(kNode, od::kModuleInfo, 3, &s).ok());
  EXPECT_EQ(s, id.hardware_version);
  ASSERT_TRUE(m.ReadString(kNode, od::kModuleInfo, 6, &s).ok());
  ASSERT_EQ(s.size(), 6u);
  uint64_t mac = 0;
  for (char c : s) mac = (mac << 8) | static_cast<uint8_t>(c);
  EXPECT_EQ(mac, id.mac);
}

TEST(CanopenMasterTest, SdoSegmentedDownloadToAServer) {
  // The protocol's SDO server on a writable 64-byte string entry, as a node on the same bus.
  CanSim sim(OneModule());
  const od::Entry entries[] = {{0x3000, 0, od::Type::kVisibleString, od::Access::kRw, "name", "", 0, 0, 0, 64}};
  od::Store store(entries);
  protocol::sdo::Server server(9, &store);
  vcan_sim::SimCanBus& bus = sim.can_bus();
  int handle = -1;
  handle = bus.AddNode("server", [&](const CanFrame& f, double t) {
    CanFrame reply;
    if (server.OnFrame(f, t, &reply)) bus.NodeSend(handle, reply, t + 50e-6);
  });
  const std::string text = "a segmented download of forty-one bytes.";
  const std::vector<uint8_t> data(text.begin(), text.end());
  const SdoResult w = sim.master().Download(9, 0x3000, 0, data);
  ASSERT_TRUE(w.ok()) << w.Describe(9, 0x3000, 0);
  EXPECT_EQ(store.GetString(0x3000, 0).value_or(""), text);
  std::string back;
  ASSERT_TRUE(sim.master().ReadString(9, 0x3000, 0, &back).ok());
  EXPECT_EQ(back, text);
}

TEST(CanopenMasterTest, SdoAbortsFromTheModuleAreReported) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  uint32_t v = 0;
  SdoResult r = m.WriteUnsigned(kNode, od::kIdentity, 1, 1, 4);
  EXPECT_EQ(r.abort, Abort::kReadOnly);
  EXPECT_TRUE(r.aborted_by_server);
  r = m.ReadUnsigned(kNode, 0x3000, 0, &v);
  EXPECT_EQ(r.abort, Abort::kNoObject);
  EXPECT_EQ(r.Describe(kNode, 0x3000, 0), "node 5 0x3000:0: abort 06020000 (object does not exist in the object dictionary, from the module)");
  // kp above its 0..1000 range (REAL32 2000.0f)
  r = m.WriteUnsigned(kNode, od::kPositionGains, 1, 0x44fa0000u, 4);
  EXPECT_EQ(r.abort, Abort::kValueTooHigh);
  // A segmented download that the module refuses once it has the whole value (6 bytes into a U16).
  const std::vector<uint8_t> six(6, 1);
  r = m.Download(kNode, od::kCommandLifetime, 0, six);
  EXPECT_EQ(r.abort, Abort::kLengthTooHigh);
  EXPECT_TRUE(r.aborted_by_server);
  // The client still works after aborts.
  EXPECT_TRUE(m.ReadUnsigned(kNode, od::kIdentity, 4, &v).ok());
}

TEST(CanopenMasterTest, SdoTimeoutAbortsAfterTheConfiguredTime) {
  auto s = OneModule();
  CanSim sim(s);
  auto sniffer = sim.emulator().ConnectCan("sniffer");
  CanopenMaster& m = sim.master();
  uint32_t v = 0;
  const int64_t t0 = sim.time().NowNs();
  const SdoResult r = m.ReadUnsigned(77, od::kIdentity, 4, &v);  // nobody has node-ID 77
  const int64_t t1 = sim.time().NowNs();
  EXPECT_EQ(r.abort, Abort::kTimeout);
  EXPECT_FALSE(r.aborted_by_server);
  EXPECT_GE(t1 - t0, 50'000'000);            // sdo_timeout_s = 50 ms (simulated time)
  EXPECT_LE(t1 - t0, 50'000'000 + 200'000);  // within a couple of poll steps
  // The client tells the (absent) server it gave up: abort 05040000 on 0x600 + 77.
  sim.Run(0.001);
  std::vector<CanRxFrame> rx(16);
  bool abort_seen = false;
  for (size_t n = sniffer->Poll(rx), i = 0; i < n; ++i) {
    if (protocol::FormatCanFrame(rx[i].frame) == "64d#8018100400000405") abort_seen = true;
  }
  EXPECT_TRUE(abort_seen);
  // A shorter timeout for probes.
  m.set_sdo_timeout(0.005);
  const int64_t t2 = sim.time().NowNs();
  EXPECT_EQ(m.ReadUnsigned(78, od::kIdentity, 1, &v).abort, Abort::kTimeout);
  EXPECT_LE(sim.time().NowNs() - t2, 5'000'000 + 200'000);
}

TEST(CanopenMasterTest, NmtCommandsShowInTheHeartbeats) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  ASSERT_TRUE(m.SendNmt(NmtCommand::kResetCommunication, 0));
  sim.Run(0.01);
  std::vector<CanEvent> e = Events(m);
  EXPECT_TRUE(Has(e, CanEvent::Kind::kBootUp, kNode));
  const uint32_t boots = m.node(kNode).boot_ups;
  ASSERT_TRUE(m.SendNmt(NmtCommand::kStart, kNode));
  sim.Run(0.25);  // heartbeats every 100 ms
  EXPECT_EQ(m.node(kNode).nmt_state, NmtState::kOperational);
  EXPECT_EQ(sim.node(0).nmt_state(), NmtState::kOperational);
  ASSERT_TRUE(m.SendNmt(NmtCommand::kStop, kNode));
  sim.Run(0.25);
  EXPECT_EQ(m.node(kNode).nmt_state, NmtState::kStopped);
  e = Events(m);
  ASSERT_GE(e.size(), 2u);
  EXPECT_EQ(e[0].kind, CanEvent::Kind::kNmtState);
  EXPECT_EQ(e[0].nmt_state, NmtState::kOperational);
  EXPECT_EQ(e.back().nmt_state, NmtState::kStopped);
  EXPECT_EQ(m.node(kNode).boot_ups, boots);  // start and stop are not reboots
}

TEST(CanopenMasterTest, HeartbeatLossIsReported) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  m.Monitor(kNode);
  sim.Run(1.0);
  EXPECT_FALSE(m.node(kNode).lost);
  EXPECT_FALSE(Has(Events(m), CanEvent::Kind::kHeartbeatLost, kNode));
  vcan_sim::Module& module = sim.chain().module(0);
  vcan_sim::ModuleFaults f = module.faults();
  f.dead = true;
  module.SetFaults(f);
  const int64_t died = sim.time().NowNs();
  sim.Run(0.5);
  std::vector<CanEvent> e = Events(m);
  ASSERT_TRUE(Has(e, CanEvent::Kind::kHeartbeatLost, kNode));
  EXPECT_TRUE(m.node(kNode).lost);
  for (const CanEvent& ev : e) {
    if (ev.kind != CanEvent::Kind::kHeartbeatLost) continue;
    // The last heartbeat came at most one period (100 ms) before the death; the consumer time
    // is 350 ms.
    EXPECT_GE(ev.time_ns - died, 350'000'000 - 100'000'000);
    EXPECT_LE(ev.time_ns - died, 350'000'000 + 1'000'000);
    EXPECT_EQ(Describe(ev), "node 5: heartbeat lost (module lost)");
  }
  // It comes back (a reboot): boot-up, and no longer lost.
  f.dead = false;
  module.SetFaults(f);
  module.Reboot(sim.chain().time_s());
  sim.Run(0.05);
  e = Events(m);
  EXPECT_TRUE(Has(e, CanEvent::Kind::kBootUp, kNode));
  EXPECT_FALSE(m.node(kNode).lost);
}

TEST(CanopenMasterTest, EmcyIsDecodedIntoFaultCodes) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  // One command, then none: the module's 250 ms lifetime watchdog latches COMMAND_EXPIRED and
  // the module sends EMCY 8130 (life guard error).
  ASSERT_TRUE(m.SendNmt(NmtCommand::kStart, kNode));
  sim.Run(0.01);
  protocol::pdo::CyclicCommand c;
  c.torque_Nm = 0;
  c.sequence = 1;
  CanFrame f;
  protocol::pdo::EncodeCommand(kNode, c, &f);
  ASSERT_TRUE(sim.bus().TrySend(f));
  ASSERT_TRUE(sim.bus().TrySend(protocol::canopen::EncodeSync()));
  Events(m);
  sim.Run(0.4);
  std::vector<CanEvent> e = Events(m);
  const CanEvent* emcy = nullptr;
  for (const CanEvent& ev : e) {
    if (ev.kind == CanEvent::Kind::kEmcy) emcy = &ev;
  }
  ASSERT_NE(emcy, nullptr);
  EXPECT_EQ(emcy->fault, FaultCode::kCommandExpired);
  EXPECT_EQ(emcy->emcy_code, 0x8130);
  EXPECT_EQ(emcy->fault_mask, protocol::FaultMaskBit(FaultCode::kCommandExpired));
  EXPECT_EQ(emcy->error_register, protocol::canopen::kErrRegGeneric | protocol::canopen::kErrRegCommunication);
  EXPECT_EQ(m.node(kNode).fault_mask, 0x40u);
  EXPECT_EQ(Describe(*emcy), "node 5: EMCY 8130 command_expired (register 11, fault mask 00000040)");
  // Clearing the fault: the "error reset" EMCY (code 0000) clears the mask.
  ASSERT_TRUE(m.WriteUnsigned(kNode, od::kActions, 1, 1, 1).ok());
  sim.Run(0.01);
  e = Events(m);
  ASSERT_FALSE(e.empty());
  EXPECT_EQ(e.back().kind, CanEvent::Kind::kEmcy);
  EXPECT_EQ(e.back().emcy_code, 0);
  EXPECT_EQ(e.back().fault, FaultCode::kNone);
  EXPECT_EQ(m.node(kNode).fault_mask, 0u);
  // Another vendor's device: over-temperature by its CiA 301 class (0x42xx), no snaked bytes.
  CanRxFrame foreign;
  foreign.frame = protocol::ParseCanFrame("08a#1042080000000000");
  EXPECT_TRUE(m.HandleFrame(foreign));
  e = Events(m);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].node_id, 10);
  EXPECT_EQ(e[0].fault, FaultCode::kOverTemperature);
  EXPECT_EQ(e[0].fault_mask, protocol::FaultMaskBit(FaultCode::kOverTemperature));
}

TEST(CanopenMasterTest, BusOffIsReportedAndRecovered) {
  CanSim sim(OneModule());
  CanopenMaster& m = sim.master();
  sim.Run(0.01);
  Events(m);  // the module's power-on boot-up
  ASSERT_TRUE(sim.can_bus().ForceBusOff("host", true));  // the controller restarts after 100 ms
  sim.Run(0.01);
  EXPECT_EQ(m.bus_state(), CanBusState::kBusOff);
  EXPECT_FALSE(m.SendNmt(NmtCommand::kStart, kNode));
  std::vector<CanEvent> e = Events(m);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(Describe(e[0]), "bus: error_active -> bus_off");
  sim.Run(0.15);
  EXPECT_EQ(m.bus_state(), CanBusState::kErrorActive);
  e = Events(m);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(Describe(e[0]), "bus: bus_off -> error_active");
  EXPECT_TRUE(m.SendNmt(NmtCommand::kStart, kNode));
}

TEST(CanopenMasterTest, EventsOverflowKeepsTheNewest) {
  CanSim sim(OneModule());
  CanopenMaster::Options o;
  o.event_capacity = 2;
  CanopenMaster m(sim.bus(), sim.time(), o);
  for (uint8_t n = 1; n <= 3; ++n) {
    CanRxFrame rx;
    rx.frame = protocol::canopen::EncodeHeartbeat(n, NmtState::kBootUp);
    m.HandleFrame(rx);
  }
  EXPECT_EQ(m.events_dropped(), 1u);
  std::vector<CanEvent> e = Events(m);
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(e[0].node_id, 2);
  EXPECT_EQ(e[1].node_id, 3);
}

TEST(CanopenMasterTest, BadOptionsAreRefusedWithTheirName) {
  CanSim sim(OneModule());
  CanopenMaster::Options o;
  o.poll_step_s = 0;
  try {
    CanopenMaster m(sim.bus(), sim.time(), o);
    FAIL() << "accepted a zero poll step";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "CanopenMaster::Options::poll_step_s: must be positive");
  }
}

}  // namespace
}  // namespace snake::drivers
