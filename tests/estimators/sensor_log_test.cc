// The sensor log parser: golden logs, byte-by-byte feeding, missing values and every
// diagnostic with its line and column.
#include "snake/estimators/sensor_log.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "snake/vcan_sim/emulator.h"

namespace snake::estimators {
namespace {

const std::string kHeader = std::string(kSensorLogHeader) + "\n";

struct Parsed {
  std::vector<SensorStep> steps;
  std::vector<SensorLogDiagnostic> diagnostics;
  uint64_t bad_lines = 0;
};

Parsed Parse(const std::string& text, size_t chunk = 0, SensorLogParser::Options o = {}) {
  Parsed out;
  SensorLogParser p(o, [&](const SensorStep& s) { out.steps.push_back(s); });
  if (chunk == 0) {
    p.FeedText(text);
  } else {
    for (size_t i = 0; i < text.size(); i += chunk) p.FeedText(std::string_view(text).substr(i, chunk));
  }
  p.Finish();
  out.diagnostics = p.diagnostics();
  out.bad_lines = p.bad_lines();
  return out;
}

// The first diagnostic, formatted.
std::string FirstError(const std::string& text) {
  const Parsed p = Parse(text);
  return p.diagnostics.empty() ? "" : p.diagnostics.front().Format("log.csv");
}

const std::string kGolden = "# two steps of a three-module chain\n" + kHeader +
                            "0.005,0,0.10,-9.8,0.1,0.2,0.01,0.02,0.03,0.11\n"
                            "0.005,2,-0.25,NA,NA,NA,0.04,0.05,0.06,\n"
                            "0.005,1,NA,-9.7,0.3,0.4,,,,-0.2\n"
                            "\n"
                            "0.010,1,0.5,1,2,3,4,5,6,0.6\n";

TEST(SensorLogTest, GoldenLogGivesItsStepsAndMissingValues) {
  const Parsed p = Parse(kGolden);
  ASSERT_TRUE(p.diagnostics.empty()) << p.diagnostics.front().Format("golden");
  ASSERT_EQ(p.steps.size(), 2u);
  const SensorStep& a = p.steps[0];
  EXPECT_EQ(a.t_s, 0.005);
  EXPECT_EQ(a.module_count, 3);
  EXPECT_EQ(a.has_row, 0b111u);
  EXPECT_EQ(a.has_joint, 0b101u);
  EXPECT_EQ(a.has_accel, 0b011u);
  EXPECT_EQ(a.has_gyro, 0b101u);
  EXPECT_EQ(a.has_command, 0b011u);
  EXPECT_EQ(a.joint_rad[0], 0.10);
  EXPECT_EQ(a.joint_rad[2], -0.25);
  EXPECT_TRUE(std::isnan(a.joint_rad[1]));
  EXPECT_EQ(a.accel_m_s2[1][0], -9.7);
  EXPECT_EQ(a.accel_m_s2[1][2], 0.4);
  EXPECT_TRUE(std::isnan(a.accel_m_s2[2][1]));
  EXPECT_EQ(a.gyro_rad_s[2][2], 0.06);
  EXPECT_TRUE(std::isnan(a.gyro_rad_s[1][0]));
  EXPECT_EQ(a.joint_command_rad[1], -0.2);
  EXPECT_TRUE(std::isnan(a.joint_command_rad[2]));
  // Step 2 has only module 1: modules 0 (and 2) have no row, so everything is missing there.
  const SensorStep& b = p.steps[1];
  EXPECT_EQ(b.t_s, 0.010);
  EXPECT_EQ(b.module_count, 2);
  EXPECT_EQ(b.has_row, 0b010u);
  EXPECT_TRUE(std::isnan(b.joint_rad[0]));
  EXPECT_EQ(b.gyro_rad_s[1][1], 5.0);
}

TEST(SensorLogTest, ByteByByteAndCrLfGiveTheSameSteps) {
  const Parsed whole = Parse(kGolden);
  std::string crlf;
  for (char c : kGolden) {
    if (c == '\n') crlf += '\r';
    crlf += c;
  }
  for (const auto& [text, chunk] : {std::pair{kGolden, size_t{1}}, std::pair{kGolden, size_t{7}}, std::pair{crlf, size_t{1}}}) {
    const Parsed p = Parse(text, chunk);
    ASSERT_TRUE(p.diagnostics.empty()) << p.diagnostics.front().Format("chunked");
    ASSERT_EQ(p.steps.size(), whole.steps.size());
    for (size_t k = 0; k < p.steps.size(); ++k) {
      EXPECT_EQ(p.steps[k].t_s, whole.steps[k].t_s);
      EXPECT_EQ(p.steps[k].has_row, whole.steps[k].has_row);
      EXPECT_EQ(p.steps[k].has_accel, whole.steps[k].has_accel);
      EXPECT_EQ(p.steps[k].accel_m_s2[1][0], whole.steps[k].accel_m_s2[1][0]);
    }
  }
}

TEST(SensorLogTest, LastLineWithoutNewlineIsRead) {
  const Parsed p = Parse(kHeader + "1.0,0,0.5,NA,NA,NA,NA,NA,NA,NA");
  ASSERT_TRUE(p.diagnostics.empty());
  ASSERT_EQ(p.steps.size(), 1u);
  EXPECT_EQ(p.steps[0].joint_rad[0], 0.5);
  EXPECT_EQ(p.steps[0].has_accel, 0u);
}

TEST(SensorLogTest, EveryDiagnosticNamesLineColumnAndWhat) {
  EXPECT_EQ(FirstError(""), "log.csv:0:1: no header line (expected: " + std::string(kSensorLogHeader) + ")");
  EXPECT_EQ(FirstError("t,module\n1,2\n"),
            "log.csv:1:1: expected the header line '" + std::string(kSensorLogHeader) + "'; no row of this log is read");
  EXPECT_EQ(FirstError(kHeader + "0.1,0,1,2\n"),
            "log.csv:2:10: 4 fields, expected 10 (" + std::string(kSensorLogHeader) + ")");
  // The 11th field, "9", starts at column 23.
  EXPECT_EQ(FirstError(kHeader + "0.1,0,1,2,3,4,5,6,7,8,9\n"), "log.csv:2:23: more than 10 fields");
  EXPECT_EQ(FirstError(kHeader + "0.1,0,0.2,x1,0,0,0,0,0,0\n"),
            "log.csv:2:11: accel_x_m_s2: 'x1' is not a finite number or NA");
  EXPECT_EQ(FirstError(kHeader + "0.1,0,inf,0,0,0,0,0,0,0\n"),
            "log.csv:2:7: joint_rad: 'inf' is not a finite number or NA");
  EXPECT_EQ(FirstError(kHeader + "NA,0,0,0,0,0,0,0,0,0\n"), "log.csv:2:1: t_s is missing (every row needs its time)");
  EXPECT_EQ(FirstError(kHeader + "0.1,64,0,0,0,0,0,0,0,0\n"), "log.csv:2:5: module: '64' is not a module index 0..63");
  EXPECT_EQ(FirstError(kHeader + "0.1,1.5,0,0,0,0,0,0,0,0\n"), "log.csv:2:5: module: '1.5' is not a module index 0..63");
  EXPECT_EQ(FirstError(kHeader + "0.1,3,0,0,0,0,0,0,0,0\n0.1,3,0,0,0,0,0,0,0,0\n"),
            "log.csv:3:5: module 3 appears twice at t_s = 0.1");
  EXPECT_EQ(FirstError(kHeader + "0.2,0,0,0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0,0,0,0\n"),
            "log.csv:3:1: t_s = 0.1 goes back in time (the step before is at 0.200000 s)");
  // A step cannot come back after another one (rows of a step must be contiguous).
  EXPECT_EQ(FirstError(kHeader + "0.1,0,0,0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0,0,0,0\n0.1,1,0,0,0,0,0,0,0,0\n"),
            "log.csv:4:1: t_s = 0.1 goes back in time (the step before is at 0.200000 s)");
  EXPECT_EQ(FirstError(kHeader + "0.1,0,0,1,NA,1,0,0,0,0\n"), "log.csv:2:9: accel: give all three axes or none (NA), not 2");
  EXPECT_EQ(FirstError(kHeader + "0.1,0,0,1,1,1,0,,0,0\n"), "log.csv:2:15: gyro: give all three axes or none (NA), not 2");
  SensorLogParser::Options o;
  o.max_line_bytes = 64;
  const Parsed p = Parse(kHeader.substr(0, 0) + std::string(100, '1') + "\n", 0, o);
  ASSERT_FALSE(p.diagnostics.empty());
  EXPECT_EQ(p.diagnostics.front().Format("log.csv"), "log.csv:1:65: line longer than 64 bytes");
}

TEST(SensorLogTest, BadLinesAreSkippedCountedAndTheRestIsRead) {
  const Parsed p = Parse(kHeader + "0.1,0,0.5,0,0,0,0,0,0,0\n0.1,0,oops,0,0,0,0,0,0,0\n0.2,0,0.6,0,0,0,0,0,0,0\n");
  EXPECT_EQ(p.bad_lines, 1u);
  ASSERT_EQ(p.diagnostics.size(), 1u);
  EXPECT_EQ(p.diagnostics[0].line, 3);
  ASSERT_EQ(p.steps.size(), 2u);
  EXPECT_EQ(p.steps[0].joint_rad[0], 0.5);
  EXPECT_EQ(p.steps[1].joint_rad[0], 0.6);
  // A bad header: nothing is read, every line is counted, one diagnostic.
  const Parsed h = Parse("t_s,module\n0.1,0\n0.2,0\n");
  EXPECT_TRUE(h.steps.empty());
  EXPECT_EQ(h.bad_lines, 3u);
  EXPECT_EQ(h.diagnostics.size(), 1u);
}

// Found by fuzz_sensor_log: a refused row with a new time used to open an empty step.
TEST(SensorLogTest, RefusedRowOfANewTimeOpensNoStep) {
  const Parsed p = Parse(kHeader + "0.1,0,0,0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0,,0,0\n");
  EXPECT_EQ(p.bad_lines, 1u);
  ASSERT_EQ(p.steps.size(), 1u);
  EXPECT_EQ(p.steps[0].t_s, 0.1);
  // ...and the refused time can still come in a later row.
  const Parsed q = Parse(kHeader + "0.2,0,0,0,0,0,0,,0,0\n0.2,0,0,0,0,0,0,0,0,0\n");
  ASSERT_EQ(q.steps.size(), 1u);
  EXPECT_EQ(q.steps[0].module_count, 1);
}

TEST(SensorLogTest, DiagnosticsAreCappedButAllCounted) {
  std::string text = kHeader;
  for (int i = 0; i < 500; ++i) text += "bad\n";
  SensorLogParser::Options o;
  o.max_diagnostics = 10;
  const Parsed p = Parse(text, 0, o);
  EXPECT_EQ(p.diagnostics.size(), 10u);
  EXPECT_EQ(p.bad_lines, 500u);
}

TEST(SensorLogTest, ModuleLimitAndBadOptions) {
  SensorLogParser::Options o;
  o.max_modules = 4;
  const Parsed p = Parse(kHeader + "0.1,4,0,0,0,0,0,0,0,0\n", 0, o);
  ASSERT_EQ(p.diagnostics.size(), 1u);
  EXPECT_EQ(p.diagnostics[0].message, "module: '4' is not a module index 0..3");
  const auto sink = [](const SensorStep&) {};
  o.max_modules = 65;
  EXPECT_THROW(SensorLogParser(o, sink), std::invalid_argument);
  o.max_modules = 16;
  o.max_line_bytes = 10;
  EXPECT_THROW(SensorLogParser(o, sink), std::invalid_argument);
  EXPECT_THROW(SensorLogParser(SensorLogParser::Options{}, nullptr), std::invalid_argument);
}

// snake-sim writes this format on its own (vcan_sim may not include the estimators): its log
// parses cleanly, has every module at the truth period, the truth's joint angles within the
// encoder's noise, gravity in the accelerometers, and NA for a dead module.
TEST(SensorLogTest, TheEmulatorsLogParsesAndMatchesItsTruth) {
  sim::v1::Scenario s;
  s.set_modules(4);
  s.set_realtime(false);
  s.set_truth_period_s(0.01);
  const std::string log = ::testing::TempDir() + "snake-sensor-log-" + std::to_string(::getpid()) + ".csv";
  const std::string truth = ::testing::TempDir() + "snake-sensor-truth-" + std::to_string(::getpid()) + ".csv";
  s.set_sensor_log_file(log);
  s.set_truth_file(truth);
  sim::v1::Fault death = vcan_sim::ParseScenario("faults { death { modules: 2 } }", "fault").faults(0);
  death.set_at_s(0.2);
  *s.add_faults() = death;
  {
    vcan_sim::Emulator emu(s);
    emu.Run(0.3);
  }
  std::stringstream text;
  text << std::ifstream(log).rdbuf();
  const Parsed p = Parse(text.str());
  ASSERT_TRUE(p.diagnostics.empty()) << p.diagnostics.front().Format(log);
  ASSERT_NEAR(static_cast<double>(p.steps.size()), 30, 2);
  // The truth file's joint angles, row for row (t_s,module,serial,joint_rad,...).
  std::ifstream tin(truth);
  std::string line;
  std::getline(tin, line);
  size_t checked = 0;
  for (const SensorStep& st : p.steps) {
    EXPECT_EQ(st.module_count, 4);
    EXPECT_EQ(st.has_row, 0b1111u);
    for (int i = 0; i < 4; ++i) {
      ASSERT_TRUE(std::getline(tin, line));
      double t = 0, joint = 0;
      int module = -1;
      unsigned serial = 0;
      ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%d,%u,%lf", &t, &module, &serial, &joint), 4) << line;
      EXPECT_NEAR(t, st.t_s, 1e-9);
      EXPECT_EQ(module, i);
      const uint64_t bit = uint64_t{1} << i;
      const bool dead = i == 2 && st.t_s > 0.2 + 1e-9;
      EXPECT_EQ((st.has_joint & bit) != 0, !dead) << "t " << st.t_s << " module " << i;
      EXPECT_EQ((st.has_accel & bit) != 0, !dead);
      if (dead || st.t_s < 0.05) continue;  // the IMU needs a few ticks of history
      const size_t u = static_cast<size_t>(i);
      EXPECT_NEAR(st.joint_rad[u], joint, 2e-3);  // encoder resolution and noise
      const double g = std::hypot(st.accel_m_s2[u][0], st.accel_m_s2[u][1], st.accel_m_s2[u][2]);
      EXPECT_NEAR(g, 9.81, 1.5);  // one reading: 0.3 m/s^2 noise per axis (5 sigma)
      ++checked;
    }
  }
  EXPECT_GT(checked, 80u);
  std::remove(log.c_str());
  std::remove(truth.c_str());
}

}  // namespace
}  // namespace snake::estimators
