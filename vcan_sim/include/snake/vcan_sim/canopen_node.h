#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include "snake/drivers/can_bus.h"
#include "snake/protocol/can_frame.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/lss.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/protocol/pdo.h"
#include "snake/protocol/sdo.h"
#include "snake/vcan_sim/module.h"

// The CAN face of an emulated module: a CiA 301 device (NMT slave, heartbeat producer, EMCY,
// SDO server on the snake object dictionary, the fixed PDO mapping of protocol/CAN.md) with
// CiA 305 LSS. Modules start unconfigured (node-ID 0xff) like new hardware, answering only LSS.
// Simulation thread only; the medium it is attached to calls OnFrame() and Poll().
namespace snake::vcan_sim {

struct CanNodeOptions {
  uint8_t initial_node_id = protocol::canopen::kUnconfiguredNodeId;
  /// The node answers LSS fastscan while its node-ID equals this value: 0xff (unconfigured)
  /// by CiA 305, or a factory default shared by all modules (duplicate node-IDs).
  uint8_t fastscan_node_id = protocol::canopen::kUnconfiguredNodeId;
  /// How long the firmware takes to answer a frame.
  double response_latency_s = 50e-6;
};

struct CanNodeStats {
  uint64_t frames_in = 0;
  uint64_t frames_out = 0;
  uint64_t syncs = 0;
  uint64_t rpdos = 0;
  uint64_t rpdos_refused = 0;  // a fault was latched at the SYNC that would have applied it
  uint64_t emcys = 0;
  uint64_t sdo_requests = 0;
};

class CanopenNode {
 public:
  /// Sends a frame at a simulated time; returns false when the medium refused it.
  using Send = std::function<bool(const protocol::CanFrame&, double at_s)>;

  CanopenNode(Module* module, const CanNodeOptions& options);
  void set_send(Send send) { send_ = std::move(send); }

  /// A frame from the bus at simulated time t.
  void OnFrame(const protocol::CanFrame& frame, double t_s);
  /// Timers: heartbeat, EMCY on fault changes, SDO timeouts, reboots. Call every tick.
  void Poll(double t_s);

  uint8_t node_id() const { return node_id_; }
  protocol::canopen::NmtState nmt_state() const { return state_; }
  const protocol::lss::Slave& lss() const { return lss_; }
  const CanNodeStats& stats() const { return stats_; }
  const protocol::od::Store& dictionary() const { return od_; }

 private:
  void Boot(double t_s);
  void Emit(const protocol::CanFrame& frame, double t_s);
  void OnSync(double t_s);
  void RefreshDictionary();
  protocol::sdo::Abort OnDictionaryWrite(const protocol::od::Entry& e, std::span<const uint8_t> data);
  bool configured() const { return node_id_ >= 1 && node_id_ <= 127; }

  Module* module_;
  CanNodeOptions options_;
  Send send_;
  protocol::lss::Slave lss_;
  protocol::od::Store od_;
  protocol::sdo::Server sdo_;
  uint8_t node_id_;
  protocol::canopen::NmtState state_ = protocol::canopen::NmtState::kBootUp;
  bool booted_ = false;
  std::optional<protocol::pdo::CyclicCommand> pending_command_;
  uint8_t ack_sequence_ = 0;
  uint8_t tpdo_counter_ = 0;
  uint32_t sync_count_ = 0;
  double next_heartbeat_s_ = 0;
  uint32_t last_fault_mask_ = 0;
  uint32_t last_boot_count_ = 1;
  bool clear_requested_ = false;
  CanNodeStats stats_;
};

/// What the modules of an external bus received, checked frame by frame against the profile
/// (protocol::CheckCanFrame): a capture replayed into the bus (can-utils' canplayer) must be
/// made of well-formed frames only.
struct CanMonitorStats {
  uint64_t frames = 0;
  uint64_t by_service[static_cast<size_t>(protocol::canopen::Service::kLssSlave) + 1] = {};
  uint64_t not_well_formed = 0;  // a decoder refused the bytes, or the identifier is not in the profile
  protocol::CanFrame first_bad{};  // the first such frame, to name it
};

/// The modules of a chain on one CAN medium.
class SimCanBus;
class Chain;

class CanNetwork {
 public:
  /// Every module of `chain` becomes a node of the in-process bus `bus`.
  CanNetwork(Chain* chain, SimCanBus* bus, const CanNodeOptions& options);
  /// Every module of `chain` becomes a node on an external bus (SocketCAN, a hub client):
  /// frames are exchanged when Service() polls it.
  CanNetwork(Chain* chain, std::shared_ptr<drivers::CanBus> external, const CanNodeOptions& options);

  /// For an external bus, moves frames in and out; with `timers`, also runs the nodes' timers
  /// (heartbeats, EMCY, SDO timeouts: once per tick is enough).
  void Service(double t_s, bool timers = true);
  CanopenNode& node(int chain_index) { return *nodes_[static_cast<size_t>(chain_index)]; }
  int size() const { return static_cast<int>(nodes_.size()); }
  /// External bus only; read it after the simulation thread stopped.
  const CanMonitorStats& monitor() const { return monitor_; }
  drivers::CanBus* external_bus() const { return external_.get(); }

 private:
  std::vector<std::unique_ptr<CanopenNode>> nodes_;
  CanMonitorStats monitor_;
  std::shared_ptr<drivers::CanBus> external_;
  std::vector<drivers::CanRxFrame> rx_;
};

}  // namespace snake::vcan_sim
