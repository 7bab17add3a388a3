#include "snake/daemon/telemetry_log.h"

#include <sqlite3.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <mutex>
#include <ostream>
#include <stdexcept>
#include <utility>

namespace snake::daemon {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The schema. Every sample table has an INTEGER PRIMARY KEY (insertion order, which retention
// and the CSV export use) and an index on time_s; per-module tables also on (module, time_s).
constexpr const char* kSchemaSql = R"sql(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS feedback(
  id INTEGER PRIMARY KEY, time_s REAL NOT NULL, module INTEGER NOT NULL, position_rad REAL,
  velocity_rad_s REAL, torque_Nm REAL, current_A REAL, temperature_degC REAL, fault_mask INTEGER,
  accel_x_m_s2 REAL, accel_y_m_s2 REAL, accel_z_m_s2 REAL, gyro_x_rad_s REAL, gyro_y_rad_s REAL,
  gyro_z_rad_s REAL);
CREATE INDEX IF NOT EXISTS feedback_time ON feedback(time_s);
CREATE INDEX IF NOT EXISTS feedback_module_time ON feedback(module, time_s);
CREATE TABLE IF NOT EXISTS commands(
  id INTEGER PRIMARY KEY, time_s REAL NOT NULL, module INTEGER NOT NULL, mode INTEGER,
  position_rad REAL, velocity_rad_s REAL, torque_Nm REAL);
CREATE INDEX IF NOT EXISTS commands_time ON commands(time_s);
CREATE INDEX IF NOT EXISTS commands_module_time ON commands(module, time_s);
CREATE TABLE IF NOT EXISTS estimates(
  id INTEGER PRIMARY KEY, time_s REAL NOT NULL, qw REAL, qx REAL, qy REAL, qz REAL, roll_rad REAL,
  pitch_rad REAL, yaw_rad REAL, healthy INTEGER, outliers INTEGER);
CREATE INDEX IF NOT EXISTS estimates_time ON estimates(time_s);
CREATE TABLE IF NOT EXISTS gait_parameters(
  id INTEGER PRIMARY KEY, time_s REAL NOT NULL, gait TEXT, num_parameters INTEGER, p0 REAL,
  p1 REAL, p2 REAL, p3 REAL, p4 REAL, p5 REAL, p6 REAL, p7 REAL);
CREATE INDEX IF NOT EXISTS gait_parameters_time ON gait_parameters(time_s);
CREATE TABLE IF NOT EXISTS events(
  id INTEGER PRIMARY KEY, time_s REAL NOT NULL, kind TEXT NOT NULL, module INTEGER, text TEXT);
CREATE INDEX IF NOT EXISTS events_time ON events(time_s);
CREATE INDEX IF NOT EXISTS events_module_time ON events(module, time_s);
CREATE INDEX IF NOT EXISTS events_kind_time ON events(kind, time_s);
CREATE TABLE IF NOT EXISTS loop_stats(
  id INTEGER PRIMARY KEY, time_s REAL NOT NULL, period_p50_s REAL, period_p99_s REAL,
  period_max_s REAL, cycles INTEGER, overruns INTEGER);
CREATE INDEX IF NOT EXISTS loop_stats_time ON loop_stats(time_s);
CREATE TABLE IF NOT EXISTS manifest(
  id INTEGER PRIMARY KEY, version INTEGER NOT NULL, time_s REAL NOT NULL, module INTEGER NOT NULL,
  serial TEXT, firmware TEXT, address TEXT);
CREATE INDEX IF NOT EXISTS manifest_time ON manifest(time_s);
CREATE INDEX IF NOT EXISTS manifest_version_module ON manifest(version, module);
)sql";

// The tables retention applies to.
constexpr const char* kSampleTables[] = {"feedback", "commands", "estimates", "gait_parameters", "loop_stats"};

std::string SqliteError(sqlite3* db) { return db != nullptr ? sqlite3_errmsg(db) : "out of memory"; }

struct Statement {
  sqlite3_stmt* stmt{};
  Statement() = default;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement() { sqlite3_finalize(stmt); }
};

void Prepare(sqlite3* db, const char* sql, Statement* out, const std::string& path) {
  if (sqlite3_prepare_v2(db, sql, -1, &out->stmt, nullptr) != SQLITE_OK)
    throw std::runtime_error("telemetry log '" + path + "': cannot prepare '" + sql + "': " + SqliteError(db));
}

void Exec(sqlite3* db, const char* sql, const std::string& path) {
  char* message = nullptr;
  if (sqlite3_exec(db, sql, nullptr, nullptr, &message) != SQLITE_OK) {
    std::string what = "telemetry log '" + path + "': " + (message != nullptr ? message : SqliteError(db));
    sqlite3_free(message);
    throw std::runtime_error(what);
  }
}

std::string QueryText(sqlite3* db, const char* sql, const std::string& path) {
  Statement s;
  Prepare(db, sql, &s, path);
  const int rc = sqlite3_step(s.stmt);
  if (rc == SQLITE_ROW) {
    const unsigned char* text = sqlite3_column_text(s.stmt, 0);
    return text != nullptr ? reinterpret_cast<const char*>(text) : "";
  }
  if (rc == SQLITE_DONE) return "";
  throw std::runtime_error("telemetry log '" + path + "': " + SqliteError(db));
}

std::string_view NameOf(const std::array<char, kGaitNameSize>& a) {
  return std::string_view(a.data(), strnlen(a.data(), a.size()));
}

struct PendingEvent {
  double time_s{};
  EventKind kind{};
  std::int32_t module{};
  std::string text;
};

struct Counter {
  std::atomic<std::uint64_t> written{0};
  std::atomic<std::uint64_t> dropped{0};
};

}  // namespace

std::string_view EventKindName(EventKind kind) {
  switch (kind) {
    case EventKind::kFault:
      return "fault";
    case EventKind::kStateChange:
      return "state_change";
    case EventKind::kCliCommand:
      return "cli_command";
    case EventKind::kMissionLine:
      return "mission_line";
    case EventKind::kTelemetry:
      return "telemetry";
  }
  return "unknown";
}

RtEvent MakeRtEvent(double time_s, EventKind kind, std::int32_t module, std::string_view text) noexcept {
  RtEvent e;
  e.time_s = time_s;
  e.kind = kind;
  e.module = module;
  const std::size_t n = std::min(text.size(), e.text.size() - 1);
  std::memcpy(e.text.data(), text.data(), n);
  e.text[n] = '\0';
  return e;
}

void SetGaitName(GaitParameterSample* sample, std::string_view name) noexcept {
  const std::size_t n = std::min(name.size(), sample->gait.size() - 1);
  std::memcpy(sample->gait.data(), name.data(), n);
  sample->gait[n] = '\0';
}

struct TelemetryLog::Impl {
  explicit Impl(const TelemetryLogOptions& o)
      : feedback(o.feedback_queue_capacity),
        commands(o.command_queue_capacity),
        estimates(o.estimate_queue_capacity),
        gaits(o.gait_queue_capacity),
        loop_stats(o.loop_stats_queue_capacity),
        rt_events(o.rt_event_queue_capacity),
        can_frames(o.can_frame_queue_capacity) {}

  ~Impl() { CloseDb(); }

  void CloseDb() {
    std::lock_guard lock(db_mu);
    // Statements first: sqlite3_close refuses a handle with live statements.
    for (Statement* s : {&ins_feedback, &ins_command, &ins_estimate, &ins_gait, &ins_loop, &ins_event, &ins_manifest}) {
      sqlite3_finalize(s->stmt);
      s->stmt = nullptr;
    }
    sqlite3_close(db);
    db = nullptr;
  }

  sqlite3* db{};
  std::string path;
  Statement ins_feedback, ins_command, ins_estimate, ins_gait, ins_loop, ins_event, ins_manifest;

  SpscQueue<FeedbackSample> feedback;
  SpscQueue<CommandSample> commands;
  SpscQueue<EstimateSample> estimates;
  SpscQueue<GaitParameterSample> gaits;
  SpscQueue<LoopStatsSample> loop_stats;
  SpscQueue<RtEvent> rt_events;
  SpscQueue<CanLogFrame> can_frames;
  std::unique_ptr<CandumpLogWriter> candump;

  Counter c_feedback, c_commands, c_estimates, c_gaits, c_loop, c_events, c_can;
  std::atomic<std::uint64_t> batches{0};
  std::atomic<double> last_batch_latency_s{0.0};
  std::atomic<double> max_batch_latency_s{0.0};
  std::atomic<std::uint64_t> retention_deleted{0};
  // SetRetention(): the limits the writer uses from its next retention step on.
  std::atomic<double> live_max_age_s{0.0};
  std::atomic<std::uint64_t> live_max_rows{0};
  std::atomic<std::uint64_t> retention_steps{0};
  std::atomic<bool> events_overflowed{false};
  std::atomic<std::uint64_t> event_ring_full{0};
  std::uint64_t event_ring_full_reported{0};  // writer only
  double last_rt_event_time_s{0.0};           // writer only: stamps the ring-full note

  // Serializes use of `db` between the writer thread and WriteManifest().
  std::mutex db_mu;

  // Writer control and the non-real-time event queue.
  mutable std::mutex mu;
  std::condition_variable wake;
  std::condition_variable flushed;
  std::deque<PendingEvent> events;
  bool stop{false};
  bool writer_done{false};
  std::uint64_t flush_requested{0};
  std::uint64_t flush_done{0};
  std::uint64_t write_errors{0};
  std::string last_error;

  void RecordError(const std::string& what) {
    std::lock_guard lock(mu);
    ++write_errors;
    last_error = what;
  }
};

namespace {

void ThrowIfBad(const TelemetryLogOptions& o) {
  if (o.path.empty()) throw std::invalid_argument("telemetry log: empty database path");
  if (o.batch_max_rows == 0) throw std::invalid_argument("telemetry log: batch_max_rows must be at least 1");
  if (!(o.batch_period_s > 0.0)) throw std::invalid_argument("telemetry log: batch_period_s must be positive");
  if (o.retention.max_age_s < 0.0) throw std::invalid_argument("telemetry log: retention max_age_s is negative");
  if (o.retention.step_rows == 0) throw std::invalid_argument("telemetry log: retention step_rows must be at least 1");
  for (std::size_t c :
       {o.feedback_queue_capacity, o.command_queue_capacity, o.estimate_queue_capacity, o.gait_queue_capacity,
        o.loop_stats_queue_capacity, o.rt_event_queue_capacity, o.can_frame_queue_capacity})
    if (c == 0) throw std::invalid_argument("telemetry log: queue capacities must be at least 1");
}

// sqlite3_bind_* return codes are ignored: the statements are ours and the indexes constant;
// a failure surfaces in sqlite3_step.
void BindInt(sqlite3_stmt* s, int i, std::int64_t v) { sqlite3_bind_int64(s, i, v); }
void BindReal(sqlite3_stmt* s, int i, double v) { sqlite3_bind_double(s, i, v); }
void BindText(sqlite3_stmt* s, int i, std::string_view v) {
  sqlite3_bind_text(s, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
}

}  // namespace

TelemetryLog::TelemetryLog(TelemetryLogOptions options) : options_(std::move(options)) {
  ThrowIfBad(options_);
  impl_ = std::make_unique<Impl>(options_);
  Impl& s = *impl_;
  s.live_max_age_s = options_.retention.max_age_s;
  s.live_max_rows = options_.retention.max_rows;
  s.path = options_.path;
  const int rc = sqlite3_open_v2(options_.path.c_str(), &s.db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc != SQLITE_OK)
    throw std::runtime_error("telemetry log: cannot open '" + options_.path + "': " + SqliteError(s.db));
  sqlite3_busy_timeout(s.db, 2000);
  // sqlite opens lazily: read the schema now so that a file that is not a database fails here.
  if (sqlite3_exec(s.db, "SELECT COUNT(*) FROM sqlite_master", nullptr, nullptr, nullptr) != SQLITE_OK)
    throw std::runtime_error("telemetry log: cannot open '" + options_.path + "': " + SqliteError(s.db));
  const std::string mode = QueryText(s.db, "PRAGMA journal_mode=WAL", s.path);
  if (mode != "wal")
    throw std::runtime_error("telemetry log '" + s.path + "': cannot enable WAL (journal_mode is '" + mode + "')");
  Exec(s.db, "PRAGMA synchronous=NORMAL", s.path);
  Exec(s.db, "BEGIN", s.path);
  Exec(s.db, kSchemaSql, s.path);
  const std::string version = QueryText(s.db, "SELECT value FROM meta WHERE key = 'schema_version'", s.path);
  if (version.empty()) {
    const std::string sql =
        "INSERT INTO meta(key, value) VALUES('schema_version', '" + std::to_string(kTelemetrySchemaVersion) + "')";
    Exec(s.db, sql.c_str(), s.path);
  } else if (version == "1") {
    // Version 1 had no IMU columns: add them (NULL in the old rows; nothing is lost).
    static_assert(kTelemetrySchemaVersion == 2, "migrate every older version");
    try {
      for (const char* column : {"accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2", "gyro_x_rad_s", "gyro_y_rad_s",
                                 "gyro_z_rad_s"}) {
        Exec(s.db, ("ALTER TABLE feedback ADD COLUMN " + std::string(column) + " REAL").c_str(), s.path);
      }
      Exec(s.db, "UPDATE meta SET value = '2' WHERE key = 'schema_version'", s.path);
    } catch (const std::exception&) {
      sqlite3_exec(s.db, "ROLLBACK", nullptr, nullptr, nullptr);  // the file stays version 1, untouched
      throw;
    }
    migrated_from_ = 1;
  } else if (version != std::to_string(kTelemetrySchemaVersion)) {
    Exec(s.db, "ROLLBACK", s.path);
    throw std::runtime_error("telemetry log '" + s.path + "': schema_version " + version + ", this snaked writes " +
                             std::to_string(kTelemetrySchemaVersion));
  }
  Exec(s.db, "COMMIT", s.path);
  Prepare(s.db,
          "INSERT INTO feedback(time_s, module, position_rad, velocity_rad_s, torque_Nm, current_A, "
          "temperature_degC, fault_mask, accel_x_m_s2, accel_y_m_s2, accel_z_m_s2, gyro_x_rad_s, gyro_y_rad_s, "
          "gyro_z_rad_s) VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
          &s.ins_feedback, s.path);
  Prepare(s.db,
          "INSERT INTO commands(time_s, module, mode, position_rad, velocity_rad_s, torque_Nm) "
          "VALUES(?1, ?2, ?3, ?4, ?5, ?6)",
          &s.ins_command, s.path);
  Prepare(s.db,
          "INSERT INTO estimates(time_s, qw, qx, qy, qz, roll_rad, pitch_rad, yaw_rad, healthy, outliers) "
          "VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
          &s.ins_estimate, s.path);
  Prepare(s.db,
          "INSERT INTO gait_parameters(time_s, gait, num_parameters, p0, p1, p2, p3, p4, p5, p6, p7) "
          "VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
          &s.ins_gait, s.path);
  Prepare(s.db,
          "INSERT INTO loop_stats(time_s, period_p50_s, period_p99_s, period_max_s, cycles, overruns) "
          "VALUES(?1, ?2, ?3, ?4, ?5, ?6)",
          &s.ins_loop, s.path);
  Prepare(s.db, "INSERT INTO events(time_s, kind, module, text) VALUES(?1, ?2, ?3, ?4)", &s.ins_event, s.path);
  Prepare(s.db,
          "INSERT INTO manifest(version, time_s, module, serial, firmware, address) "
          "VALUES(?1, ?2, ?3, ?4, ?5, ?6)",
          &s.ins_manifest, s.path);
  if (!options_.candump_path.empty())
    s.candump = std::make_unique<CandumpLogWriter>(options_.candump_path, options_.can_interfaces);
  writer_ = std::thread([this] { WriterLoop(); });
}

TelemetryLog::~TelemetryLog() { Close(); }

void TelemetryLog::Close() {
  if (!writer_.joinable()) return;
  {
    std::lock_guard lock(impl_->mu);
    impl_->stop = true;
  }
  impl_->wake.notify_all();
  writer_.join();
  if (impl_->candump) impl_->candump->Flush();
  impl_->CloseDb();
}

namespace {
/// A sample into its ring, or counted as dropped: the control thread never waits.
template <class Queue, class Counter, class T>
bool PushOrCount(Queue& queue, Counter& counter, const T& sample) noexcept {
  if (queue.TryPush(sample)) return true;
  counter.dropped.fetch_add(1, std::memory_order_relaxed);
  return false;
}
}  // namespace

bool TelemetryLog::Push(const FeedbackSample& sample) noexcept { return PushOrCount(impl_->feedback, impl_->c_feedback, sample); }
bool TelemetryLog::Push(const CommandSample& sample) noexcept { return PushOrCount(impl_->commands, impl_->c_commands, sample); }
bool TelemetryLog::Push(const EstimateSample& sample) noexcept { return PushOrCount(impl_->estimates, impl_->c_estimates, sample); }
bool TelemetryLog::Push(const GaitParameterSample& sample) noexcept { return PushOrCount(impl_->gaits, impl_->c_gaits, sample); }
bool TelemetryLog::Push(const LoopStatsSample& sample) noexcept { return PushOrCount(impl_->loop_stats, impl_->c_loop, sample); }
bool TelemetryLog::Push(const CanLogFrame& frame) noexcept {
  if (impl_->candump && impl_->can_frames.TryPush(frame)) return true;
  impl_->c_can.dropped.fetch_add(1, std::memory_order_relaxed);
  return false;
}

bool TelemetryLog::RtPushEvent(const RtEvent& event) noexcept {
  if (impl_->rt_events.TryPush(event)) return true;
  impl_->event_ring_full.fetch_add(1, std::memory_order_relaxed);
  impl_->events_overflowed.store(true, std::memory_order_relaxed);
  return false;
}

void TelemetryLog::LogEvent(double time_s, EventKind kind, std::int32_t module, std::string_view text) {
  PendingEvent e{time_s, kind, module, std::string(text)};
  std::lock_guard lock(impl_->mu);
  impl_->events.push_back(std::move(e));
}

void TelemetryLog::WriteManifest(double time_s, const std::vector<ManifestEntry>& entries) {
  Impl& s = *impl_;
  std::lock_guard lock(s.db_mu);
  if (s.db == nullptr) throw std::runtime_error("telemetry log '" + s.path + "': closed");
  Exec(s.db, "BEGIN IMMEDIATE", s.path);
  try {
    const std::string v = QueryText(s.db, "SELECT COALESCE(MAX(version), 0) + 1 FROM manifest", s.path);
    const std::int64_t version = std::stoll(v);
    sqlite3_stmt* st = s.ins_manifest.stmt;
    for (const ManifestEntry& m : entries) {
      sqlite3_reset(st);
      BindInt(st, 1, version);
      BindReal(st, 2, time_s);
      BindInt(st, 3, m.module);
      BindText(st, 4, m.serial);
      BindText(st, 5, m.firmware);
      BindText(st, 6, m.address);
      if (sqlite3_step(st) != SQLITE_DONE)
        throw std::runtime_error("telemetry log '" + s.path + "': manifest insert: " + SqliteError(s.db));
    }
    sqlite3_reset(st);
    Exec(s.db, "COMMIT", s.path);
  } catch (...) {
    sqlite3_reset(s.ins_manifest.stmt);
    sqlite3_exec(s.db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

void TelemetryLog::Flush() {
  std::unique_lock lock(impl_->mu);
  if (impl_->writer_done) return;
  const std::uint64_t ticket = ++impl_->flush_requested;
  impl_->wake.notify_all();
  impl_->flushed.wait(lock, [&] { return impl_->flush_done >= ticket || impl_->writer_done; });
}

TelemetryStats TelemetryLog::stats() const {
  const Impl& s = *impl_;
  TelemetryStats t;
  auto fill = [](TableStats* out, const Counter& c, std::size_t high_water) {
    out->rows_written = c.written.load(std::memory_order_relaxed);
    out->dropped = c.dropped.load(std::memory_order_relaxed);
    out->queue_high_water = high_water;
  };
  fill(&t.feedback, s.c_feedback, s.feedback.high_water());
  fill(&t.commands, s.c_commands, s.commands.high_water());
  fill(&t.estimates, s.c_estimates, s.estimates.high_water());
  fill(&t.gait_parameters, s.c_gaits, s.gaits.high_water());
  fill(&t.loop_stats, s.c_loop, s.loop_stats.high_water());
  fill(&t.events, s.c_events, s.rt_events.high_water());
  fill(&t.can_frames, s.c_can, s.can_frames.high_water());
  t.batches = s.batches.load(std::memory_order_relaxed);
  t.last_batch_latency_s = s.last_batch_latency_s.load(std::memory_order_relaxed);
  t.max_batch_latency_s = s.max_batch_latency_s.load(std::memory_order_relaxed);
  t.retention_deleted = s.retention_deleted.load(std::memory_order_relaxed);
  t.retention_steps = s.retention_steps.load(std::memory_order_relaxed);
  t.events_overflowed = s.events_overflowed.load(std::memory_order_relaxed);
  t.event_ring_full = s.event_ring_full.load(std::memory_order_relaxed);
  std::lock_guard lock(s.mu);
  t.pending_events = s.events.size();
  t.write_errors = s.write_errors;
  t.last_error = s.last_error;
  return t;
}

namespace {

// One batch in one transaction. The writer owns everything here but the queues' consumer ends.
class BatchWriter {
 public:
  BatchWriter(TelemetryLog::Impl* s, std::size_t max_rows) : s_(*s), max_rows_(max_rows) {}

  // Returns true when rows remain in the sample rings (the batch was full).
  bool Run() {
    const auto t0 = Clock::now();
    WriteCanLog();
    if (!HasWork()) return false;
    std::lock_guard db_lock(s_.db_mu);
    if (s_.db == nullptr) return false;
    // Take the write lock before taking anything out of the queues: if another connection holds
    // it beyond the busy timeout, everything stays queued (samples are then dropped at the rings,
    // counted, as when sqlite is slow) and the writer tries again after a period.
    if (sqlite3_exec(s_.db, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr) != SQLITE_OK) {
      s_.RecordError("telemetry log '" + s_.path + "': BEGIN: " + SqliteError(s_.db));
      return false;
    }
    in_tx_ = true;
    std::deque<PendingEvent> events;
    {
      std::lock_guard lock(s_.mu);
      events.swap(s_.events);
    }
    // Events first and all of them: they are never dropped, so they never wait for samples.
    for (const PendingEvent& e : events) WriteEvent(e.time_s, e.kind, e.module, e.text);
    RtEvent rt;
    while (s_.rt_events.TryPop(&rt)) {
      WriteEvent(rt.time_s, rt.kind, rt.module,
                 std::string_view(rt.text.data(), strnlen(rt.text.data(), rt.text.size())));
      s_.last_rt_event_time_s = rt.time_s;
    }
    const std::uint64_t refused = s_.event_ring_full.load(std::memory_order_relaxed);
    if (refused != s_.event_ring_full_reported) {
      const std::string text =
          "control-thread event ring full: " + std::to_string(refused - s_.event_ring_full_reported) +
          " push(es) refused (events_overflowed latched)";
      s_.event_ring_full_reported = refused;
      WriteEvent(s_.last_rt_event_time_s, EventKind::kTelemetry, kNoModule, text);
    }
    // Samples, round robin in chunks so no table starves another.
    constexpr std::size_t kChunk = 64;
    bool progress = true;
    while (rows_ < max_rows_ && progress) {
      progress = false;
      progress |= Drain(&s_.feedback, kChunk, &n_feedback_, &s_.c_feedback,
                        [this](const FeedbackSample& x) { return Write(x); });
      progress |= Drain(&s_.commands, kChunk, &n_commands_, &s_.c_commands,
                        [this](const CommandSample& x) { return Write(x); });
      progress |= Drain(&s_.estimates, kChunk, &n_estimates_, &s_.c_estimates,
                        [this](const EstimateSample& x) { return Write(x); });
      progress |=
          Drain(&s_.gaits, kChunk, &n_gaits_, &s_.c_gaits, [this](const GaitParameterSample& x) { return Write(x); });
      progress |=
          Drain(&s_.loop_stats, kChunk, &n_loop_, &s_.c_loop, [this](const LoopStatsSample& x) { return Write(x); });
    }
    const bool more = rows_ >= max_rows_;
    if (in_tx_) {
      if (sqlite3_exec(s_.db, "COMMIT", nullptr, nullptr, nullptr) != SQLITE_OK) {
        s_.RecordError("telemetry log '" + s_.path + "': COMMIT: " + SqliteError(s_.db));
        sqlite3_exec(s_.db, "ROLLBACK", nullptr, nullptr, nullptr);
        // The rows are lost with the transaction: count them as dropped.
        Account(&s_.c_feedback.dropped, &s_.c_commands.dropped, &s_.c_estimates.dropped, &s_.c_gaits.dropped,
                &s_.c_loop.dropped, &s_.c_events.dropped);
      } else {
        Account(&s_.c_feedback.written, &s_.c_commands.written, &s_.c_estimates.written, &s_.c_gaits.written,
                &s_.c_loop.written, &s_.c_events.written);
        s_.batches.fetch_add(1, std::memory_order_relaxed);
        const double latency = SecondsSince(t0);
        s_.last_batch_latency_s.store(latency, std::memory_order_relaxed);
        if (latency > s_.max_batch_latency_s.load(std::memory_order_relaxed))
          s_.max_batch_latency_s.store(latency, std::memory_order_relaxed);
      }
    }
    return more;
  }

 private:
  bool HasWork() const {
    {
      std::lock_guard lock(s_.mu);
      if (!s_.events.empty()) return true;
    }
    return !s_.rt_events.empty() || s_.event_ring_full.load(std::memory_order_relaxed) != s_.event_ring_full_reported ||
           !s_.feedback.empty() || !s_.commands.empty() || !s_.estimates.empty() || !s_.gaits.empty() ||
           !s_.loop_stats.empty();
  }

  // The CAN log is a file of its own: drain what is there now, flush once per batch.
  void WriteCanLog() {
    if (!s_.candump) return;
    CanLogFrame f;
    std::uint64_t lines = 0;
    for (std::size_t i = 0; i < max_rows_ && s_.can_frames.TryPop(&f); ++i) {
      if (s_.candump->Write(f)) {
        ++lines;
      } else {
        s_.c_can.dropped.fetch_add(1, std::memory_order_relaxed);
        s_.RecordError("candump log '" + s_.candump->path() + "': write failed");
      }
    }
    if (lines > 0) s_.candump->Flush();
    s_.c_can.written.fetch_add(lines, std::memory_order_relaxed);
  }

  // Pops up to `chunk` rows of one ring; a row whose insert failed is counted as dropped at once,
  // the others in `*count` until the COMMIT decides.
  template <typename T, typename F>
  bool Drain(SpscQueue<T>* q, std::size_t chunk, std::uint64_t* count, Counter* counter, F&& write) {
    T x;
    std::size_t n = 0;
    while (n < chunk && rows_ < max_rows_ && q->TryPop(&x)) {
      if (write(x))
        ++*count;
      else
        counter->dropped.fetch_add(1, std::memory_order_relaxed);
      ++n;
      ++rows_;
    }
    return n > 0;
  }

  void Account(std::atomic<std::uint64_t>* feedback, std::atomic<std::uint64_t>* commands,
               std::atomic<std::uint64_t>* estimates, std::atomic<std::uint64_t>* gaits,
               std::atomic<std::uint64_t>* loop, std::atomic<std::uint64_t>* events) {
    feedback->fetch_add(n_feedback_, std::memory_order_relaxed);
    commands->fetch_add(n_commands_, std::memory_order_relaxed);
    estimates->fetch_add(n_estimates_, std::memory_order_relaxed);
    gaits->fetch_add(n_gaits_, std::memory_order_relaxed);
    loop->fetch_add(n_loop_, std::memory_order_relaxed);
    events->fetch_add(n_events_, std::memory_order_relaxed);
  }

  bool Step(sqlite3_stmt* st) {
    const bool ok = sqlite3_step(st) == SQLITE_DONE;
    if (!ok) s_.RecordError("telemetry log '" + s_.path + "': insert: " + SqliteError(s_.db));
    sqlite3_reset(st);
    return ok;
  }

  void WriteEvent(double time_s, EventKind kind, std::int32_t module, std::string_view text) {
    sqlite3_stmt* st = s_.ins_event.stmt;
    BindReal(st, 1, time_s);
    BindText(st, 2, EventKindName(kind));
    if (module == kNoModule)
      sqlite3_bind_null(st, 3);
    else
      BindInt(st, 3, module);
    BindText(st, 4, text);
    if (Step(st))
      ++n_events_;
    else
      s_.c_events.dropped.fetch_add(1, std::memory_order_relaxed);
  }

  bool Write(const FeedbackSample& x) {
    sqlite3_stmt* st = s_.ins_feedback.stmt;
    BindReal(st, 1, x.time_s);
    BindInt(st, 2, x.module);
    BindReal(st, 3, x.position_rad);
    BindReal(st, 4, x.velocity_rad_s);
    BindReal(st, 5, x.torque_Nm);
    BindReal(st, 6, x.current_A);
    BindReal(st, 7, x.temperature_degC);
    BindInt(st, 8, x.fault_mask);
    for (int k = 0; k < 3; ++k) {
      BindReal(st, 9 + k, x.accel_m_s2[static_cast<std::size_t>(k)]);  // NaN binds as NULL
      BindReal(st, 12 + k, x.gyro_rad_s[static_cast<std::size_t>(k)]);
    }
    return Step(st);
  }
  bool Write(const CommandSample& x) {
    sqlite3_stmt* st = s_.ins_command.stmt;
    BindReal(st, 1, x.time_s);
    BindInt(st, 2, x.module);
    BindInt(st, 3, x.mode);
    BindReal(st, 4, x.position_rad);
    BindReal(st, 5, x.velocity_rad_s);
    BindReal(st, 6, x.torque_Nm);
    return Step(st);
  }
  bool Write(const EstimateSample& x) {
    sqlite3_stmt* st = s_.ins_estimate.stmt;
    BindReal(st, 1, x.time_s);
    for (int i = 0; i < 4; ++i) BindReal(st, 2 + i, x.quaternion_wxyz[static_cast<std::size_t>(i)]);
    BindReal(st, 6, x.roll_rad);
    BindReal(st, 7, x.pitch_rad);
    BindReal(st, 8, x.yaw_rad);
    BindInt(st, 9, x.healthy ? 1 : 0);
    BindInt(st, 10, x.outliers);
    return Step(st);
  }
  bool Write(const GaitParameterSample& x) {
    sqlite3_stmt* st = s_.ins_gait.stmt;
    BindReal(st, 1, x.time_s);
    BindText(st, 2, NameOf(x.gait));
    const std::size_t n = std::min<std::size_t>(x.num_parameters, kMaxGaitParameters);
    BindInt(st, 3, static_cast<std::int64_t>(n));
    for (std::size_t i = 0; i < kMaxGaitParameters; ++i) {
      const int column = 4 + static_cast<int>(i);
      if (i < n)
        BindReal(st, column, x.parameters[i]);
      else
        sqlite3_bind_null(st, column);
    }
    return Step(st);
  }
  bool Write(const LoopStatsSample& x) {
    sqlite3_stmt* st = s_.ins_loop.stmt;
    BindReal(st, 1, x.time_s);
    BindReal(st, 2, x.period_p50_s);
    BindReal(st, 3, x.period_p99_s);
    BindReal(st, 4, x.period_max_s);
    BindInt(st, 5, static_cast<std::int64_t>(x.cycles));
    BindInt(st, 6, static_cast<std::int64_t>(x.overruns));
    return Step(st);
  }

  TelemetryLog::Impl& s_;
  const std::size_t max_rows_;
  std::size_t rows_{};
  bool in_tx_{};
  std::uint64_t n_feedback_{}, n_commands_{}, n_estimates_{}, n_gaits_{}, n_loop_{}, n_events_{};
};

// One retention step over every sample table, in its own transaction. Returns true when some
// table still has rows to delete.
bool RetentionStep(TelemetryLog::Impl* s, const RetentionOptions& r) {
  if (r.max_age_s <= 0.0 && r.max_rows == 0) return false;
  std::lock_guard db_lock(s->db_mu);
  bool more = false;
  std::uint64_t deleted = 0;
  const auto step = static_cast<std::int64_t>(r.step_rows);
  if (s->db == nullptr) return false;
  if (sqlite3_exec(s->db, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr) != SQLITE_OK) {
    s->RecordError("telemetry log '" + s->path + "': retention BEGIN: " + SqliteError(s->db));
    return false;
  }
  auto run = [&](const std::string& sql, auto bind) {
    Statement st;
    if (sqlite3_prepare_v2(s->db, sql.c_str(), -1, &st.stmt, nullptr) != SQLITE_OK) {
      s->RecordError("telemetry log '" + s->path + "': retention: " + SqliteError(s->db));
      return;
    }
    bind(st.stmt);
    if (sqlite3_step(st.stmt) != SQLITE_DONE) {
      s->RecordError("telemetry log '" + s->path + "': retention: " + SqliteError(s->db));
      return;
    }
    const auto n = static_cast<std::uint64_t>(sqlite3_changes(s->db));
    deleted += n;
    if (n >= r.step_rows) more = true;
  };
  for (const char* table : kSampleTables) {
    const std::string t = table;
    if (r.max_age_s > 0.0) {
      run("DELETE FROM " + t + " WHERE id IN (SELECT id FROM " + t + " WHERE time_s < (SELECT MAX(time_s) FROM " + t +
              ") - ?1 ORDER BY id LIMIT ?2)",
          [&](sqlite3_stmt* st) {
            BindReal(st, 1, r.max_age_s);
            BindInt(st, 2, step);
          });
    }
    if (r.max_rows > 0) {
      // Ids grow by one per row and retention deletes from the oldest, so MAX(id) - max_rows is
      // the newest id to delete: O(log n), where counting or OFFSET would scan max_rows rows.
      run("DELETE FROM " + t + " WHERE id IN (SELECT id FROM " + t + " WHERE id <= (SELECT MAX(id) FROM " + t +
              ") - ?1 ORDER BY id LIMIT ?2)",
          [&](sqlite3_stmt* st) {
            BindInt(st, 1, static_cast<std::int64_t>(r.max_rows));
            BindInt(st, 2, step);
          });
    }
  }
  if (sqlite3_exec(s->db, "COMMIT", nullptr, nullptr, nullptr) != SQLITE_OK) {
    s->RecordError("telemetry log '" + s->path + "': retention COMMIT: " + SqliteError(s->db));
    sqlite3_exec(s->db, "ROLLBACK", nullptr, nullptr, nullptr);
    return false;
  }
  s->retention_deleted.fetch_add(deleted, std::memory_order_relaxed);
  if (deleted > 0) s->retention_steps.fetch_add(1, std::memory_order_relaxed);
  return more;
}

}  // namespace

void TelemetryLog::SetRetention(double max_age_s, std::uint64_t max_rows) {
  if (!(max_age_s >= 0.0)) throw std::invalid_argument("telemetry log: retention max_age_s is negative");
  impl_->live_max_age_s.store(max_age_s, std::memory_order_relaxed);
  impl_->live_max_rows.store(max_rows, std::memory_order_relaxed);
}

void TelemetryLog::WriterLoop() {
  Impl& s = *impl_;
  const auto period = std::chrono::duration<double>(options_.batch_period_s);
  const auto retention_period = std::chrono::duration<double>(options_.retention.check_period_s);
  auto next_retention = Clock::now() + std::chrono::duration_cast<Clock::duration>(retention_period);
  bool retention_pending = false;
  bool backlog = false;
  for (;;) {
    std::uint64_t flush_target = 0;
    bool stopping = false;
    {
      std::unique_lock lock(s.mu);
      if (!backlog && !retention_pending)
        s.wake.wait_for(lock, period, [&] { return s.stop || s.flush_requested != s.flush_done; });
      flush_target = s.flush_requested;
      stopping = s.stop;
    }
    const bool drain_all = stopping || flush_target != s.flush_done;
    do {
      backlog = BatchWriter(&s, options_.batch_max_rows).Run();
      if (options_.test_writer_delay_s > 0.0)
        std::this_thread::sleep_for(std::chrono::duration<double>(options_.test_writer_delay_s));
    } while (drain_all && backlog);
    // Retention: one small step per pass between batches; to completion on a flush.
    const auto now = Clock::now();
    if (retention_pending || now >= next_retention || drain_all) {
      if (!retention_pending) next_retention = now + std::chrono::duration_cast<Clock::duration>(retention_period);
      do {
        RetentionOptions r = options_.retention;
        r.max_age_s = s.live_max_age_s.load(std::memory_order_relaxed);
        r.max_rows = s.live_max_rows.load(std::memory_order_relaxed);
        retention_pending = RetentionStep(&s, r);
      } while (drain_all && retention_pending);
    }
    if (drain_all) {
      {
        std::lock_guard lock(s.mu);
        s.flush_done = flush_target;
      }
      s.flushed.notify_all();
    }
    if (stopping) break;
  }
  {
    std::lock_guard lock(s.mu);
    s.writer_done = true;
  }
  s.flushed.notify_all();
}

const std::vector<std::string>& TelemetryTables() {
  static const std::vector<std::string> tables = {"feedback", "commands",   "estimates", "gait_parameters",
                                                  "events",   "loop_stats", "manifest"};
  return tables;
}

namespace {

void WriteCsvField(std::ostream& out, std::string_view v) {
  if (v.find_first_of(",\"\r\n") == std::string_view::npos) {
    out << v;
    return;
  }
  out << '"';
  for (char c : v) {
    if (c == '"') out << '"';
    out << c;
  }
  out << '"';
}

}  // namespace

std::uint64_t ExportCsv(const std::string& db_path, std::string_view table, std::optional<TimeRange> range,
                        std::ostream& out) {
  const auto& tables = TelemetryTables();
  if (std::find(tables.begin(), tables.end(), table) == tables.end()) {
    std::string valid;
    for (const auto& t : tables) valid += (valid.empty() ? "" : ", ") + t;
    throw std::invalid_argument("unknown telemetry table '" + std::string(table) + "' (valid: " + valid + ")");
  }
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    const std::string what = "telemetry log: cannot open '" + db_path + "': " + SqliteError(db);
    sqlite3_close(db);
    throw std::runtime_error(what);
  }
  std::unique_ptr<sqlite3, int (*)(sqlite3*)> guard(db, sqlite3_close);
  sqlite3_busy_timeout(db, 2000);
  std::string sql = "SELECT * FROM " + std::string(table);
  if (range) sql += " WHERE time_s >= ?1 AND time_s <= ?2";
  sql += " ORDER BY id";
  Statement st;
  Prepare(db, sql.c_str(), &st, db_path);
  if (range) {
    BindReal(st.stmt, 1, range->from_s);
    BindReal(st.stmt, 2, range->to_s);
  }
  const int columns = sqlite3_column_count(st.stmt);
  for (int c = 0; c < columns; ++c) {
    if (c > 0) out << ',';
    WriteCsvField(out, sqlite3_column_name(st.stmt, c));
  }
  out << '\n';
  std::uint64_t rows = 0;
  int rc = SQLITE_OK;
  while ((rc = sqlite3_step(st.stmt)) == SQLITE_ROW) {
    for (int c = 0; c < columns; ++c) {
      if (c > 0) out << ',';
      const unsigned char* text = sqlite3_column_text(st.stmt, c);
      if (text != nullptr) WriteCsvField(out, reinterpret_cast<const char*>(text));
    }
    out << '\n';
    ++rows;
  }
  if (rc != SQLITE_DONE) throw std::runtime_error("telemetry log '" + db_path + "': export: " + SqliteError(db));
  return rows;
}

}  // namespace snake::daemon
