#include "telemetry_sensor_log.h"

#include <sqlite3.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <utility>

namespace snake::estimators::tools {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

class Db {
 public:
  explicit Db(const std::string& path) : path_(path) {
    if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
      const std::string why = db_ != nullptr ? sqlite3_errmsg(db_) : "out of memory";
      sqlite3_close(db_);  // the handle exists even when opening failed
      db_ = nullptr;
      throw std::runtime_error("telemetry log '" + path_ + "': cannot open it (" + why + ")");
    }
    sqlite3_busy_timeout(db_, 2000);  // snaked may be writing it
  }
  ~Db() { sqlite3_close(db_); }
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;

  sqlite3_stmt* Prepare(const char* sql) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db_, sql, -1, &st, nullptr) != SQLITE_OK) Fail(std::string("cannot read: ") + sql);
    return st;
  }
  [[noreturn]] void Fail(const std::string& what) {
    throw std::runtime_error("telemetry log '" + path_ + "': " + what + " (" + sqlite3_errmsg(db_) + ")");
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  sqlite3* db_ = nullptr;
};

struct Statement {
  sqlite3_stmt* st = nullptr;
  ~Statement() { sqlite3_finalize(st); }
};

double Column(sqlite3_stmt* st, int i) {
  return sqlite3_column_type(st, i) == SQLITE_NULL ? kNaN : sqlite3_column_double(st, i);
}

}  // namespace

bool IsSqliteFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char header[16] = {};
  if (!in.read(header, sizeof header)) return false;
  return std::memcmp(header, "SQLite format 3", 16) == 0;  // 15 characters and the NUL
}

std::vector<SensorStep> ReadTelemetrySensorLog(const std::string& path) {
  Db db(path);
  {
    Statement v{db.Prepare("SELECT value FROM meta WHERE key = 'schema_version'")};
    const int rc = sqlite3_step(v.st);
    if (rc != SQLITE_ROW && rc != SQLITE_DONE) db.Fail("reading its schema_version failed");
    const bool row = rc == SQLITE_ROW;
    const std::string version = row ? reinterpret_cast<const char*>(sqlite3_column_text(v.st, 0)) : "";
    if (version != "2") {
      throw std::runtime_error("telemetry log '" + path + "': schema_version " +
                               (version.empty() ? std::string("missing") : version) +
                               "; snake-estimate reads version 2 (version 1 has no IMU columns)");
    }
  }
  Statement fb{db.Prepare(
      "SELECT id, time_s, module, position_rad, accel_x_m_s2, accel_y_m_s2, accel_z_m_s2, gyro_x_rad_s, "
      "gyro_y_rad_s, gyro_z_rad_s FROM feedback ORDER BY time_s, module, id")};
  Statement cmd{db.Prepare("SELECT time_s, module, position_rad FROM commands ORDER BY time_s, module, id")};
  auto next_command = [&]() {
    const int c = sqlite3_step(cmd.st);
    if (c != SQLITE_ROW && c != SQLITE_DONE) db.Fail("reading the commands table failed");
    return c == SQLITE_ROW;
  };
  bool have_cmd = next_command();

  std::vector<SensorStep> steps;
  SensorStep step;
  bool open = false;
  auto close = [&]() {
    if (open) steps.push_back(step);
    open = false;
  };
  int rc;
  while ((rc = sqlite3_step(fb.st)) == SQLITE_ROW) {
    const long long id = sqlite3_column_int64(fb.st, 0);
    const double t = sqlite3_column_double(fb.st, 1);
    const long long module = sqlite3_column_int64(fb.st, 2);
    if (module < 0 || module >= kSensorLogMaxModules) {
      throw std::runtime_error("telemetry log '" + path + "': feedback row " + std::to_string(id) + ": module " +
                               std::to_string(module) + " is outside 0.." + std::to_string(kSensorLogMaxModules - 1));
    }
    if (!open || t != step.t_s) {
      close();
      step = SensorStep{};  // NaN everywhere: a module without a row has nothing
      step.t_s = t;
      open = true;
    }
    const size_t u = static_cast<size_t>(module);
    const uint64_t bit = uint64_t{1} << module;
    if ((step.has_row & bit) != 0) {
      throw std::runtime_error("telemetry log '" + path + "': feedback row " + std::to_string(id) + ": module " +
                               std::to_string(module) + " twice at time_s " + std::to_string(t));
    }
    step.has_row |= bit;
    step.module_count = std::max(step.module_count, static_cast<int>(module) + 1);
    step.joint_rad[u] = Column(fb.st, 3);
    if (std::isfinite(step.joint_rad[u])) step.has_joint |= bit;
    int accel = 0, gyro = 0;  // axes present
    for (int k = 0; k < 3; ++k) {
      step.accel_m_s2[u][static_cast<size_t>(k)] = Column(fb.st, 4 + k);
      step.gyro_rad_s[u][static_cast<size_t>(k)] = Column(fb.st, 7 + k);
      accel += std::isfinite(step.accel_m_s2[u][static_cast<size_t>(k)]) ? 1 : 0;
      gyro += std::isfinite(step.gyro_rad_s[u][static_cast<size_t>(k)]) ? 1 : 0;
    }
    // As the CSV parser: an IMU group is all three axes or none.
    for (const auto& [name, n] : {std::pair<const char*, int>{"accel", accel}, {"gyro", gyro}}) {
      if (n != 0 && n != 3) {
        throw std::runtime_error("telemetry log '" + path + "': feedback row " + std::to_string(id) + ": " + name +
                                 " has " + std::to_string(n) + " of its 3 axes (all three or none)");
      }
    }
    if (accel == 3) step.has_accel |= bit;
    if (gyro == 3) step.has_gyro |= bit;
    // The command of the same time and module (both queries are in (time_s, module) order).
    while (have_cmd) {
      const double ct = sqlite3_column_double(cmd.st, 0);
      const long long cm = sqlite3_column_int64(cmd.st, 1);
      if (ct > t || (ct == t && cm > module)) break;
      if (ct == t && cm == module) {
        step.joint_command_rad[u] = Column(cmd.st, 2);
        if (std::isfinite(step.joint_command_rad[u])) step.has_command |= bit;
      }
      have_cmd = next_command();
    }
  }
  if (rc != SQLITE_DONE) db.Fail("reading the feedback table failed");
  close();
  return steps;
}

}  // namespace snake::estimators::tools
