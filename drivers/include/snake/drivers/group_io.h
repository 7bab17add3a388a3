#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <span>
#include <string>

#include "snake/drivers/latency_histogram.h"

// Cyclic group I/O: the one call per control cycle that sends every module of a chain its
// command and collects feedback until a deadline. Implemented over meta links (UDP, serial:
// MetaGroup) and over CANopen (SYNC + PDOs: CanGroup). Real-time safe after Configure():
// Cycle() does not allocate, lock, throw or block beyond its deadline.
//
// Modules are addressed by chain index (0 = head end) once the chain is numbered.
namespace snake::drivers {

inline constexpr float kNotCommanded = std::numeric_limits<float>::quiet_NaN();

/// One module's command for one cycle. NaN = that loop is not commanded.
struct JointCommand {
  float position_rad = kNotCommanded;
  float velocity_rad_s = kNotCommanded;
  float torque_Nm = kNotCommanded;              // tau_d
  float feedforward_torque_Nm = kNotCommanded;  // host model term, added to tau_d
  /// Absolute CLOCK_MONOTONIC (or TimeSource) time after which this command must not be sent.
  /// 0 = no command for this module this cycle (nothing is sent, feedback is still requested).
  int64_t expires_ns = 0;
};

/// One module's feedback as last received. Values keep their last received value when a cycle
/// brings nothing new; `fresh` says whether this cycle delivered it.
struct JointFeedback {
  bool fresh = false;             // received within this cycle's deadline
  uint32_t missed_cycles = 0;     // consecutive cycles without feedback (0 when fresh)
  int64_t rx_ns = 0;              // host receive time of the last feedback
  int64_t round_trip_ns = 0;      // of the last feedback: rx - host tx of the request it answers
  float position_rad = kNotCommanded;
  float velocity_rad_s = kNotCommanded;
  float torque_Nm = kNotCommanded;
  float deflection_rad = kNotCommanded;
  float motor_position_rad = kNotCommanded;
  float motor_current_A = kNotCommanded;
  float bus_voltage_V = kNotCommanded;
  float board_temperature_C = kNotCommanded;
  float winding_temperature_C = kNotCommanded;
  std::array<float, 3> accel_m_s2{kNotCommanded, kNotCommanded, kNotCommanded};
  std::array<float, 3> gyro_rad_s{kNotCommanded, kNotCommanded, kNotCommanded};
  uint32_t fault_flags = 0;       // bit (c-1) per active fault code c (faults.proto)
  uint32_t limit_flags = 0;       // bit (c-32) per active limit code c
  bool command_expired = false;   // the module's lifetime watchdog fired
};

/// Loop gains for every module of a group, in meta.proto LoopGains units: the position loop's
/// P (N*m/rad) and D (N*m*s/rad), the velocity loop's P (N*m*s/rad). NaN: that gain stays as
/// the module has it.
struct GainsRequest {
  float position_kp_Nm_rad = kNotCommanded;
  float position_kd_Nms_rad = kNotCommanded;
  float velocity_kp_Nms_rad = kNotCommanded;
  bool any() const;
  /// any(), and every gain given is finite and not negative: what a group accepts.
  bool valid() const;
  /// Takes every gain `other` gives (its non-NaN fields); the others stay.
  void Merge(const GainsRequest& other);
};

/// Per-module link statistics, kept from Configure() on.
struct ModuleLinkStats {
  uint64_t requests = 0;          // cycles a request was sent to the module
  uint64_t commands_sent = 0;
  uint64_t commands_expired = 0;  // commands dropped because they had expired (never sent)
  uint64_t send_errors = 0;
  uint64_t fresh = 0;             // cycles with feedback in time
  uint64_t missed = 0;            // cycles without
  uint64_t late = 0;              // replies to an earlier cycle that arrived after its deadline
  uint64_t duplicates = 0;        // a reply to a request already answered
  uint64_t reordered = 0;         // module sequence or counter went backwards
  uint64_t reboots = 0;           // module sequence and uptime restarted
  uint64_t foreign = 0;           // replies that matched no request (wrong source, garbage)
  LatencyHistogram round_trip;    // host tx of the request to host rx of its reply
};

enum class CycleStatus : uint8_t {
  kOk,             // every module answered in time
  kPartial,        // some modules answered (see JointFeedback::fresh)
  kNoFeedback,     // nobody answered
  kNotConfigured,  // Configure() has not run, or the group is stopped/flushed
  kSendFailed,     // the transport refused every send (link down, bus off, no ACK)
};

const char* ToString(CycleStatus s);

struct CycleResult {
  CycleStatus status = CycleStatus::kNotConfigured;
  int fresh = 0;                  // modules with feedback this cycle
  int missing = 0;                // modules without
  int expired_commands = 0;       // commands not sent because they had expired
  int reboots_detected = 0;       // modules whose reboot was detected this cycle
  /// A part of the group's transport refused every send (status kSendFailed, or one segment's
  /// of a SegmentedGroup whose others answered): the bus state for the supervisor.
  bool any_send_failed = false;
  int64_t started_ns = 0;
  int64_t finished_ns = 0;        // when the last feedback arrived or the deadline passed
};

class GroupIo {
 public:
  virtual ~GroupIo() = default;
  /// Number of modules (chain indices 0..size()-1).
  virtual int size() const = 0;
  /// One cycle: sends `commands[i]` (unless expired or empty) with a feedback request to module
  /// i, then collects feedback into `feedback[i]` until every module answered or `deadline_ns`.
  /// Both spans must have size() elements. Never allocates or throws.
  virtual CycleResult Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                            std::span<JointFeedback> feedback) = 0;
  /// Split phase, for a group cycle that spans several control periods (a CAN group every N-th
  /// control cycle, its replies taking longer than one period on the bus): Begin() sends what
  /// Cycle() sends and returns at once; Collect() takes the replies that arrived, waiting until
  /// deadline_ns at most, and is true once every module answered; End() closes the cycle and
  /// returns what Cycle() would have (Begin() ends an open cycle first). The control thread
  /// then keeps its period while the bus carries the replies. Groups without it (the default)
  /// have Cycle() only. Never allocate or throw.
  virtual bool SupportsSplitPhase() const { return false; }
  virtual CycleResult Begin(std::span<const JointCommand> /*commands*/, std::span<JointFeedback> /*feedback*/) {
    CycleResult r;
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  virtual bool Collect(int64_t /*deadline_ns*/, std::span<JointFeedback> /*feedback*/) { return false; }
  virtual CycleResult End(std::span<JointFeedback> /*feedback*/) {
    CycleResult r;
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  /// Module gains: merges `gains` (its non-NaN fields) into the set the group keeps and sends
  /// that set to every module with the next cycles, until each has acknowledged it (answered a
  /// request that carried it, without a rejection); a module whose reboot is detected gets it
  /// again. False when this group cannot send gains (CAN: they go by SDO) or a gain is negative
  /// or not finite; nothing changes then. Never allocates or throws.
  virtual bool SupportsGains() const { return false; }
  virtual bool SetGains(const GainsRequest& /*gains*/) { return false; }
  /// Modules that have not yet acknowledged the last SetGains.
  virtual int GainsPending() const { return 0; }
  /// Modules that gave a gain of the last SetGains up (a group that cannot retry for ever: CAN's
  /// SDO abort, or no answer after its retries); they are not pending. 0 for groups that keep
  /// sending until the module takes them (MetaGroup).
  virtual int GainsFailed() const { return 0; }
  /// Stop / e-stop: drop every queued command, in this process and where the transport allows
  /// in the kernel or bus queue, so nothing stale is sent later. The group refuses Cycle() with
  /// kNotConfigured until Resume().
  virtual void Flush() = 0;
  virtual void Resume() = 0;
  virtual const ModuleLinkStats& link_stats(int index) const = 0;
  virtual std::string name() const = 0;
};

}  // namespace snake::drivers
