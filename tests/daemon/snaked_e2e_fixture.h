#pragma once

#include <sqlite3.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "snake/daemon/cli_client.h"
#include "snake/testing/child_process.h"

// The fixture of snaked's end-to-end tests (tests/daemon/snaked_e2e_test.cc, and the vcan
// suite's tests/vcan/vcan_e2e_test.cc): a folder per test, the daemon's environment, the CLI
// (the protocol snakectl speaks) and read-only queries of the sqlite log.
namespace snake::daemon {

using snaked::v1::Reply;
using snaked::v1::Request;
using testing::Process;
using testing::ReadFile;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

class SnakedE2e : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("snaked_e2e_" + std::string(info->name()) + "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  fs::path Write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
    return dir_ / name;
  }
  std::string Socket() const { return (dir_ / "run" / "snaked.sock").string(); }
  std::string Db() const { return (dir_ / "state" / "log" / "telemetry.sqlite").string(); }
  std::vector<std::string> Env() const {
    return {"STATE_DIRECTORY=" + (dir_ / "state").string(), "RUNTIME_DIRECTORY=" + (dir_ / "run").string()};
  }
  // The socket's group "" (the test's own): the default "snaked" group does not exist here.
  static std::string CliSection() { return "cli { group: \"\" }\n" + SafetySection(); }
  // A module counts as lost after 50 missed cycles (100 ms) instead of the default 10: the
  // emulator and snaked share two cores with the rest of the test run, and a loaded machine
  // stalls a process for tens of milliseconds. Where a test sets safety itself, it says so.
  static std::string SafetySection(const std::string& more = "") {
    return "safety { module_loss_cycles: 50 " + more + "}\n";
  }

  // Waits for the daemon's socket and its arming (state not STARTING).
  Reply WaitReady(Process& snaked, std::chrono::seconds timeout = 30s) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    Reply last;
    while (std::chrono::steady_clock::now() < end) {
      if (fs::exists(Socket())) {
        try {
          last = Ask(StatusRequest());
          if (last.ok() && last.status().state() != snaked::v1::STATE_STARTING &&
              last.status().estimator().healthy()) {
            return last;
          }
        } catch (const std::exception&) {
        }
      }
      if (snaked.Wait(0s) != -1) break;
      std::this_thread::sleep_for(100ms);
    }
    ADD_FAILURE() << "snaked did not become ready: " << snaked.err();
    return last;
  }
  static Request StatusRequest() {
    Request r;
    r.mutable_status();
    return r;
  }
  Reply Ask(Request r, const std::string& client = "test") {
    cli::Connection c(Socket());
    return AskOn(c, std::move(r), client);
  }
  // On a connection of its own: the lease belongs to the connection that took it.
  static Reply AskOn(cli::Connection& c, Request r, const std::string& client) {
    r.set_id(1);
    r.set_client(client);
    c.Send(r);
    Reply reply;
    EXPECT_TRUE(c.Receive(&reply));
    return reply;
  }

  static std::string Query(const std::string& db, const std::string& sql) {
    sqlite3* h = nullptr;
    std::string out;
    if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
      sqlite3_close(h);
      return "cannot open " + db;
    }
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr) != SQLITE_OK) {
      out = std::string("bad sql: ") + sqlite3_errmsg(h);
    } else {
      while (sqlite3_step(st) == SQLITE_ROW) {
        for (int i = 0; i < sqlite3_column_count(st); ++i) {
          const unsigned char* t = sqlite3_column_text(st, i);
          out += (i ? "|" : "") + std::string(t ? reinterpret_cast<const char*>(t) : "");
        }
        out += "\n";
      }
    }
    sqlite3_finalize(st);
    sqlite3_close(h);
    return out;
  }
  static double QueryNumber(const std::string& db, const std::string& sql) {
    const std::string s = Query(db, sql);
    return s.empty() ? -1e300 : std::stod(s);
  }

  fs::path dir_;
};

}  // namespace snake::daemon
