#pragma once

#include <atomic>
#include <cstdint>
#include <fstream>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "snake/drivers/can_bus.h"
#include "snake/drivers/time_source.h"
#include "snake/sim/v1/scenario.pb.h"
#include "snake/vcan_sim/canopen_node.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/sim_can_bus.h"
#include "snake/vcan_sim/transports.h"

// The whole emulator as one object: a chain in its world, the transports it serves, the faults
// it injects on schedule, the ground-truth log and the pacing loop. snake-sim wraps it in a
// command line; snaked --sim and the tests embed it.
namespace snake::vcan_sim {

/// Scenario in protobuf text format.
/// @throws std::invalid_argument "<file>:<line>:<col>: <message>" for syntax errors and
/// "<file>: <field>: <what is wrong>" for values outside their range.
sim::v1::Scenario LoadScenario(const std::string& path);
sim::v1::Scenario ParseScenario(const std::string& text, const std::string& source_name);
/// Checks every value of a scenario; throws std::invalid_argument naming the field.
void ValidateScenario(const sim::v1::Scenario& s, const std::string& source_name);

class Emulator {
 public:
  /// Builds the chain, world, CAN bus and transports of `scenario` (validated first).
  /// @throws std::invalid_argument for a bad scenario, std::runtime_error when a transport
  /// cannot be opened (the message names the address, path or interface).
  explicit Emulator(const sim::v1::Scenario& scenario);
  ~Emulator();
  Emulator(const Emulator&) = delete;
  Emulator& operator=(const Emulator&) = delete;

  /// Runs until Stop(), the scenario's duration, or `max_sim_s` of simulated time (< 0: no
  /// limit). Real-time mode paces 1 kHz ticks with clock_nanosleep(TIMER_ABSTIME).
  void Run(double max_sim_s = -1);
  /// Advances exactly one control tick (simulation mode; for tests and benchmarks).
  void Tick();
  /// Simulation mode: advances simulated time to t_s the way Run() does (chain ticks every
  /// 1 ms, the buses served every 100 us inside a tick), then serves the buses at t_s itself,
  /// so a frame a client queued is answered within the call when the answer is due by t_s.
  /// Does nothing when t_s is not ahead of served_s().
  /// @throws std::logic_error for a real-time scenario (Run() paces those).
  void AdvanceTo(double t_s);
  /// The simulated time up to which the buses have been served (>= chain().time_s()).
  double served_s() const { return served_s_; }
  /// Safe from any thread and from a signal handler.
  void Stop() { stop_.store(true); }

  Chain& chain() { return *chain_; }
  SimCanBus* can_bus() { return bus_.get(); }
  CanNetwork* can_network() { return network_.get(); }
  UdpServer* udp() { return udp_.get(); }
  TcpServer* tcp() { return tcp_.get(); }
  PtyBridge* serial() { return pty_.get(); }
  CanHub* can_hub() { return hub_.get(); }
  /// An in-process CAN endpoint (for snaked --sim and tests). Null without an in-process bus.
  std::shared_ptr<drivers::CanBus> ConnectCan(const std::string& name);
  /// Simulated time now, as the transports see it (any thread).
  double now_s() const;

  /// Sink for the one-line status (default: stderr).
  void set_status_sink(std::function<void(const std::string&)> sink) { status_sink_ = std::move(sink); }
  std::string StatusLine();
  const std::vector<std::string>& warnings() const { return warnings_; }

 private:
  struct ScheduledFault {
    double at_s;
    sim::v1::Fault fault;
  };
  void ApplyFault(const sim::v1::Fault& f);
  void ApplyDueFaults();
  void WriteTruth();
  void ServiceComms(double t_s);

  sim::v1::Scenario scenario_;
  std::unique_ptr<Chain> chain_;
  std::unique_ptr<SimCanBus> bus_;
  std::unique_ptr<CanNetwork> network_;
  std::shared_ptr<drivers::CanBus> socketcan_;
  asio::io_context io_;
  std::unique_ptr<asio::executor_work_guard<asio::io_context::executor_type>> work_;
  std::thread io_thread_;
  std::unique_ptr<UdpServer> udp_;
  std::unique_ptr<TcpServer> tcp_;
  std::unique_ptr<PtyBridge> pty_;
  std::unique_ptr<CanHub> hub_;
  std::vector<ScheduledFault> faults_;
  size_t next_fault_ = 0;
  std::ofstream truth_;
  std::ofstream sensor_log_;
  double next_truth_s_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<double> sim_now_{0};
  std::atomic<int64_t> sim_wall_ns_{0};
  bool realtime_ = true;
  bool fine_service_ = false;  // serve the buses every 100 us inside each tick
  double served_s_ = 0;         // simulation thread: the buses are served up to here
  std::function<void(const std::string&)> status_sink_;
  std::vector<std::string> warnings_;
  // Status bookkeeping.
  double last_status_sim_s_ = 0;
  int64_t last_status_wall_ns_ = 0;
  int64_t last_status_cpu_ns_ = 0;
  uint64_t faults_applied_ = 0;
};

/// The emulator's simulated time as a drivers::TimeSource, so drivers code (LSS, SDO, the
/// cyclic group) runs unchanged against an in-process chain: SleepUntilNs advances the
/// emulator (Emulator::AdvanceTo) instead of sleeping. Simulation thread only; the emulator
/// must outlive it and run in simulation mode (realtime: false).
class EmulatorTime final : public drivers::TimeSource {
 public:
  explicit EmulatorTime(Emulator* emulator) : emulator_(emulator) {}
  int64_t NowNs() override;
  void SleepUntilNs(int64_t t_ns) override;

 private:
  Emulator* emulator_;
  int64_t last_ns_ = 0;
};

}  // namespace snake::vcan_sim
