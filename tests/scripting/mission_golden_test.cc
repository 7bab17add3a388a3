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
#include <cctype>
#include <optional>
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

// Plain string parsing, not <regex>: GCC 12 reports false -Wmaybe-uninitialized inside
// libstdc++'s regex under the asan preset's -O1.

std::string Trim(std::string_view text) {
  std::size_t a = 0;
  std::size_t b = text.size();
  while (a < b && std::isspace(static_cast<unsigned char>(text[a])) != 0) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(text[b - 1])) != 0) --b;
  return std::string(text.substr(a, b - a));
}

/// The text after `prefix` where it occurs in `line`, or nullopt.
std::optional<std::string> After(const std::string& line, std::string_view prefix) {
  const std::size_t at = line.find(prefix);
  if (at == std::string::npos) return std::nullopt;
  return line.substr(at + prefix.size());
}

/// Leading decimal digits of `text` as a number, consuming them; nullopt when there are none.
std::optional<int> TakeInt(std::string& text) {
  std::size_t n = 0;
  while (n < text.size() && std::isdigit(static_cast<unsigned char>(text[n])) != 0) ++n;
  if (n == 0) return std::nullopt;
  const int v = std::stoi(text.substr(0, n));
  text.erase(0, n);
  return v;
}

bool TakePrefix(std::string& text, std::string_view prefix) {
  if (text.compare(0, prefix.size(), prefix) != 0) return false;
  text.erase(0, prefix.size());
  return true;
}

bool IsWord(std::string_view text) {
  if (text.empty()) return false;
  for (char ch : text)
    if (std::isalnum(static_cast<unsigned char>(ch)) == 0 && ch != '_') return false;
  return true;
}

/// "1.5s", "150ms", "2min" -> seconds, through the language's own unit table.
double Duration(const std::string& raw) {
  const std::string text = Trim(raw);
  std::size_t split = 0;
  while (split < text.size() && std::isalpha(static_cast<unsigned char>(text[split])) == 0) ++split;
  const std::string digits = Trim(text.substr(0, split));
  const std::string unit_text = text.substr(split);
  std::string why;
  const auto unit = ParseUnit(unit_text, &why);
  if (digits.empty() || !unit || !(unit->dim == dims::kTime)) throw std::invalid_argument("bad duration '" + raw + "': " + why);
  std::size_t used = 0;
  const double value = std::stod(digits, &used);
  if (used != digits.size()) throw std::invalid_argument("bad duration '" + raw + "'");
  return value * unit->scale;
}

/// "module[3].temperature" -> {"module", 3, "temperature"}; index 0 when there is none.
struct PathRef {
  std::string group;
  int index = 0;
  std::string field;
};
std::optional<PathRef> ParsePathRef(const std::string& text) {
  PathRef out;
  const std::size_t dot = text.find('.');
  if (dot == std::string::npos) return std::nullopt;
  std::string head = text.substr(0, dot);
  out.field = text.substr(dot + 1);
  const std::size_t bracket = head.find('[');
  if (bracket != std::string::npos) {
    if (head.back() != ']') return std::nullopt;
    std::string number = head.substr(bracket + 1, head.size() - bracket - 2);
    const auto index = TakeInt(number);
    if (!index || !number.empty()) return std::nullopt;
    out.index = *index;
    head = head.substr(0, bracket);
  }
  out.group = head;
  if (!IsWord(out.group) || !IsWord(out.field)) return std::nullopt;
  return out;
}

/// `"text"` at the end of `rest` (after a space): the text between the quotes.
std::optional<std::string> Quoted(const std::string& rest) {
  if (rest.size() < 2 || rest.front() != '"' || rest.back() != '"') return std::nullopt;
  return rest.substr(1, rest.size() - 2);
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
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (auto rest = After(line, "// expect error [line ")) {
      const auto number = TakeInt(*rest);
      int column = 0;
      if (TakePrefix(*rest, ":")) column = TakeInt(*rest).value_or(-1);
      if (!number || column < 0 || !TakePrefix(*rest, "]: ")) throw std::invalid_argument("bad expectation: " + line);
      c.expected_errors.emplace_back(*number, *rest);
      c.expected_columns.push_back(column);
    } else if (auto runtime = After(line, "// expect runtime error")) {
      int number = 0;
      if (TakePrefix(*runtime, " [line ")) {
        const auto n = TakeInt(*runtime);
        if (!n || !TakePrefix(*runtime, "]")) throw std::invalid_argument("bad expectation: " + line);
        number = *n;
      }
      if (!TakePrefix(*runtime, ": ")) throw std::invalid_argument("bad expectation: " + line);
      c.expected_runtime = std::pair{number, *runtime};
    } else if (auto state = After(line, "// expect state: ")) {
      c.expected_state = Trim(*state);
    } else if (auto reason = After(line, "// expect reason: ")) {
      c.expected_reason = *reason;
    } else if (auto note = After(line, "// expect note: ")) {
      c.expected_notes.push_back(*note);
    } else if (auto expect = After(line, "// expect:")) {
      if (!expect->empty() && expect->front() == ' ') expect->erase(0, 1);
      c.expected_lines.push_back(*expect);
    } else if (auto config = After(line, "// config: ")) {
      std::istringstream items(*config);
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
    } else if (auto at = After(line, "// at ")) {
      const std::size_t colon = at->find(": ");
      if (colon == std::string::npos) throw std::invalid_argument("bad directive: " + line);
      c.events.push_back({Duration(at->substr(0, colon)), at->substr(colon + 2)});
    }
  }
  std::stable_sort(c.events.begin(), c.events.end(), [](const Event& a, const Event& b) { return a.at_s < b.at_s; });
  if (c.expected_state.empty())
    c.expected_state = c.expected_runtime ? "failed" : "completed";
  return c;
}

void Apply(const Event& e, FakeRobot& robot, Interpreter& interpreter) {
  std::string action = e.action;
  if (TakePrefix(action, "refuse ")) {
    const std::size_t space = action.find(' ');
    const auto reason = space == std::string::npos ? std::nullopt : Quoted(action.substr(space + 1));
    ASSERT_TRUE(reason) << "bad action '" << e.action << "'";
    const std::string kind = action.substr(0, space);
    bool known = false;
    for (int k = 0; k <= static_cast<int>(CommandKind::kMark); ++k) {
      if (ToString(static_cast<CommandKind>(k)) == kind) {
        robot.Refuse(static_cast<CommandKind>(k), *reason);
        known = true;
      }
    }
    ASSERT_TRUE(known) << "unknown command kind in '" << e.action << "'";
  } else if (TakePrefix(action, "stop ")) {
    const auto reason = Quoted(action);
    ASSERT_TRUE(reason) << "bad action '" << e.action << "'";
    interpreter.Stop(*reason);
  } else if (TakePrefix(action, "fault ")) {
    const std::size_t space = action.find(' ');
    ASSERT_NE(space, std::string::npos) << e.action;
    std::string number = action.substr(space + 1);
    const auto module = TakeInt(number);
    ASSERT_TRUE(module && number.empty() && IsWord(action.substr(0, space))) << "bad action '" << e.action << "'";
    interpreter.Fault(action.substr(0, space), *module);
  } else if (const std::size_t u = action.find(" unavailable "); u != std::string::npos) {
    const auto path = ParsePathRef(action.substr(0, u));
    const auto reason = Quoted(action.substr(u + std::string(" unavailable ").size()));
    ASSERT_TRUE(path && reason) << "bad action '" << e.action << "'";
    ASSERT_TRUE(robot.SetUnavailable(path->group, path->field, path->index, *reason)) << e.action;
  } else if (const std::size_t eq = action.find(" = "); eq != std::string::npos) {
    const auto path = ParsePathRef(action.substr(0, eq));
    const std::string value = action.substr(eq + 3);
    ASSERT_TRUE(path && !value.empty() && value.find(' ') == std::string::npos) << "bad action '" << e.action << "'";
    const bool is_number = value.find_first_not_of("+-0123456789.eE") == std::string::npos;
    const bool ok = is_number ? robot.SetNumber(path->group, path->field, path->index, std::stod(value))
                              : robot.SetText(path->group, path->field, path->index, value);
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
