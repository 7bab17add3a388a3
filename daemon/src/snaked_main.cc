// snaked: the snake robot control daemon (daemon/README.md, "snaked").
//
//   snaked [--config FILE] [--sim] [--mission FILE [--exit-after-mission]] [--run-for S]
//   snaked --check-config FILE
//   snaked --print-config [--config FILE] [--sim]
//
// Without --config it runs the default configuration: one emulated 16-module chain
// (`snaked --sim`), so it works out of the box. Exit status: 0 clean stop, 1 start-up
// failed, 2 bad usage or configuration, 3 the mission given did not complete.
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>

#include "snake/daemon/config.h"
#include "snake/daemon/daemon.h"

namespace {

constexpr const char* kUsage =
    "usage: snaked [--config FILE] [--sim] [--mission FILE [--exit-after-mission]] [--run-for S]\n"
    "       snaked --check-config FILE\n"
    "       snaked --print-config [--config FILE] [--sim]\n"
    "  --config FILE        the configuration (protobuf text format; daemon/config/snaked.example.conf)\n"
    "  --sim                replace the configured chains with one emulated 16-module chain\n"
    "                       (the default when no --config is given)\n"
    "  --mission FILE       run this mission once the chain is armed\n"
    "  --exit-after-mission stop when that mission ends (exit status 3 unless it completed)\n"
    "  --run-for S          stop after S seconds\n"
    "  --check-config FILE  validate the file, print a summary or every error, and exit\n"
    "  --print-config       print the effective configuration (defaults filled in) and exit\n";

[[noreturn]] void Usage(const std::string& why) {
  std::fprintf(stderr, "snaked: %s\n%s", why.c_str(), kUsage);
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  snake::daemon::DaemonOptions o;
  o.env = snake::daemon::ConfigEnvironment::FromProcess();
  std::string check;
  bool print = false, config_given = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) Usage(a + " needs a value");
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "--config") {
      o.config_path = value();
      config_given = true;
    } else if (a == "--sim") {
      o.sim = true;
    } else if (a == "--mission") {
      o.mission_path = value();
    } else if (a == "--exit-after-mission") {
      o.exit_after_mission = true;
    } else if (a == "--run-for") {
      const std::string v = value();
      char* end = nullptr;
      o.run_for_s = std::strtod(v.c_str(), &end);
      if (v.empty() || *end != '\0' || !(o.run_for_s > 0 && o.run_for_s <= 1e7)) {
        Usage("--run-for: '" + v + "' is not a number of seconds in (0, 1e7]");
      }
    } else if (a == "--check-config") {
      check = value();
    } else if (a == "--print-config") {
      print = true;
    } else {
      Usage("unknown option '" + a + "'");
    }
  }
  if (!check.empty()) return snake::daemon::CheckConfigFile(check, o.env, std::cout, std::cerr) == 0 ? 0 : 2;
  if (o.exit_after_mission && o.mission_path.empty()) Usage("--exit-after-mission needs --mission");
  try {
    o.config = config_given ? snake::daemon::LoadConfig(o.config_path, o.env) : snake::daemon::DefaultSimConfig(o.env);
    if (o.sim) o.config = snake::daemon::WithEmulatedChain(o.config, o.env);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snaked: %s\n", e.what());
    return 2;
  }
  if (print) {
    std::fputs(snake::daemon::ToText(o.config).c_str(), stdout);
    return 0;
  }
  snake::daemon::Daemon daemon(std::move(o));
  return daemon.Run();
}
