#pragma once

#include <memory>
#include <string>

#include "snake/daemon/config.h"

// snaked itself: the parts of this library tied into one process (daemon/README.md, "snaked").
//
// Threads and what crosses between them:
//   main        supervision: signals (signalfd), sd_notify READY/STATUS/WATCHDOG (the watchdog
//               gate), arming, the supervisor's event ring drained into the log and the
//               mission's fault handlers, SIGHUP reloads, the graceful shutdown;
//   control     ControlLoop: feedback -> ControlCycle (estimator, gait or compliant
//               controller, supervisor) -> GroupIo::Cycle; commands arrive through an SPSC
//               queue, the telemetry snapshot leaves through a seqlock, samples through the
//               telemetry log's rings; it never waits on another thread;
//   estimator   the pose filter (ControlCycle::StartEstimatorThread): readings in through an
//               SPSC queue, the estimate out through a seqlock;
//   mission     the interpreter, ticked every 10 ms, over MissionHost (the snapshot and the
//               command queue); CLI motion commands go through it too, so the command queue
//               has one producer;
//   cli         CliServer (Boost.Asio) calling this daemon's CliHandler;
//   telemetry   TelemetryLog's sqlite writer;
//   emulator    for sim chains, vcan_sim's real-time loop.
namespace snake::daemon {

struct DaemonOptions {
  DaemonConfig config;       // validated, defaults filled in (LoadConfig / DefaultSimConfig)
  std::string config_path;   // what SIGHUP reloads ("" = nothing to reload)
  bool sim = false;          // --sim: the chains of a reloaded file are replaced too
  ConfigEnvironment env;
  std::string mission_path;  // a mission to run once the chain is armed ("" = none)
  bool exit_after_mission = false;
  double run_for_s = 0;      // stop after this long (0 = until SIGTERM/SIGINT)
  /// How long to wait at start for the estimator to become healthy before arming.
  double arm_timeout_s = 10;
  bool print_summary = true;  // the end-of-run summary on stdout
};

class Daemon {
 public:
  /// Nothing starts here. @throws std::invalid_argument for what the configuration cannot run
  /// (e.g. more chains than snaked drives).
  explicit Daemon(DaemonOptions options);
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  /// Brings everything up, runs until a stop (signal, run_for_s, the mission's end with
  /// exit_after_mission), shuts down gracefully and returns the exit status: 0 clean, 1 when
  /// start-up failed (the reason is logged), 3 when the mission given did not complete.
  /// Construct it in main() before any other thread (the signal mask, signal_set.h).
  int Run();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace snake::daemon
