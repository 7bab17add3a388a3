#pragma once

// An emulated chain on vcan_sim's in-process bit-timed CAN bus (1 Mbit/s), in simulated time:
// the drivers' CANopen code runs unchanged against it through an EmulatorTime, whose
// SleepUntilNs advances the emulator. Deterministic (seeded), so tests can use exact counts.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "snake/drivers/can_autonumber.h"
#include "snake/drivers/canopen_master.h"
#include "snake/drivers/registry.h"
#include "snake/vcan_sim/emulator.h"

namespace snake::testing {

/// A scenario with `modules` modules on the in-process CAN bus, simulated time.
inline sim::v1::Scenario CanScenario(int modules, uint64_t seed = 5) {
  sim::v1::Scenario s;
  s.set_modules(static_cast<uint32_t>(modules));
  s.set_seed(seed);
  s.set_realtime(false);
  s.set_status_period_s(3600);
  s.mutable_transports()->mutable_can()->set_mode("inprocess");
  return s;
}

class CanSim {
 public:
  /// `warmup_s` of simulated time first, so the modules have heard their neighbours.
  explicit CanSim(const sim::v1::Scenario& scenario, double warmup_s = 0.3,
                  drivers::CanopenMaster::Options master_options = {})
      : emulator_(std::make_unique<vcan_sim::Emulator>(scenario)),
        time_(emulator_.get()),
        bus_(emulator_->ConnectCan("host")),
        master_(std::make_unique<drivers::CanopenMaster>(*bus_, time_, master_options)) {
    emulator_->set_status_sink([](const std::string&) {});
    emulator_->AdvanceTo(warmup_s);
  }
  explicit CanSim(int modules, uint64_t seed = 5) : CanSim(CanScenario(modules, seed)) {}

  vcan_sim::Emulator& emulator() { return *emulator_; }
  vcan_sim::Chain& chain() { return emulator_->chain(); }
  vcan_sim::SimCanBus& can_bus() { return *emulator_->can_bus(); }
  vcan_sim::CanopenNode& node(int chain_index) { return emulator_->can_network()->node(chain_index); }
  vcan_sim::EmulatorTime& time() { return time_; }
  drivers::CanBus& bus() { return *bus_; }
  drivers::CanopenMaster& master() { return *master_; }
  drivers::Registry& registry() { return registry_; }
  /// Advances simulated time by `seconds`, the master handling what arrives.
  void Run(double seconds) { master_->PumpUntil(time_.NowNs() + static_cast<int64_t>(seconds * 1e9)); }

  /// The ground truth: serials in physical order (index 0 = head).
  std::vector<uint32_t> PhysicalSerials() {
    std::vector<uint32_t> s;
    for (int i = 0; i < chain().size(); ++i) s.push_back(chain().module(i).identity().serial);
    return s;
  }
  /// Vendor, product and revision of the product line (known to the LSS master in advance).
  drivers::LssMaster::Options KnownLss() {
    drivers::LssMaster::Options o;
    const vcan_sim::ModuleIdentity& id = chain().module(0).identity();
    o.known = {id.vendor_id, id.product_code, id.revision, std::nullopt};
    return o;
  }
  drivers::CanAutonumber::Options AutonumberOptions() {
    drivers::CanAutonumber::Options o;
    o.expected_count = chain().size();
    o.lss = KnownLss();
    return o;
  }
  /// Discovers and numbers the chain (head = node 1); the test fails if that does not work.
  drivers::AutonumberReport Number() {
    drivers::CanAutonumber a(*master_, registry_, AutonumberOptions());
    return a.Run();
  }

 private:
  std::unique_ptr<vcan_sim::Emulator> emulator_;
  vcan_sim::EmulatorTime time_;
  std::shared_ptr<drivers::CanBus> bus_;
  std::unique_ptr<drivers::CanopenMaster> master_;
  drivers::Registry registry_;
};

}  // namespace snake::testing
