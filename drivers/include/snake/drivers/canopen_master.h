#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "snake/drivers/can_bus.h"
#include "snake/drivers/can_bus_state.h"
#include "snake/drivers/time_source.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/fault_codes.h"
#include "snake/protocol/sdo.h"

// The CiA 301 master side of one CAN bus: NMT control, an SDO client (expedited and segmented,
// with timeouts and aborts), the heartbeat consumer, EMCY decoding into the common fault codes
// and the bus state (error-active ... bus-off) as events. LSS lives in lss_master.h, the cyclic
// SYNC/PDO exchange in can_group.h; both use this object's frame dispatch.
//
// Threads: one thread owns the master and its bus (the "bus thread"). Two kinds of calls:
//  * real-time safe (no allocation, lock, throw or blocking): HandleFrame(), Service(),
//    TakeEvents(), node(), bus_state(). CanGroup::Cycle() uses these.
//  * blocking setup and supervision calls (SDO transfers, PumpUntil): they poll the bus and
//    wait through TimeSource::SleepUntilNs, so they work against real buses and against the
//    emulator in simulated time alike. Never call them from inside a control cycle.
namespace snake::drivers {

/// Something the master noticed on the bus, for the daemon's safety and supervision.
struct CanEvent {
  enum class Kind : uint8_t {
    kBootUp,            // a node sent its boot-up message (0x700+n, state 0): it (re)started
    kHeartbeatLost,     // a monitored node sent no heartbeat within the consumer time: lost
    kHeartbeatResumed,  // a node reported lost sends heartbeats again
    kNmtState,          // a heartbeat reported another NMT state than the one before
    kEmcy,              // an emergency message; `fault` is the common fault code (kNone: reset)
    kBusState,          // the controller's error state changed (bus-off, recovered, ...)
  };
  Kind kind = Kind::kBootUp;
  uint8_t node_id = 0;   // 0 for kBusState
  int64_t time_ns = 0;   // TimeSource time when the master handled it
  protocol::canopen::NmtState nmt_state = protocol::canopen::NmtState::kBootUp;  // heartbeat kinds
  protocol::FaultCode fault = protocol::FaultCode::kNone;  // kEmcy
  uint16_t emcy_code = 0;                                  // kEmcy: CiA 301 error code
  uint8_t error_register = 0;                              // kEmcy: object 0x1001
  uint32_t fault_mask = 0;  // kEmcy: the module's whole fault mask after the event
  CanBusState bus_state = CanBusState::kErrorActive;       // kBusState: the new state
  CanBusState previous_bus_state = CanBusState::kErrorActive;
};

const char* ToString(CanEvent::Kind kind);
/// One line for logs and reports, e.g. "node 5: EMCY 4210 over_temperature (mask 00000001)".
std::string Describe(const CanEvent& event);

/// What the master knows about one node-ID (1..127).
struct CanNodeStatus {
  bool monitored = false;       // the heartbeat consumer watches this node
  bool lost = false;            // monitored, and no heartbeat within the consumer time
  bool seen = false;            // a heartbeat or boot-up arrived at some point
  protocol::canopen::NmtState nmt_state = protocol::canopen::NmtState::kBootUp;
  int64_t last_heartbeat_ns = 0;  // TimeSource time (a boot-up counts)
  uint32_t boot_ups = 0;        // boot-up messages seen (a reboot or a reset communication)
  uint64_t heartbeats = 0;
  uint64_t emcys = 0;
  uint32_t fault_mask = 0;      // from the last EMCY (0 after an error reset)
  protocol::FaultCode last_fault = protocol::FaultCode::kNone;
};

/// The outcome of one SDO transfer.
struct SdoResult {
  protocol::sdo::Abort abort = protocol::sdo::Abort::kNone;  // kNone: success
  bool aborted_by_server = false;  // the module refused (false: the client gave up, e.g. timeout)
  bool send_failed = false;        // the bus refused a frame (queue full, bus-off)
  size_t size = 0;                 // bytes read (uploads)
  uint32_t error_frames = 0;       // error frames seen while the transfer ran (collisions: two
                                   // modules answering for one node-ID)
  bool ok() const { return abort == protocol::sdo::Abort::kNone && !send_failed; }
  /// "node 5 0x1018:4: abort 05040000 (timeout)", or "ok".
  std::string Describe(uint8_t node_id, uint16_t index, uint8_t subindex) const;
};

class CanopenMaster {
 public:
  struct Options {
    double sdo_timeout_s = 0.05;     // per SDO response (CiA 301 leaves it to the application)
    /// How long blocking calls wait between two polls of the bus. Small against the 0.1-0.3 ms
    /// a CAN answer takes, so waits end close to the answer.
    double poll_step_s = 50e-6;
    /// Heartbeat consumer time: a monitored node silent for this long is lost. 3.5 producer
    /// periods of the modules' default 100 ms, so two lost heartbeats are tolerated.
    double heartbeat_timeout_s = 0.35;
    size_t event_capacity = 256;     // events kept until TakeEvents(); the oldest are overwritten
    size_t rx_batch = 64;            // frames per Poll()
  };

  /// `bus` and `time` must outlive the master. @throws std::invalid_argument for options out of
  /// range (non-positive times or capacities), naming the option.
  CanopenMaster(CanBus& bus, TimeSource& time, const Options& options);
  CanopenMaster(CanBus& bus, TimeSource& time) : CanopenMaster(bus, time, Options{}) {}
  CanopenMaster(const CanopenMaster&) = delete;
  CanopenMaster& operator=(const CanopenMaster&) = delete;

  CanBus& bus() { return bus_; }
  TimeSource& time() { return time_; }
  const Options& options() const { return options_; }

  // ---- NMT ----
  /// Sends an NMT command to `node_id` (0 = all nodes). False when the bus refused the frame.
  bool SendNmt(protocol::canopen::NmtCommand command, uint8_t node_id);

  // ---- heartbeat consumer ----
  /// Starts watching `node_id`'s heartbeat (the consumer time starts now). Real-time safe.
  void Monitor(uint8_t node_id);
  void StopMonitoring(uint8_t node_id);
  /// Watches exactly these nodes.
  void MonitorOnly(std::span<const uint8_t> node_ids);
  const CanNodeStatus& node(uint8_t node_id) const { return nodes_[node_id & 0x7f]; }

  // ---- frame dispatch (real-time safe) ----
  /// Handles one received frame that is not a PDO: heartbeats and boot-ups, EMCY, SDO responses
  /// (to the transfer in progress), error frames. Returns false for frames it does not handle
  /// (PDOs, LSS, NMT, SYNC), which the caller may use.
  bool HandleFrame(const CanRxFrame& rx);
  /// Timers: heartbeat consumer timeouts, and the bus state from CanBus::stats(). Call at least
  /// once per control cycle (CanGroup does) or from a supervision loop.
  void Service(int64_t now_ns);
  CanBusState bus_state() const { return bus_state_; }
  /// What the error frames said (bus-offs, restarts, protocol and ACK errors, ...).
  const CanErrorCounters& error_counters() const { return error_state_.counters(); }
  uint64_t error_frames() const { return error_frames_; }
  uint64_t unhandled_frames() const { return unhandled_frames_; }

  // ---- events (real-time safe) ----
  /// Moves up to out.size() pending events, oldest first, into `out`; returns how many.
  size_t TakeEvents(std::span<CanEvent> out);
  size_t pending_events() const { return event_count_; }
  /// Events overwritten because nobody took them in time.
  uint64_t events_dropped() const { return events_dropped_; }

  // ---- blocking calls (setup and supervision; never inside a control cycle) ----
  /// Polls the bus until `deadline_ns` (TimeSource time), handing every frame to HandleFrame()
  /// and then to `on_frame` (if set); stops early when `on_frame` returns true. Returns true
  /// when stopped early.
  using FrameCallback = std::function<bool(const CanRxFrame&)>;
  bool PumpUntil(int64_t deadline_ns, const FrameCallback& on_frame = {});
  /// Reads (index, subindex) of `node_id` into `out` (expedited or segmented).
  SdoResult Upload(uint8_t node_id, uint16_t index, uint8_t subindex, std::span<uint8_t> out);
  /// Writes `data` (1..1024 bytes) to (index, subindex) of `node_id`.
  SdoResult Download(uint8_t node_id, uint16_t index, uint8_t subindex, std::span<const uint8_t> data);
  /// An unsigned number of 1..4 bytes, little-endian.
  SdoResult ReadUnsigned(uint8_t node_id, uint16_t index, uint8_t subindex, uint32_t* value);
  SdoResult WriteUnsigned(uint8_t node_id, uint16_t index, uint8_t subindex, uint32_t value, size_t bytes);
  SdoResult ReadString(uint8_t node_id, uint16_t index, uint8_t subindex, std::string* value);
  uint64_t sdo_transfers() const { return sdo_transfers_; }
  /// Changes the per-response SDO timeout from the next transfer on (e.g. short for probes).
  void set_sdo_timeout(double timeout_s);
  double sdo_timeout_s() const { return sdo_timeout_s_; }

 private:
  SdoResult RunTransfer(const protocol::CanFrame& first, bool upload, std::span<uint8_t> out);
  void Push(const CanEvent& e);
  void SetBusState(CanBusState s, int64_t now_ns);
  void OnHeartbeat(uint8_t node_id, protocol::canopen::NmtState state, int64_t now_ns);

  CanBus& bus_;
  TimeSource& time_;
  Options options_;
  int64_t heartbeat_timeout_ns_;
  int64_t poll_step_ns_;
  std::array<CanNodeStatus, 128> nodes_{};
  std::vector<CanEvent> events_;  // ring, sized once
  size_t event_head_ = 0;
  size_t event_count_ = 0;
  uint64_t events_dropped_ = 0;
  std::vector<CanRxFrame> rx_;    // sized once
  CanBusState bus_state_ = CanBusState::kErrorActive;
  CanBusState last_stats_state_ = CanBusState::kErrorActive;  // CanBus::stats() at the last Service()
  CanBusStateMachine error_state_;                            // from the error frames
  uint64_t error_frames_ = 0;
  uint64_t unhandled_frames_ = 0;
  protocol::sdo::Client sdo_;
  bool sdo_send_failed_ = false;
  double sdo_timeout_s_;
  uint64_t sdo_transfers_ = 0;
};

}  // namespace snake::drivers
