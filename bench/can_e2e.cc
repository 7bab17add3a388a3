// End-to-end CAN benchmark in simulated time: the drivers' CANopen master against vcan_sim's
// modules on the bit-timed in-process 1 Mbit/s bus.
//  (a) discovery and autonumbering (LSS fastscan, SDO reads, renumbering, verification):
//      simulated seconds (the bus time it takes on a real bus) and wall time;
//  (b) the cyclic exchange back to back - each cycle starts as soon as the previous one's
//      feedback is complete - against the bus-limited rate from the bit timing.
//   snake-can-bench [--modules 16] [--runs 5] [--cycles 3000] [--full-scan]
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "snake/drivers/can_autonumber.h"
#include "snake/drivers/can_group.h"
#include "snake/drivers/canopen_master.h"
#include "snake/drivers/registry.h"
#include "snake/drivers/time_source.h"
#include "snake/protocol/pdo.h"
#include "snake/vcan_sim/emulator.h"

namespace {

using namespace snake;

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const auto i = static_cast<size_t>(q * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

sim::v1::Scenario Scenario(int modules, uint64_t seed) {
  sim::v1::Scenario s;
  s.set_modules(static_cast<uint32_t>(modules));
  s.set_seed(seed);
  s.set_realtime(false);
  s.set_status_period_s(3600);
  s.mutable_transports()->mutable_can()->set_mode("inprocess");
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  int modules = 16, runs = 5, cycles = 3000;
  bool full_scan = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> int {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "snake-can-bench: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return std::atoi(argv[++i]);
    };
    if (a == "--modules") {
      modules = value();
    } else if (a == "--runs") {
      runs = value();
    } else if (a == "--cycles") {
      cycles = value();
    } else if (a == "--full-scan") {
      full_scan = true;
    } else {
      std::fprintf(stderr, "usage: snake-can-bench [--modules N] [--runs N] [--cycles N] [--full-scan]\n");
      return 2;
    }
  }
  if (modules < 1 || modules > 64 || runs < 1 || cycles < 10) {
    std::fprintf(stderr, "snake-can-bench: --modules 1..64, --runs >= 1, --cycles >= 10\n");
    return 2;
  }
  drivers::MonotonicClock& wall = drivers::MonotonicClock::Instance();

  // (a) discovery and autonumbering, fresh unconfigured modules each run.
  std::printf("== CAN discovery + autonumbering, %d modules, 1 Mbit/s, LSS fastscan (%s), %d runs\n", modules,
              full_scan ? "every word scanned" : "vendor/product/revision known", runs);
  std::vector<double> sim_s, wall_s;
  std::vector<uint8_t> node_ids;
  for (int run = 0; run < runs; ++run) {
    vcan_sim::Emulator emu(Scenario(modules, 100 + static_cast<uint64_t>(run)));
    emu.set_status_sink([](const std::string&) {});
    emu.AdvanceTo(0.3);  // the modules hear their neighbours
    vcan_sim::EmulatorTime time(&emu);
    auto bus = emu.ConnectCan("host");
    drivers::CanopenMaster master(*bus, time);
    drivers::Registry registry;
    drivers::CanAutonumber::Options o;
    o.expected_count = modules;
    if (!full_scan) {
      const vcan_sim::ModuleIdentity& id = emu.chain().module(0).identity();
      o.lss.known = {id.vendor_id, id.product_code, id.revision, std::nullopt};
    }
    drivers::CanAutonumber a(master, registry, o);
    const int64_t w0 = wall.NowNs();
    const drivers::AutonumberReport r = a.Run();
    const int64_t w1 = wall.NowNs();
    if (!r.ok) {
      std::printf("run %d FAILED:\n%s", run, r.Summary().c_str());
      return 1;
    }
    sim_s.push_back(r.duration_s);
    wall_s.push_back(static_cast<double>(w1 - w0) * 1e-9);
    std::printf("  run %d: %.3f s simulated, %.1f ms wall, %d LSS requests, %llu SDO transfers\n", run, r.duration_s,
                1e3 * wall_s.back(), r.lss_requests, static_cast<unsigned long long>(r.sdo_transfers));
  }
  std::printf("discovery+autonumbering: median %.3f s simulated (target < 3 s), median %.1f ms wall\n",
              Quantile(sim_s, 0.5), 1e3 * Quantile(wall_s, 0.5));

  // (b) back-to-back cycles.
  vcan_sim::Emulator emu(Scenario(modules, 7));
  emu.set_status_sink([](const std::string&) {});
  emu.AdvanceTo(0.3);
  vcan_sim::EmulatorTime time(&emu);
  auto bus = emu.ConnectCan("host");
  drivers::CanopenMaster master(*bus, time);
  drivers::Registry registry;
  drivers::CanAutonumber::Options o;
  o.expected_count = modules;
  const vcan_sim::ModuleIdentity& id = emu.chain().module(0).identity();
  o.lss.known = {id.vendor_id, id.product_code, id.revision, std::nullopt};
  drivers::CanAutonumber a(master, registry, o);
  const drivers::AutonumberReport r = a.Run();
  if (!r.ok) {
    std::printf("numbering FAILED:\n%s", r.Summary().c_str());
    return 1;
  }
  drivers::CanGroup::Options go;
  go.node_ids = r.node_ids();
  go.rate_hz = 1;  // admission is not what is measured here
  drivers::CanGroup group(master, go);
  group.Start();
  std::vector<drivers::JointCommand> cmd(static_cast<size_t>(modules));
  std::vector<drivers::JointFeedback> fb(static_cast<size_t>(modules));
  std::array<drivers::CanEvent, 32> events;
  for (int k = 0; k < 20; ++k) {  // learn the slow-PDO phases
    const int64_t now = time.NowNs();
    group.Cycle(cmd, now + 20'000'000, fb);
  }
  const vcan_sim::SimCanBusStats b0 = emu.can_bus()->stats();
  std::vector<double> period_s, wall_us;
  int ok = 0;
  const int64_t t0 = time.NowNs();
  int64_t prev = t0;
  for (int k = 0; k < cycles; ++k) {
    const int64_t now = time.NowNs();
    for (drivers::JointCommand& c : cmd) {
      c.position_rad = 0.05f;
      c.expires_ns = now + 50'000'000;
    }
    const int64_t w0 = wall.NowNs();
    const drivers::CycleResult cr = group.Cycle(cmd, now + 20'000'000, fb);
    wall_us.push_back(static_cast<double>(wall.NowNs() - w0) * 1e-3);
    master.TakeEvents(events);
    ok += cr.status == drivers::CycleStatus::kOk;
    const int64_t end = time.NowNs();
    period_s.push_back(static_cast<double>(end - prev) * 1e-9);
    prev = end;
  }
  const double elapsed = static_cast<double>(time.NowNs() - t0) * 1e-9;
  const vcan_sim::SimCanBusStats b1 = emu.can_bus()->stats();
  protocol::pdo::BudgetOptions bo;
  bo.num_modules = modules;
  const protocol::pdo::CyclicBudget budget = protocol::pdo::ComputeCyclicBudget(bo);
  const double rate = cycles / elapsed;
  const double exact_bits = static_cast<double>(b1.bits - b0.bits) / cycles;
  std::printf("\n== CAN cycle back to back, %d modules, %d cycles (%d complete), simulated time\n", modules, cycles, ok);
  std::printf("cycle rate: %.1f Hz; bus-limited rate (worst-case stuffing, %d bits/cycle): %.1f Hz -> %.1f %% "
              "(target >= 90 %%)\n",
              rate, budget.bits_per_cycle, budget.bus_limited_rate_hz, 100 * rate / budget.bus_limited_rate_hz);
  std::printf("bits actually on the bus per cycle (exact stuffing): %.0f -> limit %.1f Hz, reached %.1f %%\n",
              exact_bits, 1e6 / exact_bits, 100 * rate * exact_bits / 1e6);
  std::printf("cycle period: median %.3f ms, p99 %.3f ms, max %.3f ms (simulated)\n", 1e3 * Quantile(period_s, 0.5),
              1e3 * Quantile(period_s, 0.99), 1e3 * Quantile(period_s, 1.0));
  std::printf("round trip SYNC -> TPDO1 of the last module: median %.3f ms, p99 %.3f ms\n",
              1e-6 * static_cast<double>(group.link_stats(modules - 1).round_trip.QuantileNs(0.5)),
              1e-6 * static_cast<double>(group.link_stats(modules - 1).round_trip.QuantileNs(0.99)));
  std::printf("wall time per cycle (master + emulator): median %.1f us, p99 %.1f us\n", Quantile(wall_us, 0.5),
              Quantile(wall_us, 0.99));
  return 0;
}
