// snakectl: snaked's command-line client. So far only `check`, which needs no daemon: it runs
// the mission language's parser and checker against the robot's schema (issue 7). The commands
// that talk to a running snaked (status, gait, stop, run, ...) come with the daemon (issue 8).
//
// Exit codes (sysexits.h, as clox's main does): 0 ok, 64 usage, 65 a mission has errors,
// 66 a file cannot be read, 69 a command needs the daemon, which is not built yet.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"

namespace {

constexpr int kExitUsage = 64;
constexpr int kExitDataError = 65;
constexpr int kExitNoInput = 66;
constexpr int kExitUnavailable = 69;

void Usage(std::ostream& out) {
  out << "usage: snakectl check [--dump] FILE...\n"
         "  check   parse and check mission files against this robot's gaits, motions and\n"
         "          telemetry; print every diagnostic with file:line:col\n"
         "  --dump  also print each mission's bytecode\n"
         "exit codes: 0 ok, 64 usage, 65 a mission has errors, 66 a file cannot be read\n";
}

int Check(const std::vector<std::string>& args) {
  bool dump = false;
  std::vector<std::string> files;
  for (const auto& a : args) {
    if (a == "--dump") dump = true;
    else if (!a.empty() && a[0] == '-') {
      std::cerr << "snakectl check: unknown option '" << a << "'\n";
      Usage(std::cerr);
      return kExitUsage;
    } else {
      files.push_back(a);
    }
  }
  if (files.empty()) {
    std::cerr << "snakectl check: no mission file given\n";
    Usage(std::cerr);
    return kExitUsage;
  }
  const snake::scripting::Schema schema = snake::daemon::MissionSchema();
  int status = 0;
  for (const auto& name : files) {
    std::ifstream in(name, std::ios::binary);
    if (!in) {
      std::cerr << "snakectl check: cannot read '" << name << "'\n";
      status = status == 0 ? kExitNoInput : status;
      continue;
    }
    std::ostringstream text;
    text << in.rdbuf();
    const snake::scripting::SourceFile file{name, text.str()};
    const auto result = snake::scripting::Compile(file, schema);
    if (!result.diagnostics.empty()) {
      std::cerr << snake::scripting::Format(file, result.diagnostics);
      std::cerr << name << ": " << result.diagnostics.size() << " error"
                << (result.diagnostics.size() == 1 ? "" : "s") << "\n";
      status = kExitDataError;
      continue;
    }
    std::cout << name << ": ok\n";
    if (dump) std::cout << snake::scripting::Disassemble(*result.program);
  }
  return status;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "-h" || args[0] == "--help") {
    Usage(args.empty() ? std::cerr : std::cout);
    return args.empty() ? kExitUsage : 0;
  }
  const std::string command = args[0];
  args.erase(args.begin());
  if (command == "check") return Check(args);
  static const char* const kDaemonCommands[] = {"status", "modules", "chain", "gait", "set", "stop", "estop",
                                                "clear", "run", "abort", "log", "watch"};
  for (const char* c : kDaemonCommands) {
    if (command == c) {
      std::cerr << "snakectl " << command << ": needs a running snaked, which is not built yet (issue 8)\n";
      return kExitUnavailable;
    }
  }
  std::cerr << "snakectl: unknown command '" << command << "'\n";
  Usage(std::cerr);
  return kExitUsage;
}
