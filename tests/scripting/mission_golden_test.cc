// Golden mission files (clox's test/ layout): every tests/scripting/cases/**/*.mission is
// compiled against the daemon's real mission schema and run against a FakeRobot in simulated
// time. Expectations are comments in the file:
//   // expect: t=1.000 gait slithering amplitude=0.6        the sink's lines, in order, exactly
//   // expect error [line 3]: unknown name 'x'               compile diagnostics, exactly, in order
//   // expect error [line 3:5]: unknown name 'x'             ... and the column too
//   // expect runtime error [line 7]: division by zero       the runtime error (line optional)
//   // expect state: aborted                                 completed (default), aborted, failed
//   // expect reason: operator stop                          the abort reason
//   // expect note: on abort was cut after 2 s               an interpreter note
// Directives for the run:
//   // config: tick=10ms run=30s steps=10000 depth=32 stack=1024 budget=2s
//   // at 1.5s: stop "operator stop"      a global stop
//   // at 2s: fault over_temperature 3     a module fault
//   // at 0s: module[3].temperature = 65   a telemetry value (also chain.count = 15, bus.state = warning)
//   // at 0s: estimate.roll unavailable "no estimate yet"
//   // at 0s: refuse gait "e-stop is engaged"   the sink refuses that command kind from then on
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "fake_robot.h"
#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/interpreter.h"
#include "snake/scripting/units.h"

namespace snake::scripting {
namespace {

namespace fs = std::filesystem;
using testing::FakeRobot;

fs::path CasesDir() { return fs::path(SNAKE_SOURCE_DIR) / "tests" / "scripting" / "cases"; }

std::vector<std::string> CaseFiles() {
  std::vector<std::string> out;
  for (const auto& entry : fs::recursive_directory_iterator(CasesDir()))
    if (entry.is_regular_file() && entry.path().extension() == ".mission")
      out.push_back(fs::relative(entry.path(), CasesDir()).string());
  std::sort(out.begin(), out.end());
  return out;
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// "1.5s", "150ms", "2min" -> seconds, through the language's own unit table.
double Duration(const std::string& text) {
  std::smatch m;
  static const std::regex re(R"(^\s*([0-9.eE+-]+)\s*([A-Za-z]*)\s*$)");
  if (!std::regex_match(text, m, re)) throw std::invalid_argument("bad duration '" + text + "'");
  std::string why;
  const auto unit = ParseUnit(m[2].str(), &why);
  if (!unit || !(unit->dim == dims::kTime)) throw std::invalid_argument("bad duration '" + text + "': " + why);
  return std::stod(m[1].str()) * unit->scale;
}

struct Event {
  double at_s = 0;
  std::string action;
};

struct Case {
  std::vector<std::string> expected_lines;
  std::vector<std::pair<int, std::string>> expected_errors;
  std::vector<int> expected_columns;  // per expected error; 0: not checked
  std::optional<std::pair<int, std::string>> expected_runtime;  // line 0: any
  std::string expected_state;
  std::optional<std::string> expected_reason;
  std::vector<std::string> expected_notes;
  std::vector<Event> events;
  double tick_s = 0.01;
  double run_s = 60;
  InterpreterOptions options;
};

Case ParseExpectations(const std::string& text) {
  Case c;
  static const std::regex expect(R"(// expect: ?(.*)$)");
  static const std::regex error(R"(// expect error \[line (\d+)(?::(\d+))?\]: (.*)$)");
  static const std::regex runtime(R"(// expect runtime error(?: \[line (\d+)\])?: (.*)$)");
  static const std::regex state(R"(// expect state: (\w+))");
  static const std::regex reason(R"(// expect reason: (.*)$)");
  static const std::regex note(R"(// expect note: (.*)$)");
  static const std::regex config(R"(// config: (.*)$)");
  static const std::regex at(R"(// at ([^:]+): (.*)$)");
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::smatch m;
    if (std::regex_search(line, m, error)) {
      c.expected_errors.emplace_back(std::stoi(m[1].str()), m[3].str());
      c.expected_columns.push_back(m[2].matched ? std::stoi(m[2].str()) : 0);
    }
    else if (std::regex_search(line, m, runtime))
      c.expected_runtime = std::pair{m[1].matched ? std::stoi(m[1].str()) : 0, m[2].str()};
    else if (std::regex_search(line, m, state)) c.expected_state = m[1].str();
    else if (std::regex_search(line, m, reason)) c.expected_reason = m[1].str();
    else if (std::regex_search(line, m, note)) c.expected_notes.push_back(m[1].str());
    else if (std::regex_search(line, m, expect)) c.expected_lines.push_back(m[1].str());
    else if (std::regex_search(line, m, config)) {
      std::istringstream items(m[1].str());
      std::string item;
      while (items >> item) {
        const auto eq = item.find('=');
        const std::string key = item.substr(0, eq);
        const std::string value = eq == std::string::npos ? "" : item.substr(eq + 1);
        if (key == "tick") c.tick_s = Duration(value);
        else if (key == "run") c.run_s = Duration(value);
        else if (key == "budget") c.options.handler_budget_s = Duration(value);
        else if (key == "steps") c.options.steps_per_tick = std::stoi(value);
        else if (key == "depth") c.options.max_call_depth = std::stoi(value);
        else if (key == "stack") c.options.stack_slots = std::stoi(value);
        else throw std::invalid_argument("unknown config key '" + key + "'");
      }
    } else if (std::regex_search(line, m, at)) {
      c.events.push_back({Duration(m[1].str()), m[2].str()});
    }
  }
  std::stable_sort(c.events.begin(), c.events.end(), [](const Event& a, const Event& b) { return a.at_s < b.at_s; });
  if (c.expected_state.empty())
    c.expected_state = c.expected_runtime ? "failed" : "completed";
  return c;
}

void Apply(const Event& e, FakeRobot& robot, Interpreter& interpreter) {
  std::smatch m;
  static const std::regex stop(R"re(^stop "(.*)"$)re");
  static const std::regex fault(R"(^fault (\w+) (\d+)$)");
  static const std::regex unavailable(R"re(^(\w+)(?:\[(\d+)\])?\.(\w+) unavailable "(.*)"$)re");
  static const std::regex assign(R"(^(\w+)(?:\[(\d+)\])?\.(\w+) = (\S+)$)");
  static const std::regex refuse(R"re(^refuse (\w+) "(.*)"$)re");
  if (std::regex_match(e.action, m, refuse)) {
    for (int k = 0; k <= static_cast<int>(CommandKind::kMark); ++k)
      if (ToString(static_cast<CommandKind>(k)) == m[1].str()) robot.Refuse(static_cast<CommandKind>(k), m[2].str());
  } else if (std::regex_match(e.action, m, stop)) {
    interpreter.Stop(m[1].str());
  } else if (std::regex_match(e.action, m, fault)) {
    interpreter.Fault(m[1].str(), std::stoi(m[2].str()));
  } else if (std::regex_match(e.action, m, unavailable)) {
    ASSERT_TRUE(robot.SetUnavailable(m[1].str(), m[3].str(), m[2].matched ? std::stoi(m[2].str()) : 0, m[4].str()))
        << e.action;
  } else if (std::regex_match(e.action, m, assign)) {
    const int index = m[2].matched ? std::stoi(m[2].str()) : 0;
    const std::string value = m[4].str();
    const bool is_number = std::regex_match(value, std::regex(R"(^[-+0-9.eE]+$)"));
    const bool ok = is_number ? robot.SetNumber(m[1].str(), m[3].str(), index, std::stod(value))
                              : robot.SetText(m[1].str(), m[3].str(), index, value);
    ASSERT_TRUE(ok) << "bad telemetry in '" << e.action << "'";
  } else {
    FAIL() << "unknown action '" << e.action << "'";
  }
}

class MissionGoldenTest : public ::testing::TestWithParam<std::string> {};

TEST_P(MissionGoldenTest, Runs) {
  const fs::path path = CasesDir() / GetParam();
  SourceFile file{GetParam(), ReadFile(path)};
  const Case c = ParseExpectations(file.text);
  const Schema schema = daemon::MissionSchema();
  const CompileResult compiled = Compile(file, schema);

  std::vector<std::pair<int, std::string>> errors;
  for (const auto& d : compiled.diagnostics) errors.emplace_back(d.location.line, d.message);
  EXPECT_EQ(errors, c.expected_errors) << Format(file, compiled.diagnostics);
  for (std::size_t i = 0; i < c.expected_columns.size() && i < compiled.diagnostics.size(); ++i) {
    if (c.expected_columns[i] != 0) {
      EXPECT_EQ(compiled.diagnostics[i].location.column, c.expected_columns[i]) << "error " << i << ": " << errors[i].second;
    }
  }
  if (!c.expected_errors.empty() || !compiled.program) {
    EXPECT_EQ(compiled.program == nullptr, !c.expected_errors.empty());
    EXPECT_TRUE(c.expected_lines.empty()) << "a mission with errors cannot have output";
    return;
  }

  FakeRobot robot(schema);
  Interpreter interpreter(*compiled.program, robot, robot, c.options);
  std::size_t next_event = 0;
  double now = 0.0;
  robot.set_now(now);
  while (next_event < c.events.size() && c.events[next_event].at_s <= now) Apply(c.events[next_event++], robot, interpreter);
  interpreter.Start(now);
  const int ticks = static_cast<int>(std::ceil(c.run_s / c.tick_s));
  for (int i = 0; i <= ticks && !interpreter.finished(); ++i) {
    now = i * c.tick_s;
    robot.set_now(now);
    while (next_event < c.events.size() && c.events[next_event].at_s <= now + 1e-9)
      Apply(c.events[next_event++], robot, interpreter);
    interpreter.Tick(now);
  }
  EXPECT_TRUE(interpreter.finished()) << "still running after " << c.run_s << " s of simulated time, at line "
                                      << interpreter.location().line;
  EXPECT_EQ(robot.lines(), c.expected_lines);
  EXPECT_EQ(std::string(ToString(interpreter.state())), c.expected_state);
  if (c.expected_runtime) {
    ASSERT_TRUE(interpreter.error().has_value());
    EXPECT_EQ(interpreter.error()->diagnostic.message, c.expected_runtime->second);
    if (c.expected_runtime->first != 0) {
      EXPECT_EQ(interpreter.error()->diagnostic.location.line, c.expected_runtime->first);
    }
  } else if (interpreter.error()) {
    ADD_FAILURE() << FormatRuntimeError(file, interpreter.error()->diagnostic, interpreter.error()->stack);
  }
  if (c.expected_reason) {
    EXPECT_EQ(interpreter.abort_reason(), *c.expected_reason);
  }
  EXPECT_EQ(interpreter.notes(), c.expected_notes);
}

std::string CaseName(const ::testing::TestParamInfo<std::string>& info) {
  std::string name = info.param.substr(0, info.param.size() - std::string(".mission").size());
  for (char& ch : name)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return name;
}

INSTANTIATE_TEST_SUITE_P(Cases, MissionGoldenTest, ::testing::ValuesIn(CaseFiles()), CaseName);

// The suite must not pass by finding nothing: the issue asks for at least 80 cases.
TEST(MissionGoldenSuiteTest, HasAtLeastEightyCases) { EXPECT_GE(CaseFiles().size(), 80u); }

}  // namespace
}  // namespace snake::scripting
