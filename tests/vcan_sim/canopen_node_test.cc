// The emulated modules' CAN side, driven by a master built from the protocol's state machines
// alone (not daemon code): LSS fastscan and node-ID assignment, boot-up, SDO, NMT, SYNC/PDO,
// EMCY and heartbeats, on the in-process bit-timed bus.
#include "snake/vcan_sim/canopen_node.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <vector>

#include <gtest/gtest.h>

#include "snake/common/bytes.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/sim_can_bus.h"

namespace snake::vcan_sim {
namespace {

using protocol::CanFrame;
namespace canopen = protocol::canopen;
namespace lss = protocol::lss;
namespace sdo = protocol::sdo;
namespace pdo = protocol::pdo;

class CanChain : public ::testing::Test {
 protected:
  explicit CanChain(int n = 4, CanNodeOptions o = {}) : chain_(Config(n)), network_(&chain_, &bus_, o) {
    host_ = bus_.Connect("host");
  }
  static ChainConfig Config(int n) {
    ChainConfig c;
    c.num_modules = n;
    c.seed = 3;
    return c;
  }
  // Advances the emulation in 100 us steps (physics at each 1 ms tick).
  void Run(double seconds) {
    const double end = now_ + seconds;
    while (now_ < end - 1e-12) {
      now_ += 1e-4;
      bus_.AdvanceTo(now_);
      if (now_ >= chain_.time_s() + 1e-3 - 1e-9) {
        chain_.Step();
        network_.Service(chain_.time_s());
      }
    }
  }
  std::vector<CanFrame> Drain() {
    std::vector<drivers::CanRxFrame> in(512);
    std::vector<CanFrame> out;
    for (;;) {
      const size_t n = host_->Poll(in);
      for (size_t i = 0; i < n; ++i) out.push_back(in[i].frame);
      if (n < in.size()) break;
    }
    return out;
  }
  void Send(const CanFrame& f) { ASSERT_TRUE(host_->TrySend(f)); }

  // Fastscan (known vendor, product, revision) and assignment of node-IDs 1..n in the order
  // found; returns the identities found.
  std::vector<lss::Identity> AssignAll() {
    std::vector<lss::Identity> found;
    const ModuleIdentity& id = chain_.module(0).identity();
    lss::FastscanMaster::Options o;
    o.response_timeout_s = 0.002;
    o.known = {id.vendor_id, id.product_code, id.revision, std::nullopt};
    for (int round = 0; round < 70; ++round) {
      lss::FastscanMaster master(o);
      CanFrame out;
      auto step = master.Start(now_, &out);
      while (step.result == lss::FastscanMaster::Result::kRunning) {
        if (step.send) Send(out);
        const double until = now_ + o.response_timeout_s;
        while (now_ < until - 1e-12) {
          Run(1e-4);
          for (const CanFrame& f : Drain()) master.OnFrame(f, now_, &out);
        }
        step = master.Poll(now_, &out);
      }
      if (step.result != lss::FastscanMaster::Result::kFound) break;
      found.push_back(master.identity());
      Send(lss::ConfigureNodeId(static_cast<uint8_t>(found.size())));
      Send(lss::StoreConfiguration());
      Send(lss::SwitchGlobal(lss::Mode::kWaiting));
      Run(2e-3);
      Drain();
    }
    Send(canopen::EncodeNmt(canopen::NmtCommand::kResetCommunication, 0));
    Run(5e-3);
    return found;
  }

  std::vector<uint8_t> Upload(uint8_t node, uint16_t index, uint8_t sub) {
    sdo::Client client;
    CanFrame out;
    client.StartUpload(node, index, sub, now_, &out);
    Send(out);
    while (client.state() == sdo::Client::State::kBusy) {
      Run(1e-4);
      for (const CanFrame& f : Drain()) {
        const auto step = client.OnFrame(f, now_, &out);
        if (step.send) Send(out);
      }
      const auto step = client.Poll(now_, &out);
      if (step.send) Send(out);
    }
    EXPECT_EQ(client.state(), sdo::Client::State::kDone) << sdo::AbortName(client.abort_code());
    return {client.data().begin(), client.data().end()};
  }
  sdo::Abort Download(uint8_t node, uint16_t index, uint8_t sub, std::vector<uint8_t> data) {
    sdo::Client client;
    CanFrame out;
    client.StartDownload(node, index, sub, data, now_, &out);
    Send(out);
    while (client.state() == sdo::Client::State::kBusy) {
      Run(1e-4);
      for (const CanFrame& f : Drain()) {
        const auto step = client.OnFrame(f, now_, &out);
        if (step.send) Send(out);
      }
      client.Poll(now_, &out);
    }
    return client.abort_code();
  }

  Chain chain_;
  SimCanBus bus_;
  CanNetwork network_;
  std::shared_ptr<drivers::CanBus> host_;
  double now_ = 0;
};

TEST_F(CanChain, UnconfiguredModulesAreSilentExceptLss) {
  Run(0.5);
  EXPECT_TRUE(Drain().empty());  // no boot-up, no heartbeat without a node-ID
  Send(lss::Fastscan(0, lss::kFastscanReset, 0, 0));
  Run(1e-3);
  const auto frames = Drain();
  ASSERT_EQ(frames.size(), 1u);  // four identical answers merge on the bus
  EXPECT_EQ(FormatCanFrame(frames[0]), "7e4#4f00000000000000");
}

TEST_F(CanChain, FastscanAssignsNodeIdsAndModulesBootUp) {
  const auto found = AssignAll();
  ASSERT_EQ(found.size(), 4u);
  std::vector<uint32_t> serials;
  for (int i = 0; i < 4; ++i) serials.push_back(chain_.module(i).identity().serial);
  std::sort(serials.begin(), serials.end());
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(found[i].serial, serials[i]);  // identity order
  // After reset communication each module sent its boot-up message on its new node-ID.
  for (int i = 0; i < 4; ++i) {
    const CanopenNode& n = network_.node(i);
    EXPECT_GE(n.node_id(), 1);
    EXPECT_LE(n.node_id(), 4);
    EXPECT_EQ(n.nmt_state(), canopen::NmtState::kPreOperational);
    EXPECT_EQ(n.lss().stored_node_id(), n.node_id());
  }
  // SDO: the identity and the neighbour entries, read from each node.
  std::map<uint32_t, uint8_t> node_of_serial;
  for (uint8_t node = 1; node <= 4; ++node) {
    const auto serial = Upload(node, protocol::od::kIdentity, 4);
    ASSERT_EQ(serial.size(), 4u);
    node_of_serial[LoadLe32(serial.data())] = node;
  }
  Run(0.3);  // let the serial links announce
  const uint8_t head = node_of_serial[chain_.module(0).identity().serial];
  const auto present = Upload(head, protocol::od::kNeighborDistal, 1);
  const auto distal = Upload(head, protocol::od::kNeighborDistal, 5);
  ASSERT_EQ(present.size(), 1u);
  EXPECT_EQ(present[0], 1);
  EXPECT_EQ(LoadLe32(distal.data()), chain_.module(1).identity().serial);
  EXPECT_EQ(Upload(head, protocol::od::kNeighborProximal, 1)[0], 0);  // the head has none
  const auto fw = Upload(head, protocol::od::kModuleInfo, 2);  // segmented
  EXPECT_EQ(std::string(fw.begin(), fw.end()), chain_.module(0).identity().firmware_version);
}

TEST_F(CanChain, SyncPdoCycleAppliesCommandsAndReportsFeedback) {
  AssignAll();
  Send(canopen::EncodeNmt(canopen::NmtCommand::kStart, 0));
  Run(2e-3);
  Drain();
  pdo::CyclicCommand c;
  c.torque_Nm = 0.3f;
  c.sequence = 77;
  for (uint8_t node = 1; node <= 4; ++node) {
    CanFrame f;
    pdo::EncodeCommand(node, c, &f);
    Send(f);
  }
  Send(canopen::EncodeSync());
  Run(1.5e-3);
  int motion = 0, imu = 0;
  for (const CanFrame& f : Drain()) {
    uint8_t node = 0;
    pdo::MotionFeedback m;
    if (pdo::DecodeMotion(f, &node, &m) == protocol::DecodeStatus::kOk) {
      ++motion;
      EXPECT_EQ(m.ack_sequence, 77);
    }
    pdo::ImuFeedback i;
    if (pdo::DecodeImu(f, &node, &i) == protocol::DecodeStatus::kOk) {
      ++imu;
      EXPECT_NEAR(std::hypot(i.accel_m_s2[0], i.accel_m_s2[1], i.accel_m_s2[2]), 9.81, 1.5);
    }
  }
  EXPECT_EQ(motion, 4);
  EXPECT_EQ(imu, 4);
  Run(2e-3);
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(chain_.module(i).firmware_status().torque_command_Nm, 0.3, 1e-3);
  }
  // TPDO3 and TPDO4 come every 10th SYNC.
  int slow = 0;
  for (int k = 0; k < 10; ++k) {
    Send(canopen::EncodeSync());
    Run(2e-3);
    for (const CanFrame& f : Drain()) {
      const auto info = canopen::ClassifyCobId(f.id());
      slow += info.service == canopen::Service::kTpdo && info.pdo_number >= 3;
    }
  }
  EXPECT_EQ(slow, 8);
}

TEST_F(CanChain, PdosOnlyWhenOperationalAndHeartbeatsReportTheState) {
  AssignAll();
  Send(canopen::EncodeSync());
  Run(2e-3);
  for (const CanFrame& f : Drain()) {
    EXPECT_NE(canopen::ClassifyCobId(f.id()).service, canopen::Service::kTpdo);  // pre-operational
  }
  Run(0.25);
  int heartbeats = 0;
  for (const CanFrame& f : Drain()) {
    uint8_t node;
    canopen::NmtState s;
    if (canopen::DecodeHeartbeat(f, &node, &s) == protocol::DecodeStatus::kOk) {
      ++heartbeats;
      EXPECT_EQ(s, canopen::NmtState::kPreOperational);
    }
  }
  EXPECT_NEAR(heartbeats, 4 * 2.5, 4.5);  // 100 ms period (0x1017)
  Send(canopen::EncodeNmt(canopen::NmtCommand::kStop, 2));
  Run(0.25);
  for (const CanFrame& f : Drain()) {
    uint8_t node;
    canopen::NmtState s;
    if (canopen::DecodeHeartbeat(f, &node, &s) == protocol::DecodeStatus::kOk && node == 2) {
      EXPECT_EQ(s, canopen::NmtState::kStopped);
    }
  }
}

TEST_F(CanChain, SdoWritesReachTheFirmwareAndRangesAreEnforced) {
  AssignAll();
  uint8_t kp[4];
  StoreLeFloat(kp, 1.5f);
  EXPECT_EQ(Download(1, protocol::od::kTorqueGains, 1, {kp, kp + 4}), sdo::Abort::kNone);
  uint8_t life[2];
  StoreLe16(life, 500);
  EXPECT_EQ(Download(1, protocol::od::kCommandLifetime, 0, {life, life + 2}), sdo::Abort::kNone);
  Run(2e-3);
  int which = -1;
  for (int i = 0; i < 4; ++i) {
    if (network_.node(i).node_id() == 1) which = i;
  }
  ASSERT_GE(which, 0);
  EXPECT_FLOAT_EQ(static_cast<float>(chain_.module(which).firmware()->config().torque.kp), 1.5f);
  EXPECT_EQ(chain_.module(which).firmware()->config().command_lifetime_ms, 500u);
  StoreLeFloat(kp, -2.0f);
  EXPECT_EQ(Download(1, protocol::od::kTorqueGains, 1, {kp, kp + 4}), sdo::Abort::kValueTooLow);
  EXPECT_EQ(Download(1, protocol::od::kIdentity, 4, {1, 2, 3, 4}), sdo::Abort::kReadOnly);
}

TEST_F(CanChain, EmcyOnFaultAndErrorResetOnClear) {
  AssignAll();
  Send(canopen::EncodeNmt(canopen::NmtCommand::kStart, 0));
  Run(1e-3);
  // Command a torque with a short lifetime and let it expire: COMMAND_EXPIRED latches.
  uint8_t life[2];
  StoreLe16(life, 20);
  ASSERT_EQ(Download(3, protocol::od::kCommandLifetime, 0, {life, life + 2}), sdo::Abort::kNone);
  pdo::CyclicCommand c;
  c.torque_Nm = 0.1f;
  CanFrame f;
  pdo::EncodeCommand(3, c, &f);
  Send(f);
  Send(canopen::EncodeSync());
  Run(0.1);
  bool emcy = false;
  for (const CanFrame& fr : Drain()) {
    uint8_t node = 0;
    canopen::Emcy e;
    if (canopen::DecodeEmcy(fr, &node, &e) == protocol::DecodeStatus::kOk && node == 3) {
      emcy = true;
      EXPECT_EQ(canopen::FaultFromEmcy(e), protocol::FaultCode::kCommandExpired);
    }
  }
  EXPECT_TRUE(emcy);
  EXPECT_EQ(Download(3, protocol::od::kActions, 1, {1}), sdo::Abort::kNone);  // clear fault
  Run(5e-3);
  bool reset = false;
  for (const CanFrame& fr : Drain()) {
    uint8_t node = 0;
    canopen::Emcy e;
    if (canopen::DecodeEmcy(fr, &node, &e) == protocol::DecodeStatus::kOk && node == 3) {
      reset = e.error_code == 0;
    }
  }
  EXPECT_TRUE(reset);
}

// Modules that all ship with the same node-ID: their heartbeats and replies collide.
class DuplicateIds : public CanChain {
 protected:
  static CanNodeOptions Options() {
    CanNodeOptions o;
    o.initial_node_id = 5;
    o.fastscan_node_id = 5;
    return o;
  }
  DuplicateIds() : CanChain(3, Options()) {}
};

TEST_F(DuplicateIds, CollideOnTheBusAndFastscanStillSeparatesThem) {
  Run(0.3);
  Drain();  // identical boot-ups and heartbeats merge on the wire
  // An SDO read of the serial: three different answers with one COB-ID collide.
  sdo::Client client;
  CanFrame out;
  client.StartUpload(5, protocol::od::kIdentity, 4, now_, &out);
  Send(out);
  Run(0.05);
  int errors = 0, answers = 0;
  for (const CanFrame& f : Drain()) {
    errors += f.error();
    answers += !f.error() && f.id() == 0x585;
  }
  EXPECT_GT(errors, 0);
  EXPECT_EQ(answers, 0);
  Run(0.2);  // the colliding controllers went bus-off and restart by themselves
  // Fastscan sees the three as distinct identities.
  const auto found = AssignAll();
  EXPECT_EQ(found.size(), 3u);
}

}  // namespace
}  // namespace snake::vcan_sim
