#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <iosfwd>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "snake/daemon/candump_log.h"
#include "snake/daemon/spsc_queue.h"

// snaked's telemetry log: an sqlite3 database (WAL, synchronous=NORMAL) written by one writer
// thread in batched transactions, and optionally a raw CAN frame log in candump -l format.
//
// Threads:
//  - the control thread (one, real time) calls the Push() overloads and RtPushEvent(). These
//    never block, never allocate, never lock and never throw: each copies a plain struct into a
//    bounded single-producer/single-consumer ring (SpscQueue) preallocated in the constructor.
//  - any other thread (CLI sessions, the mission interpreter, the supervisor) calls LogEvent()
//    and WriteManifest(); these take a mutex and may allocate, and are not for the control thread.
//  - the writer thread, owned by TelemetryLog, drains the rings every batch_period_s (or sooner
//    when a batch fills), writes one transaction per batch, and runs retention in small steps.
//
// Drop policy:
//  - samples (feedback, commands, estimates, gait parameters, loop statistics, CAN frames): when a
//    ring is full, Push() returns false, the sample is dropped and that table's `dropped`
//    counter increments. Every sample accepted by Push() is written (rows_written + dropped ==
//    pushed, per table, once the log is flushed).
//  - events are never dropped by the log:
//    * LogEvent() (non-real-time threads) appends to an unbounded mutex-protected queue; it
//      cannot fail short of std::bad_alloc.
//    * RtPushEvent() (the control thread) uses its own ring, sized for the worst case (default
//      8192 events of 128 bytes, 1 MB: at the 1 kHz loop, 8 s of an event every cycle with sqlite
//      stalled). The writer drains it before any sample, in every batch. If it is nevertheless
//      full, RtPushEvent() stores nothing and returns false ([[nodiscard]]): the event has NOT
//      been logged and stays the caller's to keep and push again on a later cycle. The failure
//      latches stats().events_overflowed and counts stats().event_ring_full; the writer records
//      a `telemetry` event saying how many pushes were refused, and the supervisor is expected
//      to treat events_overflowed as a fault (logging has fallen seconds behind). Nothing is
//      ever lost without the caller being told at the moment of the push.
//  - WriteManifest() writes the whole chain manifest as one transaction, synchronously.
//  - when another connection holds the database's write lock, the writer waits for it (busy
//    timeout 2 s) before taking anything out of the queues, then tries again a batch period
//    later: samples pile up in the rings and are dropped there, counted; events wait.
//  - an sqlite failure in the writer (disk full, I/O error) loses that batch: its rows are
//    counted as dropped, events included, and reported in stats().write_errors / last_error.
//    This is the one way an accepted event can be lost, and it is counted, not silent.
//
// Durability: WAL with synchronous=NORMAL survives a crash of snaked (kill -9) with every
// committed batch intact; what was still in the rings or in the open transaction is lost (at
// most the last batch plus the rings' contents). A power loss may also lose the last
// committed batches (synchronous=NORMAL does not fsync each commit), never the database.
//
// Retention (sample tables only; events and the manifest are kept): rows older than
// max_age_s before the newest row of the same table (the log's time axis is the daemon's
// clock, which need not be wall time), and rows whose id is max_rows or more below the newest
// id (ids grow by one per row, so that keeps the newest max_rows rows; fewer if the age limit
// has already made gaps). The writer checks
// every check_period_s and deletes at most step_rows rows per table per step, in its own
// transaction between batches, so a batch is never delayed by more than one step.
namespace snake::daemon {

/// 2: feedback gained the IMU columns (accel_*_m_s2, gyro_*_rad_s); a version 1 file is
/// migrated when opened (the columns added, empty in its old rows).
inline constexpr int kTelemetrySchemaVersion = 2;
inline constexpr std::size_t kMaxGaitParameters = 8;
inline constexpr std::size_t kGaitNameSize = 24;      // with the terminating NUL
inline constexpr std::size_t kRtEventTextSize = 112;  // with the terminating NUL
inline constexpr std::int32_t kNoModule = -1;
inline constexpr double kNoValue = std::numeric_limits<double>::quiet_NaN();  // stored as NULL

/// Per-module joint feedback.
struct FeedbackSample {
  double time_s{};
  std::int32_t module{};
  double position_rad{};
  double velocity_rad_s{};
  double torque_Nm{};
  double current_A{};
  double temperature_degC{};
  std::uint32_t fault_mask{};
  /// The module's IMU, in its own frame; NaN (stored as NULL) where it reported none.
  std::array<double, 3> accel_m_s2{kNoValue, kNoValue, kNoValue};
  std::array<double, 3> gyro_rad_s{kNoValue, kNoValue, kNoValue};
};

/// Per-module command sent to the joint.
struct CommandSample {
  double time_s{};
  std::int32_t module{};
  std::uint8_t mode{};  ///< the drivers' command mode number
  double position_rad{};
  double velocity_rad_s{};
  double torque_Nm{};
};

/// The chain's attitude estimate.
struct EstimateSample {
  double time_s{};
  std::array<double, 4> quaternion_wxyz{1.0, 0.0, 0.0, 0.0};
  double roll_rad{};
  double pitch_rad{};
  double yaw_rad{};
  bool healthy{};
  std::uint32_t outliers{};
};

/// The running gait's parameters (name NUL-terminated, truncated to kGaitNameSize - 1).
struct GaitParameterSample {
  double time_s{};
  std::array<char, kGaitNameSize> gait{};
  std::uint8_t num_parameters{};  ///< <= kMaxGaitParameters; the rest are NULL in the table
  std::array<double, kMaxGaitParameters> parameters{};
};

/// The control loop's period statistics over its last reporting window.
struct LoopStatsSample {
  double time_s{};
  double period_p50_s{};
  double period_p99_s{};
  double period_max_s{};
  std::uint64_t cycles{};
  std::uint64_t overruns{};
};

enum class EventKind : std::uint8_t { kFault, kStateChange, kCliCommand, kMissionLine, kTelemetry };
/// The name stored in the events table: "fault", "state_change", "cli_command", "mission_line",
/// "telemetry".
std::string_view EventKindName(EventKind kind);

/// An event from the control thread: fixed storage, text truncated to kRtEventTextSize - 1.
struct RtEvent {
  double time_s{};
  EventKind kind{};
  std::int32_t module{kNoModule};
  std::array<char, kRtEventTextSize> text{};
};
/// Fills an RtEvent, truncating `text`. Real-time safe.
RtEvent MakeRtEvent(double time_s, EventKind kind, std::int32_t module, std::string_view text) noexcept;
/// Copies `name` into a GaitParameterSample's name, truncating. Real-time safe.
void SetGaitName(GaitParameterSample* sample, std::string_view name) noexcept;

/// One module of the chain manifest, in chain order.
struct ManifestEntry {
  std::int32_t module{};
  std::string serial;
  std::string firmware;
  std::string address;  ///< transport address, e.g. "udp:127.0.0.10:5005" or "can0:node 5"
};

struct RetentionOptions {
  double max_age_s{0.0};      ///< 0: no age limit
  std::uint64_t max_rows{0};  ///< per sample table; 0: no row limit
  double check_period_s{1.0};
  std::uint64_t step_rows{2000};  ///< rows deleted per table per step
};

// The rings are allocated (and zeroed, so their pages are touched) in the constructor: about
// 13 MB with the default capacities (feedback 7.3 MB of 112-byte samples, commands 2.6 MB, CAN
// 1.5 MB, RT events 1 MB).
struct TelemetryLogOptions {
  std::string path;  ///< the sqlite3 database, created if missing
  std::size_t batch_max_rows{4096};
  double batch_period_s{0.05};
  std::size_t feedback_queue_capacity{65536};  ///< 2 s at 1 kHz x 32 modules
  std::size_t command_queue_capacity{65536};
  std::size_t estimate_queue_capacity{4096};
  std::size_t gait_queue_capacity{4096};
  std::size_t loop_stats_queue_capacity{1024};
  std::size_t rt_event_queue_capacity{8192};
  std::size_t can_frame_queue_capacity{65536};
  RetentionOptions retention;
  std::string candump_path;  ///< empty: no raw CAN log
  /// The interface name of each bus (CanLogFrame::bus) in the candump lines.
  std::vector<std::string> can_interfaces{"can0"};
  /// Test hook: the writer sleeps this long after each batch, to make it fall behind.
  double test_writer_delay_s{0.0};
};

struct TableStats {
  std::uint64_t rows_written{};
  std::uint64_t dropped{};
  std::size_t queue_high_water{};  ///< of the table's ring (0 for tables without one)
};

struct TelemetryStats {
  TableStats feedback, commands, estimates, gait_parameters, loop_stats, events, can_frames;
  std::uint64_t batches{};
  double last_batch_latency_s{};  ///< the last batch, from draining the rings to COMMIT
  double max_batch_latency_s{};
  std::uint64_t retention_deleted{};
  std::uint64_t retention_steps{};  ///< retention transactions that deleted rows (<= step_rows per table each)
  bool events_overflowed{};         ///< latched: RtPushEvent() found its ring full
  std::uint64_t event_ring_full{};  ///< RtPushEvent() calls refused
  std::size_t pending_events{};     ///< LogEvent() queue length now
  std::uint64_t write_errors{};     ///< sqlite or candump failures in the writer thread
  std::string last_error;           ///< the last of them, with sqlite's message
};

class TelemetryLog {
 public:
  /// Opens or creates the database, sets WAL and synchronous=NORMAL, creates the schema and
  /// indexes, prepares statements, opens the CAN log if asked, starts the writer thread.
  /// Throws std::invalid_argument for bad options, std::runtime_error (naming the path and
  /// sqlite's message) when the database cannot be opened or is not a snaked telemetry log of
  /// this schema version.
  explicit TelemetryLog(TelemetryLogOptions options);
  /// Close().
  ~TelemetryLog();
  TelemetryLog(const TelemetryLog&) = delete;
  TelemetryLog& operator=(const TelemetryLog&) = delete;

  /// Control thread only (one producer). Real-time safe: no wait, no allocation, no lock, no
  /// throw. False: the ring was full and the sample was dropped (and counted).
  bool Push(const FeedbackSample& sample) noexcept;
  bool Push(const CommandSample& sample) noexcept;
  bool Push(const EstimateSample& sample) noexcept;
  bool Push(const GaitParameterSample& sample) noexcept;
  bool Push(const LoopStatsSample& sample) noexcept;
  /// A raw CAN frame for the candump log (dropped and counted when no CAN log is open).
  bool Push(const CanLogFrame& frame) noexcept;

  /// Control thread only. Real-time safe. False: NOT logged, see the drop policy above.
  [[nodiscard]] bool RtPushEvent(const RtEvent& event) noexcept;

  /// Any thread but the control thread: never dropped; may allocate; takes a mutex briefly.
  void LogEvent(double time_s, EventKind kind, std::int32_t module, std::string_view text);

  /// Any thread but the control thread: writes the chain manifest (a new version, the rows of
  /// `entries` in order) as one transaction, synchronously. Throws std::runtime_error (also
  /// after Close()).
  void WriteManifest(double time_s, const std::vector<ManifestEntry>& entries);

  /// Blocks until everything pushed or logged before the call is committed and any retention
  /// due is done, or the writer failed to get the database (see write_errors). Not for the
  /// control thread.
  void Flush();

  /// Flushes everything, stops and joins the writer, closes the database. Idempotent.
  void Close();

  /// A snapshot; any thread.
  TelemetryStats stats() const;
  /// New retention limits (SIGHUP), used from the writer's next retention step. Any thread.
  /// @throws std::invalid_argument for a negative age.
  void SetRetention(double max_age_s, std::uint64_t max_rows);

  const TelemetryLogOptions& options() const { return options_; }
  /// The schema version the file had when opened, if it was migrated to this one; else 0.
  int migrated_from_version() const { return migrated_from_; }

  /// The rings, counters and sqlite handles; defined in telemetry_log.cc.
  struct Impl;

 private:
  void WriterLoop();

  TelemetryLogOptions options_;
  int migrated_from_ = 0;
  std::unique_ptr<Impl> impl_;
  std::thread writer_;
};

/// A closed time interval for ExportCsv.
struct TimeRange {
  double from_s{};
  double to_s{};
};

/// The tables ExportCsv knows: feedback, commands, estimates, gait_parameters, events,
/// loop_stats, manifest.
const std::vector<std::string>& TelemetryTables();

/// Writes `table` of the telemetry log at `db_path` as CSV to `out`: RFC 4180, a header row of
/// the column names, then one row per record in insertion order; NULL as an empty field; values
/// as sqlite's text conversion prints them (reals with 15 significant digits). With `range`,
/// only the rows with from_s <= time_s <= to_s. Returns the number of data rows. Throws
/// std::invalid_argument for an unknown table (naming it and the valid ones),
/// std::runtime_error when the database cannot be read.
std::uint64_t ExportCsv(const std::string& db_path, std::string_view table, std::optional<TimeRange> range,
                        std::ostream& out);

}  // namespace snake::daemon
