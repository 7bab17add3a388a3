#include "snake/daemon/telemetry_log.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "snake/testing/limit_malloc.h"

namespace snake::daemon {
namespace {

// A fresh database path per test (and its -wal/-shm files removed before and after).
class TempDb {
 public:
  TempDb() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = ::testing::TempDir() + "tlog_" + info->name() + "_" + std::to_string(::getpid()) + ".db";
    Remove();
  }
  ~TempDb() { Remove(); }
  const std::string& path() const { return path_; }

 private:
  void Remove() {
    for (const char* suffix : {"", "-wal", "-shm", ".can"}) std::remove((path_ + suffix).c_str());
  }
  std::string path_;
};

// A read-only connection for checking what the log wrote.
class Db {
 public:
  explicit Db(const std::string& path) {
    if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK)
      throw std::runtime_error(sqlite3_errmsg(db_));
  }
  ~Db() { sqlite3_close(db_); }
  // All rows of `sql` as text, fields joined by '|', rows by '\n'.
  std::string Query(const std::string& sql) const {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &st, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql + ": " + sqlite3_errmsg(db_));
    std::string out;
    while (sqlite3_step(st) == SQLITE_ROW) {
      if (!out.empty()) out += '\n';
      for (int c = 0; c < sqlite3_column_count(st); ++c) {
        if (c > 0) out += '|';
        const unsigned char* t = sqlite3_column_text(st, c);
        out += t != nullptr ? reinterpret_cast<const char*>(t) : "NULL";
      }
    }
    sqlite3_finalize(st);
    return out;
  }
  long long Count(const std::string& table) const { return std::stoll(Query("SELECT COUNT(*) FROM " + table)); }

 private:
  sqlite3* db_{};
};

// Runs `sql` on the file at `path` with a connection of its own (to make a file by hand).
void ExecSql(const std::string& path, const char* sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  EXPECT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(db);
  sqlite3_close(db);
}

// A version 1 log's meta and feedback tables (before the IMU columns), and `extra` after
// fault_mask, then `rows`.
std::string Version1Sql(const std::string& extra_columns, const std::string& rows) {
  return "CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);"
         "INSERT INTO meta VALUES('schema_version', '1');"
         "CREATE TABLE feedback(id INTEGER PRIMARY KEY, time_s REAL NOT NULL, module INTEGER NOT NULL, "
         "position_rad REAL, velocity_rad_s REAL, torque_Nm REAL, current_A REAL, temperature_degC REAL, "
         "fault_mask INTEGER" +
         extra_columns + ");" + rows;
}

TelemetryLogOptions Options(const TempDb& db) {
  TelemetryLogOptions o;
  o.path = db.path();
  return o;
}

FeedbackSample Feedback(double time_s, std::int32_t module) {
  FeedbackSample f;
  f.time_s = time_s;
  f.module = module;
  f.position_rad = 0.5;
  f.velocity_rad_s = -1.25;
  f.torque_Nm = 2.0;
  f.current_A = 0.75;
  f.temperature_degC = 31.5;
  f.fault_mask = 4;
  return f;
}

TEST(TelemetryLogTest, CreatesSchemaIndexesAndWal) {
  TempDb tmp;
  { TelemetryLog dut(Options(tmp)); }
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT value FROM meta WHERE key = 'schema_version'"), std::to_string(kTelemetrySchemaVersion));
  EXPECT_EQ(db.Query("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name"),
            "commands\nestimates\nevents\nfeedback\ngait_parameters\nloop_stats\nmanifest\nmeta");
  EXPECT_EQ(db.Query("SELECT name FROM sqlite_master WHERE type = 'index' AND name NOT LIKE 'sqlite_%' ORDER BY name"),
            "commands_module_time\ncommands_time\nestimates_time\nevents_kind_time\nevents_module_time\n"
            "events_time\nfeedback_module_time\nfeedback_time\ngait_parameters_time\nloop_stats_time\n"
            "manifest_time\nmanifest_version_module");
  // The module+time index is on (module, time_s), in that order.
  EXPECT_EQ(db.Query("SELECT name FROM pragma_index_info('feedback_module_time') ORDER BY seqno"), "module\ntime_s");
  EXPECT_EQ(db.Query("PRAGMA journal_mode"), "wal");  // persistent in the file
}

TEST(TelemetryLogTest, ReopensAnExistingLogAndAppends) {
  TempDb tmp;
  {
    TelemetryLog dut(Options(tmp));
    ASSERT_TRUE(dut.Push(Feedback(1.0, 3)));
  }
  {
    TelemetryLog dut(Options(tmp));
    ASSERT_TRUE(dut.Push(Feedback(2.0, 3)));
  }
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT time_s FROM feedback ORDER BY id"), "1.0\n2.0");
}

TEST(TelemetryLogTest, RowsLandWithTheirValues) {
  TempDb tmp;
  {
    TelemetryLog dut(Options(tmp));
    FeedbackSample f = Feedback(0.001, 7);
    f.accel_m_s2 = {-9.75, 0.25, 0.5};
    f.gyro_rad_s = {0.125, -0.0625, kNoValue};  // an axis it did not report
    ASSERT_TRUE(dut.Push(f));
    CommandSample c;
    c.time_s = 0.002;
    c.module = 8;
    c.mode = 2;
    c.position_rad = -0.4;
    c.velocity_rad_s = 0.25;
    c.torque_Nm = 1.5;
    ASSERT_TRUE(dut.Push(c));
    EstimateSample e;
    e.time_s = 0.003;
    e.quaternion_wxyz = {0.5, 0.5, -0.5, 0.5};
    e.roll_rad = 0.125;
    e.pitch_rad = -0.25;
    e.yaw_rad = 3.0;
    e.healthy = true;
    e.outliers = 2;
    ASSERT_TRUE(dut.Push(e));
    GaitParameterSample g;
    g.time_s = 0.004;
    SetGaitName(&g, "sidewinding");
    g.num_parameters = 3;
    g.parameters = {0.6, 0.3, 2.0, 99.0, 99.0, 99.0, 99.0, 99.0};
    ASSERT_TRUE(dut.Push(g));
    LoopStatsSample l;
    l.time_s = 1.0;
    l.period_p50_s = 0.001;
    l.period_p99_s = 0.00125;
    l.period_max_s = 0.0025;
    l.cycles = 1000;
    l.overruns = 3;
    ASSERT_TRUE(dut.Push(l));
    ASSERT_TRUE(dut.RtPushEvent(MakeRtEvent(0.005, EventKind::kFault, 7, "module 7: over-temperature")));
    dut.LogEvent(0.006, EventKind::kCliCommand, kNoModule, "set gait sidewinding");
    dut.LogEvent(0.007, EventKind::kMissionLine, kNoModule, "line 3: roll 2 cycles");
    dut.LogEvent(0.008, EventKind::kStateChange, kNoModule, "armed -> running");
    dut.Flush();
    const TelemetryStats s = dut.stats();
    EXPECT_EQ(s.feedback.rows_written, 1u);
    EXPECT_EQ(s.commands.rows_written, 1u);
    EXPECT_EQ(s.estimates.rows_written, 1u);
    EXPECT_EQ(s.gait_parameters.rows_written, 1u);
    EXPECT_EQ(s.loop_stats.rows_written, 1u);
    EXPECT_EQ(s.events.rows_written, 4u);
    EXPECT_GE(s.batches, 1u);
    EXPECT_EQ(s.write_errors, 0u) << s.last_error;
  }
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT time_s, module, position_rad, velocity_rad_s, torque_Nm, current_A, temperature_degC, "
                     "fault_mask FROM feedback"),
            "0.001|7|0.5|-1.25|2.0|0.75|31.5|4");
  EXPECT_EQ(db.Query("SELECT accel_x_m_s2, accel_y_m_s2, accel_z_m_s2, gyro_x_rad_s, gyro_y_rad_s, gyro_z_rad_s "
                     "FROM feedback"),
            "-9.75|0.25|0.5|0.125|-0.0625|NULL");
  EXPECT_EQ(db.Query("SELECT time_s, module, mode, position_rad, velocity_rad_s, torque_Nm FROM commands"),
            "0.002|8|2|-0.4|0.25|1.5");
  EXPECT_EQ(db.Query("SELECT time_s, qw, qx, qy, qz, roll_rad, pitch_rad, yaw_rad, healthy, outliers FROM estimates"),
            "0.003|0.5|0.5|-0.5|0.5|0.125|-0.25|3.0|1|2");
  EXPECT_EQ(db.Query("SELECT time_s, gait, num_parameters, p0, p1, p2, p3, p7 FROM gait_parameters"),
            "0.004|sidewinding|3|0.6|0.3|2.0|NULL|NULL");
  EXPECT_EQ(db.Query("SELECT time_s, period_p50_s, period_p99_s, period_max_s, cycles, overruns FROM loop_stats"),
            "1.0|0.001|0.00125|0.0025|1000|3");
  // Non-real-time events are written before the control thread's in a batch; order by time.
  EXPECT_EQ(db.Query("SELECT time_s, kind, module, text FROM events ORDER BY time_s"),
            "0.005|fault|7|module 7: over-temperature\n"
            "0.006|cli_command|NULL|set gait sidewinding\n"
            "0.007|mission_line|NULL|line 3: roll 2 cycles\n"
            "0.008|state_change|NULL|armed -> running");
}

TEST(TelemetryLogTest, LongTextsAreTruncatedInTheFixedStructs) {
  const std::string long_text(300, 'x');
  const RtEvent e = MakeRtEvent(1.0, EventKind::kFault, 1, long_text);
  EXPECT_EQ(std::string(e.text.data()), std::string(kRtEventTextSize - 1, 'x'));
  GaitParameterSample g;
  SetGaitName(&g, "a_gait_name_longer_than_the_array");
  EXPECT_EQ(std::string(g.gait.data()), std::string("a_gait_name_longer_than_the_array").substr(0, kGaitNameSize - 1));
}

TEST(TelemetryLogTest, BatchesRowsIntoTransactions) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.batch_max_rows = 10;
  o.batch_period_s = 30.0;  // only the flush wakes the writer during this test
  TelemetryLog dut(o);
  for (int i = 0; i < 95; ++i) ASSERT_TRUE(dut.Push(Feedback(i * 0.001, i % 32)));
  dut.Flush();
  const TelemetryStats s = dut.stats();
  EXPECT_EQ(s.feedback.rows_written, 95u);
  EXPECT_EQ(s.batches, 10u);  // 9 full batches of 10 and one of 5
  EXPECT_GT(s.last_batch_latency_s, 0.0);
  EXPECT_GE(s.max_batch_latency_s, s.last_batch_latency_s);
  EXPECT_GE(s.feedback.queue_high_water, 95u);
  Db db(tmp.path());
  EXPECT_EQ(db.Count("feedback"), 95);
}

TEST(TelemetryLogTest, CloseWritesEverythingAndIsIdempotent) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.batch_period_s = 30.0;  // only Close() makes the writer write
  o.batch_max_rows = 100;
  TelemetryLog dut(o);
  for (int i = 0; i < 1000; ++i) ASSERT_TRUE(dut.Push(Feedback(i, i % 32)));
  dut.LogEvent(1.0, EventKind::kStateChange, kNoModule, "stopping");
  dut.Close();
  EXPECT_EQ(dut.stats().feedback.rows_written, 1000u);
  EXPECT_EQ(dut.stats().events.rows_written, 1u);
  dut.Close();
  dut.Flush();                                                   // returns at once: the writer is gone
  EXPECT_THROW(dut.WriteManifest(2.0, {}), std::runtime_error);  // the database is closed
  Db db(tmp.path());
  EXPECT_EQ(db.Count("feedback"), 1000);
  EXPECT_EQ(db.Count("events"), 1);
}

// The writer is slowed and the rings are small: samples are dropped and counted exactly, while
// every event of both paths is written.
TEST(TelemetryLogTest, DropsAreCountedExactlyAndEventsAreNeverDropped) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.feedback_queue_capacity = 16;
  o.command_queue_capacity = 16;
  o.rt_event_queue_capacity = 4096;
  o.batch_max_rows = 8;
  o.batch_period_s = 0.001;
  o.test_writer_delay_s = 0.002;
  TelemetryLog dut(o);
  std::uint64_t fb_accepted = 0, fb_refused = 0, cmd_accepted = 0, cmd_refused = 0;
  constexpr int kSamples = 3000;
  constexpr int kRtEvents = 1000;
  constexpr int kEvents = 200;
  for (int i = 0; i < kSamples; ++i) {
    (dut.Push(Feedback(i * 0.001, i % 32)) ? fb_accepted : fb_refused)++;
    CommandSample c;
    c.time_s = i * 0.001;
    (dut.Push(c) ? cmd_accepted : cmd_refused)++;
    if (i % 3 == 0 && i / 3 < kRtEvents) {
      ASSERT_TRUE(
          dut.RtPushEvent(MakeRtEvent(i * 0.001, EventKind::kStateChange, kNoModule, "rt " + std::to_string(i))));
    }
    if (i % 15 == 0 && i / 15 < kEvents) dut.LogEvent(i * 0.001, EventKind::kCliCommand, kNoModule, "cli");
  }
  dut.Flush();
  const TelemetryStats s = dut.stats();
  EXPECT_GT(fb_refused, 0u) << "the slowed writer should have made the ring overflow";
  EXPECT_EQ(s.feedback.rows_written, fb_accepted);
  EXPECT_EQ(s.feedback.dropped, fb_refused);
  EXPECT_EQ(s.feedback.rows_written + s.feedback.dropped, static_cast<std::uint64_t>(kSamples));
  EXPECT_EQ(s.commands.rows_written + s.commands.dropped, static_cast<std::uint64_t>(kSamples));
  EXPECT_EQ(s.commands.dropped, cmd_refused);
  EXPECT_EQ(s.events.rows_written, static_cast<std::uint64_t>(kRtEvents + kEvents));
  EXPECT_EQ(s.events.dropped, 0u);
  EXPECT_FALSE(s.events_overflowed);
  EXPECT_LE(s.feedback.queue_high_water, 16u);
  Db db(tmp.path());
  EXPECT_EQ(db.Count("feedback"), static_cast<long long>(fb_accepted));
  EXPECT_EQ(db.Count("commands"), static_cast<long long>(cmd_accepted));
  EXPECT_EQ(db.Count("events"), kRtEvents + kEvents);
  EXPECT_EQ(db.Query("SELECT COUNT(DISTINCT text) FROM events WHERE kind = 'state_change'"), std::to_string(kRtEvents));
}

// sqlite falls behind for real: another connection holds the write lock. The control thread's
// pushes still return at once, the ring fills and the rest are dropped and counted, the events
// wait, and everything accepted is written once the lock is released.
TEST(TelemetryLogTest, PushesNeverWaitWhileAnotherConnectionLocksTheDatabase) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.feedback_queue_capacity = 1024;
  o.batch_period_s = 0.005;
  TelemetryLog dut(o);
  sqlite3* blocker = nullptr;
  ASSERT_EQ(sqlite3_open(tmp.path().c_str(), &blocker), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(blocker, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  constexpr int kSamples = 5000;
  std::uint64_t accepted = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < kSamples; ++i) {
    if (dut.Push(Feedback(i * 0.001, i % 32))) ++accepted;
    if (i % 100 == 0) {
      ASSERT_TRUE(dut.RtPushEvent(MakeRtEvent(i * 0.001, EventKind::kStateChange, kNoModule, "rt")));
    }
  }
  const double push_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  dut.LogEvent(1.0, EventKind::kCliCommand, kNoModule, "while locked");
  // Give the writer time to find the lock taken: nothing can be written meanwhile.
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(dut.stats().feedback.rows_written, 0u);
  EXPECT_EQ(dut.stats().events.rows_written, 0u);
  ASSERT_EQ(sqlite3_exec(blocker, "COMMIT", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(blocker);
  dut.Flush();
  const TelemetryStats s = dut.stats();
  EXPECT_LT(push_s, 1.0) << "5000 pushes must not wait for sqlite";  // about a millisecond in fact
  EXPECT_EQ(accepted, 1024u);  // the writer took nothing out of the ring while locked out
  EXPECT_EQ(s.feedback.rows_written, accepted);
  EXPECT_EQ(s.feedback.dropped, kSamples - accepted);
  EXPECT_EQ(s.events.rows_written, 51u);
  Db db(tmp.path());
  EXPECT_EQ(db.Count("feedback"), 1024);
  EXPECT_EQ(db.Count("events"), 51);
}

// A control-thread event ring that is too small: a refused push is reported to the caller, the
// overflow is latched and counted and noted in the log; nothing accepted is lost.
TEST(TelemetryLogTest, RtEventRingOverflowIsReportedNeverSilent) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.rt_event_queue_capacity = 4;
  o.batch_period_s = 30.0;  // nothing drains the ring until the flush
  TelemetryLog dut(o);
  int accepted = 0;
  int refused = 0;
  for (int i = 0; i < 10; ++i)
    (dut.RtPushEvent(MakeRtEvent(i, EventKind::kFault, i, "fault " + std::to_string(i))) ? accepted : refused)++;
  EXPECT_EQ(accepted, 4);
  EXPECT_EQ(refused, 6);
  TelemetryStats s = dut.stats();
  EXPECT_TRUE(s.events_overflowed);
  EXPECT_EQ(s.event_ring_full, 6u);
  dut.Flush();
  // The caller kept the refused ones and pushes them again: now they fit.
  for (int i = 4; i < 8; ++i)
    ASSERT_TRUE(dut.RtPushEvent(MakeRtEvent(i, EventKind::kFault, i, "fault " + std::to_string(i))));
  dut.Flush();
  s = dut.stats();
  EXPECT_TRUE(s.events_overflowed);  // latched
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT text FROM events WHERE kind = 'fault' ORDER BY id"),
            "fault 0\nfault 1\nfault 2\nfault 3\nfault 4\nfault 5\nfault 6\nfault 7");
  EXPECT_EQ(db.Query("SELECT text FROM events WHERE kind = 'telemetry'"),
            "control-thread event ring full: 6 push(es) refused (events_overflowed latched)");
}

TEST(TelemetryLogTest, RetentionDeletesOldRowsInSmallSteps) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.retention.max_age_s = 10.0;
  o.retention.step_rows = 7;
  o.retention.check_period_s = 0.0;
  TelemetryLog dut(o);
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(dut.Push(Feedback(i, 1)));
  for (int i = 0; i < 5; ++i) dut.LogEvent(i, EventKind::kStateChange, kNoModule, "kept");
  dut.Flush();
  Db db(tmp.path());
  // Newest 99 s: rows older than 89 s go, 89..99 stay.
  EXPECT_EQ(db.Query("SELECT MIN(time_s), MAX(time_s), COUNT(*) FROM feedback"), "89.0|99.0|11");
  EXPECT_EQ(dut.stats().retention_deleted, 89u);
  EXPECT_GE(dut.stats().retention_steps, 13u);  // 89 rows, at most 7 per step
  EXPECT_EQ(db.Count("events"), 5);             // events are not subject to retention
}

TEST(TelemetryLogTest, RetentionKeepsTheNewestMaxRows) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.retention.max_rows = 20;
  o.retention.step_rows = 6;
  o.retention.check_period_s = 0.0;
  TelemetryLog dut(o);
  for (int i = 0; i < 100; ++i) {
    CommandSample c;
    c.time_s = i;
    ASSERT_TRUE(dut.Push(c));
    LoopStatsSample l;
    l.time_s = i;
    if (i < 15) {
      ASSERT_TRUE(dut.Push(l));
    }
  }
  dut.Flush();
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT MIN(time_s), MAX(time_s), COUNT(*) FROM commands"), "80.0|99.0|20");
  EXPECT_EQ(db.Count("loop_stats"), 15);  // under the limit: untouched
  EXPECT_EQ(dut.stats().retention_deleted, 80u);
  EXPECT_GE(dut.stats().retention_steps, 14u);  // 80 rows, at most 6 per step
}

// SIGHUP's retention: new limits apply from the writer's next retention step.
TEST(TelemetryLogTest, RetentionCanBeChangedWhileRunning) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.retention.check_period_s = 0.0;
  TelemetryLog dut(o);
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(dut.Push(Feedback(i, 1)));
  dut.Flush();
  {
    Db db(tmp.path());
    EXPECT_EQ(db.Count("feedback"), 100);  // no limit yet
  }
  dut.SetRetention(0.0, 30);
  for (int i = 100; i < 110; ++i) ASSERT_TRUE(dut.Push(Feedback(i, 1)));
  dut.Flush();
  {
    Db db(tmp.path());
    EXPECT_EQ(db.Query("SELECT MIN(time_s), MAX(time_s), COUNT(*) FROM feedback"), "80.0|109.0|30");
  }
  dut.SetRetention(5.0, 0);
  dut.Flush();
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT MIN(time_s), MAX(time_s), COUNT(*) FROM feedback"), "104.0|109.0|6");
  EXPECT_THROW(dut.SetRetention(-1.0, 0), std::invalid_argument);
}

TEST(TelemetryLogTest, WritesTheManifestAsVersions) {
  TempDb tmp;
  {
    TelemetryLog dut(Options(tmp));
    dut.WriteManifest(
        1.0, {{1, "SEA-0001", "fw 2.1", "udp:127.0.0.10:5005"}, {2, "SEA-0002", "fw 2.1", "udp:127.0.0.11:5005"}});
    dut.WriteManifest(5.0, {{1, "SEA-0002", "fw 2.2", "can0:node 5"}});
  }
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT version, time_s, module, serial, firmware, address FROM manifest ORDER BY id"),
            "1|1.0|1|SEA-0001|fw 2.1|udp:127.0.0.10:5005\n"
            "1|1.0|2|SEA-0002|fw 2.1|udp:127.0.0.11:5005\n"
            "2|5.0|1|SEA-0002|fw 2.2|can0:node 5");
}

TEST(TelemetryLogTest, ExportsCsvWithAHeaderRow) {
  TempDb tmp;
  {
    TelemetryLog dut(Options(tmp));
    ASSERT_TRUE(dut.Push(Feedback(0.5, 1)));
    FeedbackSample f = Feedback(1.5, 2);
    f.position_rad = -0.125;
    f.fault_mask = 0;
    ASSERT_TRUE(dut.Push(f));
    ASSERT_TRUE(dut.Push(Feedback(2.5, 3)));
    dut.LogEvent(1.0, EventKind::kCliCommand, kNoModule, "say \"hi, there\"");
    dut.LogEvent(2.0, EventKind::kFault, 4, "two\nlines");
  }
  std::ostringstream out;
  EXPECT_EQ(ExportCsv(tmp.path(), "feedback", std::nullopt, out), 3u);
  EXPECT_EQ(out.str(),
            "id,time_s,module,position_rad,velocity_rad_s,torque_Nm,current_A,temperature_degC,fault_mask,"
            "accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s\n"
            "1,0.5,1,0.5,-1.25,2.0,0.75,31.5,4,,,,,,\n"
            "2,1.5,2,-0.125,-1.25,2.0,0.75,31.5,0,,,,,,\n"
            "3,2.5,3,0.5,-1.25,2.0,0.75,31.5,4,,,,,,\n");
  out.str("");
  EXPECT_EQ(ExportCsv(tmp.path(), "feedback", TimeRange{1.0, 2.5}, out), 2u);
  EXPECT_EQ(out.str(),
            "id,time_s,module,position_rad,velocity_rad_s,torque_Nm,current_A,temperature_degC,fault_mask,"
            "accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s\n"
            "2,1.5,2,-0.125,-1.25,2.0,0.75,31.5,0,,,,,,\n"
            "3,2.5,3,0.5,-1.25,2.0,0.75,31.5,4,,,,,,\n");
  out.str("");
  EXPECT_EQ(ExportCsv(tmp.path(), "events", std::nullopt, out), 2u);
  EXPECT_EQ(out.str(),
            "id,time_s,kind,module,text\n"
            "1,1.0,cli_command,,\"say \"\"hi, there\"\"\"\n"
            "2,2.0,fault,4,\"two\nlines\"\n");
  out.str("");
  EXPECT_EQ(ExportCsv(tmp.path(), "loop_stats", std::nullopt, out), 0u);
  EXPECT_EQ(out.str(), "id,time_s,period_p50_s,period_p99_s,period_max_s,cycles,overruns\n");
}

TEST(TelemetryLogTest, ExportCsvNamesAnUnknownTableAndTheValidOnes) {
  TempDb tmp;
  { TelemetryLog dut(Options(tmp)); }
  std::ostringstream out;
  try {
    ExportCsv(tmp.path(), "feedbak", std::nullopt, out);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(),
                 "unknown telemetry table 'feedbak' (valid: feedback, commands, estimates, gait_parameters, events, "
                 "loop_stats, manifest)");
  }
  EXPECT_EQ(out.str(), "");
  try {
    ExportCsv(tmp.path() + ".missing", "feedback", std::nullopt, out);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(tmp.path() + ".missing"), std::string::npos) << e.what();
  }
}

TEST(TelemetryLogTest, BadPathsFailWithThePathAndSqlitesMessage) {
  TelemetryLogOptions o;
  o.path = "/nonexistent-dir/telemetry.db";
  try {
    TelemetryLog dut(o);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()),
              "telemetry log: cannot open '/nonexistent-dir/telemetry.db': unable to open database file");
  }
  TempDb tmp;
  {
    std::ofstream garbage(tmp.path());
    garbage << std::string(4096, 'x');
  }
  o.path = tmp.path();
  try {
    TelemetryLog dut(o);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "telemetry log: cannot open '" + tmp.path() + "': file is not a database");
  }
  o.path = "";
  EXPECT_THROW(TelemetryLog{o}, std::invalid_argument);
  o.path = tmp.path();
  o.batch_max_rows = 0;
  EXPECT_THROW(TelemetryLog{o}, std::invalid_argument);
}

TEST(TelemetryLogTest, RefusesAnotherSchemaVersion) {
  TempDb tmp;
  { TelemetryLog dut(Options(tmp)); }
  ASSERT_NO_FATAL_FAILURE(ExecSql(tmp.path(), "UPDATE meta SET value = '99' WHERE key = 'schema_version'"));
  try {
    TelemetryLog dut(Options(tmp));
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "telemetry log '" + tmp.path() + "': schema_version 99, this snaked writes " +
                                         std::to_string(kTelemetrySchemaVersion));
  }
}

// A version 1 file (before the IMU columns), written by hand with that version's feedback
// table: opening it adds the six columns, keeps its rows (their IMU fields NULL), says so, and
// new rows carry the IMU.
TEST(TelemetryLogTest, MigratesAVersion1LogKeepingItsRows) {
  TempDb tmp;
  ASSERT_NO_FATAL_FAILURE(ExecSql(tmp.path(), Version1Sql("", "INSERT INTO feedback(time_s, module, position_rad) VALUES(0.5, 3, 0.25);").c_str()));
  {
    TelemetryLog dut(Options(tmp));
    EXPECT_EQ(dut.migrated_from_version(), 1);
    FeedbackSample f = Feedback(1.5, 4);
    f.accel_m_s2 = {0.0, 0.0, 9.75};
    f.gyro_rad_s = {0.0, 0.5, 0.0};
    ASSERT_TRUE(dut.Push(f));
  }
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT value FROM meta WHERE key = 'schema_version'"), "2");
  EXPECT_EQ(db.Query("SELECT time_s, module, position_rad, accel_z_m_s2, gyro_y_rad_s FROM feedback ORDER BY id"),
            "0.5|3|0.25|NULL|NULL\n1.5|4|0.5|9.75|0.5");
  // Opened again it is version 2 already: no migration.
  TelemetryLog again(Options(tmp));
  EXPECT_EQ(again.migrated_from_version(), 0);
}

// A migration that fails half way (this version 1 file already has one of the new columns, so
// the first ALTER TABLE fails) is rolled back whole: the open fails naming the file and sqlite's
// reason, and the file is still version 1 without the other new columns.
TEST(TelemetryLogTest, AFailedMigrationLeavesTheFileAsItWas) {
  TempDb tmp;
  ASSERT_NO_FATAL_FAILURE(ExecSql(tmp.path(), Version1Sql(", accel_x_m_s2 REAL", "").c_str()));
  try {
    TelemetryLog dut(Options(tmp));
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(tmp.path()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("duplicate column name: accel_x_m_s2"), std::string::npos) << e.what();
  }
  Db db(tmp.path());
  EXPECT_EQ(db.Query("SELECT value FROM meta WHERE key = 'schema_version'"), "1");
  EXPECT_EQ(db.Query("SELECT COUNT(*) FROM pragma_table_info('feedback') WHERE name LIKE 'gyro_%'"), "0");
}

TEST(TelemetryLogTest, PushPathAllocatesNothing) {
  TempDb tmp;
  TelemetryLogOptions o = Options(tmp);
  o.candump_path = tmp.path() + ".can";
  TelemetryLog dut(o);
  const FeedbackSample f = Feedback(1.0, 1);
  const CommandSample c{};
  const EstimateSample e{};
  GaitParameterSample g;
  SetGaitName(&g, "rolling");
  const LoopStatsSample l{};
  CanLogFrame frame;
  frame.id = 0x123;
  frame.len = 2;
  long allocations = -1;
  {
    testing::LimitMalloc guard;
    for (int i = 0; i < 1000; ++i) {
      (void)dut.Push(f);
      (void)dut.Push(c);
      (void)dut.Push(e);
      (void)dut.Push(g);
      (void)dut.Push(l);
      (void)dut.Push(frame);
      (void)dut.RtPushEvent(MakeRtEvent(1.0, EventKind::kFault, 3, "module 3: watchdog"));
    }
    allocations = guard.allocations();
  }
  EXPECT_EQ(allocations, 0);
  dut.Flush();
  EXPECT_EQ(dut.stats().feedback.rows_written + dut.stats().feedback.dropped, 1000u);
}

TEST(TelemetryLogTest, WritesTheRawCanLogInCandumpFormat) {
  TempDb tmp;
  const std::string can_path = tmp.path() + ".can";
  {
    TelemetryLogOptions o = Options(tmp);
    o.candump_path = can_path;
    o.can_interfaces = {"vcan0"};
    TelemetryLog dut(o);
    CanLogFrame f;
    f.time_us = 1702900000123456;
    f.id = 0x123;
    f.len = 4;
    f.data = {0xDE, 0xAD, 0xBE, 0xEF};
    ASSERT_TRUE(dut.Push(f));
    f.time_us += 1000;
    f.id = 0x1ABCDEF0;
    f.extended = true;
    f.len = 1;
    ASSERT_TRUE(dut.Push(f));
    dut.Flush();
    EXPECT_EQ(dut.stats().can_frames.rows_written, 2u);
  }
  std::ifstream in(can_path);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(),
            "(1702900000.123456) vcan0 123#DEADBEEF\n"
            "(1702900000.124456) vcan0 1ABCDEF0#DE\n");
}

TEST(TelemetryLogTest, CanFramesWithoutACanLogAreDroppedAndCounted) {
  TempDb tmp;
  TelemetryLog dut(Options(tmp));
  EXPECT_FALSE(dut.Push(CanLogFrame{}));
  EXPECT_EQ(dut.stats().can_frames.dropped, 1u);
}

}  // namespace
}  // namespace snake::daemon
