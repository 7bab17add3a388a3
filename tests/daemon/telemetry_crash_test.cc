#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <new>
#include <string>
#include <thread>

#include "snake/daemon/telemetry_log.h"

// kill -9 of a process that is logging: the database must pass PRAGMA integrity_check and hold
// exactly a prefix of what was pushed, losing at most what was not yet committed.
//
// How the prefix is determined: the child pushes feedback sample i (i = 0, 1, 2, ...) with
// time_s = i, retrying a refused push, so nothing is dropped and the rows are inserted in push
// order with ids 1, 2, 3, ...; a row is then part of the prefix exactly when time_s == id - 1,
// and the rows present are a prefix when all of them are and their count is MAX(id). Through a
// MAP_SHARED page the child publishes `pushed` (samples handed to Push, stored just before) and `committed` (the
// log's rows_written, which the writer raises only after COMMIT returned). So at the kill:
// committed <= rows present <= pushed, and pushed - present is at most what the rings and the
// open batch held (feedback_queue_capacity + batch_max_rows, + 1 for the sample being pushed).
namespace snake::daemon {
namespace {

struct Shared {
  std::atomic<std::uint64_t> pushed{0};
  std::atomic<std::uint64_t> committed{0};
};

constexpr std::size_t kQueue = 1024;
constexpr std::size_t kBatch = 256;

[[noreturn]] void Child(const std::string& path, Shared* shared) {
  try {
    TelemetryLogOptions o;
    o.path = path;
    o.feedback_queue_capacity = kQueue;
    o.batch_max_rows = kBatch;
    o.batch_period_s = 0.002;
    TelemetryLog log(o);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    for (std::uint64_t i = 0; std::chrono::steady_clock::now() < deadline; ++i) {
      FeedbackSample f;
      f.time_s = static_cast<double>(i);
      f.module = static_cast<std::int32_t>(i % 32);
      f.position_rad = 0.001 * static_cast<double>(i % 1000);
      // Published before the push, so that it bounds the rows from above even when the kill
      // falls between the push and this store.
      shared->pushed.store(i + 1, std::memory_order_release);
      while (!log.Push(f)) std::this_thread::yield();
      if (i % 64 == 0) shared->committed.store(log.stats().feedback.rows_written, std::memory_order_release);
      if (i % 1000 == 999) log.LogEvent(f.time_s, EventKind::kStateChange, kNoModule, "tick");
    }
  } catch (...) {
    _exit(2);
  }
  _exit(3);  // never killed: the parent failed to
}

std::string Query(sqlite3* db, const char* sql) {
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(db, sql, -1, &st, nullptr) != SQLITE_OK) return std::string("error: ") + sqlite3_errmsg(db);
  std::string out;
  if (sqlite3_step(st) == SQLITE_ROW) {
    const unsigned char* t = sqlite3_column_text(st, 0);
    out = t != nullptr ? reinterpret_cast<const char*>(t) : "NULL";
  }
  sqlite3_finalize(st);
  return out;
}

TEST(TelemetryCrashTest, SigkillLeavesAnIntactPrefix) {
  const std::string path = ::testing::TempDir() + "tlog_crash_" + std::to_string(::getpid()) + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  void* page = mmap(nullptr, sizeof(Shared), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  ASSERT_NE(page, MAP_FAILED);
  auto* shared = new (page) Shared;
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) Child(path, shared);

  // Let it commit a few thousand rows, then kill it in the middle of whatever it is doing.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(8);
  while (shared->committed.load(std::memory_order_acquire) < 5000 && std::chrono::steady_clock::now() < give_up)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  std::this_thread::sleep_for(std::chrono::milliseconds(23));
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  EXPECT_EQ(WTERMSIG(status), SIGKILL);
  const std::uint64_t pushed = shared->pushed.load();
  const std::uint64_t committed = shared->committed.load();
  munmap(page, sizeof(Shared));
  ASSERT_GE(committed, 5000u) << "the child did not get going within 8 s";

  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);  // read-write: lets sqlite recover the WAL
  EXPECT_EQ(Query(db, "PRAGMA integrity_check"), "ok");
  const std::uint64_t present = std::stoull(Query(db, "SELECT COUNT(*) FROM feedback"));
  EXPECT_EQ(Query(db, "SELECT COALESCE(MAX(id), 0) FROM feedback"), std::to_string(present));
  EXPECT_EQ(Query(db, "SELECT COUNT(*) FROM feedback WHERE time_s != id - 1"), "0");
  EXPECT_GE(present, committed);
  EXPECT_LE(present, pushed);
  EXPECT_LE(pushed - present, kQueue + kBatch + 1);
  EXPECT_EQ(Query(db, "SELECT value FROM meta WHERE key = 'schema_version'"), std::to_string(kTelemetrySchemaVersion));
  sqlite3_close(db);

  // The log opens the survivor and appends after the prefix.
  {
    TelemetryLogOptions o;
    o.path = path;
    TelemetryLog log(o);
    FeedbackSample f;
    f.time_s = static_cast<double>(present);
    ASSERT_TRUE(log.Push(f));
  }
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  EXPECT_EQ(Query(db, "SELECT COUNT(*) FROM feedback WHERE time_s != id - 1"), "0");
  EXPECT_EQ(Query(db, "SELECT COUNT(*) FROM feedback"), std::to_string(present + 1));
  sqlite3_close(db);
  std::printf("pushed %llu, committed (seen) %llu, present %llu\n", static_cast<unsigned long long>(pushed),
              static_cast<unsigned long long>(committed), static_cast<unsigned long long>(present));
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
}

}  // namespace
}  // namespace snake::daemon
