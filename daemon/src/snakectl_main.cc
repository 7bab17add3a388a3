// snakectl: snaked's command-line client. `check` needs no daemon: it runs the mission
// language's parser and checker against the robot's schema (issue 7). The other commands talk
// to a running snaked over its CLI socket (daemon/CLI.md; the code is snake/daemon/cli_client.h,
// main() only dispatches).
//
// Exit codes (sysexits.h, as clox's main does): 0 ok, 1 other daemon-side error, 64 usage,
// 65 a mission has errors, 66 a file cannot be read, 69 no daemon answers on the socket,
// 75 another client holds the command lease, 77 permission denied.
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "snake/daemon/cli_client.h"
#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"

namespace {

constexpr int kExitUsage = 64;
constexpr int kExitDataError = 65;
constexpr int kExitNoInput = 66;

void Usage(std::ostream& out) {
  out << "usage: snakectl check [--dump] FILE...\n"
         "  check   parse and check mission files against this robot's gaits, motions and\n"
         "          telemetry; print every diagnostic with file:line:col\n"
         "  --dump  also print each mission's bytecode\n"
         "exit codes: 0 ok, 64 usage, 65 a mission has errors, 66 a file cannot be read\n";
  out << "\n" << snake::daemon::cli::DaemonUsage();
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

// The daemon commands: global options anywhere before or after the command word.
int Daemon(std::vector<std::string> args) {
  namespace cli = snake::daemon::cli;
  cli::ClientOptions options;
  options.socket_path = cli::DefaultSocketPath(snake::daemon::ConfigEnvironment::FromProcess());
  std::vector<std::string> rest;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "-h" || a == "--help") {
      Usage(std::cout);
      return 0;
    } else if (a == "--json") {
      options.json = true;
    } else if (a == "--socket" || a == "--name") {
      if (i + 1 >= args.size()) {
        std::cerr << "snakectl: " << a << " needs a value\n";
        return kExitUsage;
      }
      (a == "--socket" ? options.socket_path : options.name) = args[++i];
    } else {
      rest.push_back(a);
    }
  }
  if (options.name.empty()) options.name = cli::DefaultClientName();
  const std::string command = rest.empty() ? "shell" : rest[0];
  try {
    const cli::Command c = cli::BuildCommand(rest, snake::daemon::MissionSchema());
    switch (c.kind) {
      case cli::CommandKind::kShell:
        return cli::RunShell(options, std::cin, std::cout, std::cerr, isatty(STDIN_FILENO) ? "snaked> " : "");
      case cli::CommandKind::kWatch:
        return cli::RunWatch(options, c.request, std::cout, std::cerr);
      case cli::CommandKind::kOneShot:
        return cli::RunOneShot(options, c.request, std::cout, std::cerr);
    }
  } catch (const cli::CommandError& e) {
    std::cerr << "snakectl " << command << ": " << e.what() << "\n";
    if (e.exit_code() == kExitUsage) std::cerr << cli::DaemonUsage();
    return e.exit_code();
  }
  return cli::kExitFailure;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (!args.empty() && (args[0] == "-h" || args[0] == "--help")) {
    Usage(std::cout);
    return 0;
  }
  if (!args.empty() && args[0] == "check") {
    args.erase(args.begin());
    return Check(args);
  }
  return Daemon(args);
}
