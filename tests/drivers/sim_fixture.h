#pragma once

// A running emulator for the drivers' tests: vcan_sim's Emulator paced in real time on its own
// thread (the daemon side talks to it over real sockets and ptys, as it would to modules).
// Each test picks a slot: its own loopback subnet and ports, since ctest runs tests in
// parallel processes.
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "snake/vcan_sim/emulator.h"

namespace snake::testing {

struct SimSlot {
  int slot = 0;
  std::string first_address() const { return "127.0." + std::to_string(150 + slot) + ".10"; }
  uint32_t first_ipv4() const { return 0x7f000000u | (static_cast<uint32_t>(150 + slot) << 8) | 10u; }
  uint16_t module_port() const { return static_cast<uint16_t>(28100 + 10 * slot); }
  uint16_t discovery_port() const { return static_cast<uint16_t>(28101 + 10 * slot); }
  uint16_t tcp_port() const { return static_cast<uint16_t>(28102 + 10 * slot); }
};

/// A scenario with UDP (and TCP) on the slot's addresses; serial when `serial_link` is set.
inline sim::v1::Scenario SlotScenario(const SimSlot& s, int modules, uint64_t seed = 7) {
  sim::v1::Scenario sc;
  sc.set_modules(static_cast<uint32_t>(modules));
  sc.set_seed(seed);
  sc.set_realtime(true);
  sc.set_status_period_s(3600);
  auto* udp = sc.mutable_transports()->mutable_udp();
  udp->set_enabled(true);
  udp->set_first_address(s.first_address());
  udp->set_port(s.module_port());
  udp->set_discovery_port(s.discovery_port());
  auto* tcp = sc.mutable_transports()->mutable_tcp();
  tcp->set_port(s.tcp_port());
  return sc;
}

class RunningSim {
 public:
  /// Builds the emulator and starts it; `warmup_s` of simulated time first runs as fast as
  /// possible so the modules have heard their neighbours (announcements at 10 Hz).
  explicit RunningSim(const sim::v1::Scenario& scenario, double warmup_s = 0.3) {
    emulator_ = std::make_unique<vcan_sim::Emulator>(scenario);
    emulator_->set_status_sink([](const std::string&) {});
    while (emulator_->now_s() < warmup_s) emulator_->Tick();
    thread_ = std::thread([this] { emulator_->Run(); });
  }
  ~RunningSim() {
    emulator_->Stop();
    thread_.join();
  }
  RunningSim(const RunningSim&) = delete;
  RunningSim& operator=(const RunningSim&) = delete;

  vcan_sim::Emulator& emulator() { return *emulator_; }
  /// Serials in physical order (index 0 = head), the ground truth autonumbering must find.
  std::vector<uint32_t> TruthOrder() {
    std::vector<uint32_t> out;
    for (int i = 0; i < emulator_->chain().size(); ++i) out.push_back(emulator_->chain().module(i).identity().serial);
    return out;
  }

 private:
  std::unique_ptr<vcan_sim::Emulator> emulator_;
  std::thread thread_;
};

}  // namespace snake::testing
