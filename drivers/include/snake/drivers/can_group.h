#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "snake/drivers/canopen_master.h"
#include "snake/drivers/group_io.h"
#include "snake/protocol/pdo.h"

// Cyclic group I/O over CANopen (GroupIo): per cycle one RPDO1 per module that has a live
// command, then SYNC; TPDO1 (motion) and TPDO2 (IMU) from every module, TPDO3/4 every N-th
// SYNC, collected until every module answered or the deadline. The fixed mapping and the bus
// budget are protocol/CAN.md section 3.
//
// Sequence numbers: every cycle's RPDO1 carries the cycle's sequence (1..255); TPDO1 echoes the
// sequence of the RPDO1 applied at that SYNC (round trip, late and duplicate answers), and its
// 4-bit counter gives lost and reordered feedback. A boot-up heartbeat is a reboot.
//
// Real-time: Cycle(), Flush() and Resume() never allocate, lock, throw or block beyond the
// deadline (they wait through TimeSource::SleepUntilNs, which in simulated time advances the
// emulator). The transport's own calls are what they are (SimCanBus endpoints take a mutex).
// Bus thread only, like the CanopenMaster it uses.
namespace snake::drivers {

/// CAN-specific counters per module, beside ModuleLinkStats.
struct CanModuleStats {
  uint64_t tpdo1_lost = 0;               // gaps in the TPDO1 counter (feedback lost on the bus)
  uint64_t commands_unacknowledged = 0;  // fresh feedback that acknowledged an older command
  uint64_t commands_clamped = 0;         // a setpoint saturated in the RPDO1 encoding
  uint64_t imu = 0;                      // TPDO2 received
  uint64_t power = 0;                    // TPDO3 received
  uint64_t spring = 0;                   // TPDO4 received
  uint64_t gain_writes = 0;              // SDO downloads of a loop gain sent (retries included)
  uint64_t gain_writes_refused = 0;      // answered with an SDO abort (the gain is given up)
  uint64_t gain_writes_timed_out = 0;    // no answer in gain_write_timeout_s
  uint64_t gain_writes_given_up = 0;     // timed out after its retries too
  uint64_t gain_answers_late = 0;        // an answer in the quiet period after a timeout (dropped)
};

/// Whole-group counters.
struct CanGroupStats {
  uint64_t cycles = 0;
  uint64_t syncs_sent = 0;
  uint64_t sync_refused = 0;     // SYNC not accepted by the bus (queue full, bus-off)
  uint64_t flushes = 0;
  uint64_t frames_flushed = 0;   // dropped from the transmit queue by Flush()
  uint64_t releases_sent = 0;    // "not commanded" RPDO1s of the first cycle after Resume()
  uint64_t foreign_frames = 0;   // PDOs from node-IDs outside the group
};

class CanGroup final : public GroupIo {
 public:
  struct Options {
    /// Node-IDs in chain order: node_ids[i] is chain index i (head first). 1..127, unique.
    std::vector<uint8_t> node_ids;
    double bitrate_bps = 1e6;
    double rate_hz = 100;           // the rate the group is admitted for (the bus budget)
    /// TPDO3/TPDO4 every N-th SYNC (1..240); Start() writes it to 0x1802:2 and 0x1803:2.
    int slow_divider = 10;
    /// Admission: the cyclic traffic may use at most this fraction of the bus (worst-case bit
    /// stuffing), leaving room for SDO, heartbeats, EMCY and retransmissions.
    double utilisation_limit = 0.75;
    double poll_step_s = 20e-6;     // on buses that cannot wait (in-process), the step between polls
    size_t rx_batch = 128;          // frames per Poll()
    std::string name = "can";
    /// Module gains (SetGains) go by expedited SDO download (0x2100:1 kp and :3 kd of the
    /// position loop, 0x2101:1 kp of the velocity loop), one transfer per module at a time
    /// (CiA 301) and at most this many started per cycle (1..128), in the bus time the cyclic
    /// PDOs leave (utilisation_limit). A write not answered in gain_write_timeout_s ((0, 10] s)
    /// is sent again after a quiet period of the same length (a late answer then is dropped,
    /// not taken for the next write), at most gain_write_retries (0..100) times, and then
    /// given up; an SDO abort gives that gain up at once. Both count in GainsFailed().
    int gain_writes_per_cycle = 2;
    double gain_write_timeout_s = 0.05;
    int gain_write_retries = 3;
  };

  /// Checks the options and the bus budget and allocates everything Cycle() needs.
  /// @throws std::invalid_argument naming the bad option, or, when the rate needs more than
  /// utilisation_limit of the bus, e.g. "16 modules at 200 Hz need 136 % of 1 Mbit/s; the
  /// highest rate within 75 % is 110.2 Hz".
  CanGroup(CanopenMaster& master, const Options& options);

  /// Setup (blocking, not real-time): writes the slow-PDO divider to every module by SDO, starts
  /// them (NMT start) and has the master watch their heartbeats. Cycle() works from here on.
  /// @throws std::runtime_error naming the module and the SDO failure.
  void Start();

  int size() const override { return static_cast<int>(modules_.size()); }
  CycleResult Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                    std::span<JointFeedback> feedback) override;
  /// Split phase (GroupIo): Cycle() is Begin() + Collect(deadline) + End().
  bool SupportsSplitPhase() const override { return true; }
  CycleResult Begin(std::span<const JointCommand> commands, std::span<JointFeedback> feedback) override;
  bool Collect(int64_t deadline_ns, std::span<JointFeedback> feedback) override;
  CycleResult End(std::span<JointFeedback> feedback) override;
  /// Stop / e-stop: drops every frame still queued for the bus (CanBus::FlushTx) and refuses
  /// Cycle() until Resume().
  void Flush() override;
  /// Accepts cycles again. The first cycle after it gives every module without a command an
  /// RPDO1 with nothing commanded, which replaces any RPDO1 a module buffered before the
  /// Flush (synchronous RPDOs wait in the module for the next SYNC), so nothing from before
  /// the stop is applied.
  void Resume() override;
  const ModuleLinkStats& link_stats(int index) const override { return link_[static_cast<size_t>(index)]; }
  std::string name() const override { return options_.name; }
  /// Module gains by SDO from the cycle (Options::gain_writes_per_cycle): merged into the set
  /// the group keeps, and the gains this set gives are written to every module; a module whose
  /// reboot is detected gets the whole kept set again. False for an invalid set (GainsRequest::valid); nothing changes then.
  bool SupportsGains() const override { return true; }
  bool SetGains(const GainsRequest& gains) override;
  /// Modules with a gain write still to send or to be answered (given-up ones do not count).
  int GainsPending() const override;
  /// Modules that gave a gain of the last set up (an abort, or no answer after the retries).
  int GainsFailed() const override;

  const CanModuleStats& can_stats(int index) const { return can_[static_cast<size_t>(index)]; }
  const CanGroupStats& stats() const { return stats_; }
  const protocol::pdo::CyclicBudget& budget() const { return budget_; }
  uint8_t node_id(int index) const { return modules_[static_cast<size_t>(index)].node_id; }
  /// The bus state as the master last saw it (bus-off: Cycle() returns kSendFailed).
  CanBusState bus_state() const { return master_.bus_state(); }
  bool started() const { return started_; }
  bool flushed() const { return flushed_; }

 private:
  struct ModuleState {
    uint8_t node_id = 0;
    uint8_t sent_seq = 0;        // sequence of the RPDO1 sent this cycle (0: none)
    bool answered = false;       // fresh TPDO1 this cycle
    bool imu_seen = false;
    bool power_seen = false;
    bool spring_seen = false;
    int last_counter = -1;       // TPDO1 counter of the last accepted TPDO1; -1 unknown
    uint64_t last_sync_index = 0;  // the SYNC that TPDO1 answered
    int slow_phase = -1;         // SYNC index mod slow_divider at which TPDO3/4 come; -1 unknown
    uint32_t boot_ups = 0;       // the master's count when last looked at
    bool release_pending = false;
    // The loop gains to write by SDO: position kp, position kd, velocity kp.
    enum class Write : uint8_t { kNone, kDue, kSent };
    std::array<Write, 3> gain_write{};
    std::array<uint8_t, 3> gain_tries{};
    int in_flight = -1;          // the gain whose SDO download awaits its answer
    int64_t sent_ns = 0;
    int64_t quiet_until_ns = 0;  // after a timeout: no new write before this
    bool gains_failed = false;   // a gain of the last set was given up
  };
  void MarkGainsDue(ModuleState& m, const GainsRequest& which) noexcept;
  void SendGainWrites(int64_t now_ns) noexcept;
  /// True when `rx` answered this group's gain write (handled here, not by the master).
  bool HandleGainAnswer(const CanRxFrame& rx) noexcept;

  void HandleRx(const CanRxFrame& rx, bool in_window, std::span<JointFeedback> feedback, CycleResult* result);
  void HandleMotion(int index, const CanRxFrame& rx, bool in_window, std::span<JointFeedback> feedback);
  void CheckReboots(CycleResult* result);
  bool Complete() const;

  CanopenMaster& master_;
  CanBus& bus_;
  TimeSource& time_;
  Options options_;
  protocol::pdo::CyclicBudget budget_;
  int64_t poll_step_ns_ = 0;
  std::vector<ModuleState> modules_;
  std::vector<ModuleLinkStats> link_;
  std::vector<CanModuleStats> can_;
  std::array<int16_t, 128> index_of_node_{};
  std::vector<CanRxFrame> rx_;
  std::array<int64_t, 256> sync_tx_ns_{};  // by RPDO1 sequence: when that cycle's SYNC was queued
  int64_t earliest_answer_ns_ = 0;  // this cycle: no answer to its SYNC can arrive before
  int min_rpdo_bits_ = 0, min_sync_bits_ = 0, min_tpdo_bits_ = 0;
  uint8_t seq_ = 0;
  uint64_t sync_index_ = 0;
  bool open_ = false;          // Begin() sent a cycle that End() has not closed
  CycleResult pending_;        // the open cycle's result so far
  int64_t last_rx_ns_ = 0;     // the open cycle's last frame
  bool started_ = false;
  bool flushed_ = false;
  CanGroupStats stats_;
  GainsRequest gains_;       // the set the modules should hold (SetGains, merged)
  size_t gain_cursor_ = 0;   // round-robin start of the next cycle's gain writes
};

/// "16 modules at 200 Hz need 136 % of 1 Mbit/s; the highest rate within 75 % is 110.2 Hz"
/// when the budget does not fit, else empty. For tools and the admission check.
std::string CanBudgetRefusal(const protocol::pdo::BudgetOptions& options);

}  // namespace snake::drivers
