// The example missions in missions/ (the README's demo among them) compile against the daemon's
// mission schema with no diagnostic, and run to their end against the fake robot.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "fake_robot.h"
#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/interpreter.h"

namespace snake::scripting {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> Missions() {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(fs::path(SNAKE_SOURCE_DIR) / "missions"))
    if (e.path().extension() == ".mission") out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

class ExampleMissionTest : public ::testing::TestWithParam<std::string> {};

TEST_P(ExampleMissionTest, ChecksCleanAndRunsToItsEnd) {
  const fs::path path = fs::path(SNAKE_SOURCE_DIR) / "missions" / GetParam();
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  const SourceFile file{"missions/" + GetParam(), text.str()};
  const Schema schema = daemon::MissionSchema();
  const CompileResult r = Compile(file, schema);
  ASSERT_TRUE(r.program) << Format(file, r.diagnostics);
  EXPECT_TRUE(r.diagnostics.empty());

  testing::FakeRobot robot(schema);
  Interpreter dut(*r.program, robot, robot);
  dut.Start(0.0);
  for (int t = 0; t <= 60 * 100 * 10 && !dut.finished(); ++t) {
    robot.set_now(t * 0.01);
    dut.Tick(t * 0.01);
  }
  ASSERT_TRUE(dut.finished());
  EXPECT_EQ(dut.state(), MissionState::kCompleted)
      << dut.abort_reason()
      << (dut.error() ? FormatRuntimeError(file, dut.error()->diagnostic, dut.error()->stack) : std::string());
  EXPECT_FALSE(robot.lines().empty());
}

std::string Name(const ::testing::TestParamInfo<std::string>& info) {
  std::string name = info.param.substr(0, info.param.find('.'));
  for (char& c : name)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return name;
}

INSTANTIATE_TEST_SUITE_P(Missions, ExampleMissionTest, ::testing::ValuesIn(Missions()), Name);

// Every ```mission block of scripting/LANGUAGE.md checks clean, so the manual cannot drift.
TEST(ExampleMissionSuiteTest, LanguageManualExamplesCheckClean) {
  std::ifstream in(fs::path(SNAKE_SOURCE_DIR) / "scripting" / "LANGUAGE.md");
  std::ostringstream text;
  text << in.rdbuf();
  const std::string doc = text.str();
  const Schema schema = daemon::MissionSchema();
  int blocks = 0;
  for (std::size_t at = doc.find("```mission\n"); at != std::string::npos; at = doc.find("```mission\n", at)) {
    at += std::string("```mission\n").size();
    const std::size_t end = doc.find("```", at);
    ASSERT_NE(end, std::string::npos);
    const SourceFile file{"LANGUAGE.md block " + std::to_string(++blocks), doc.substr(at, end - at)};
    const CompileResult r = Compile(file, schema);
    EXPECT_TRUE(r.diagnostics.empty()) << Format(file, r.diagnostics);
    at = end;
  }
  EXPECT_GE(blocks, 2);
}

TEST(ExampleMissionSuiteTest, TheDemoIsAmongThem) {
  const auto missions = Missions();
  EXPECT_NE(std::find(missions.begin(), missions.end(), "demo.mission"), missions.end());
}

}  // namespace
}  // namespace snake::scripting
