// Emulator micro-benchmarks: a whole chain tick, one module's parts, a PDO cycle on the bus.
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/protocol/meta_codec.h"
#include "snake/protocol/pdo.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/sim_can_bus.h"

namespace snake::vcan_sim {
namespace {

// One 1 ms tick of an N-module chain: kinematics and IMU truth, serial links, every module's
// firmware and 20 kHz physics. Real time needs under 1 ms; "x real time" = 1 ms / this.
void BM_ChainTick(benchmark::State& state) {
  ChainConfig c;
  c.num_modules = static_cast<int>(state.range(0));
  Chain chain(c);
  for (auto _ : state) chain.Step();
  state.counters["x_realtime"] = benchmark::Counter(1e-3 * static_cast<double>(state.iterations()),
                                                    benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ChainTick)->Arg(16)->Arg(32)->Arg(64)->Unit(benchmark::kMicrosecond);

void BM_SeaPlantStep20kHz(benchmark::State& state) {
  SeaPlant plant(SeaPlantParams{});
  double pwm = 0.3;
  for (auto _ : state) {
    plant.Step(pwm, 0.0, 1e-3);
    pwm = -pwm;
    benchmark::DoNotOptimize(plant.state().output_rad);
  }
}
BENCHMARK(BM_SeaPlantStep20kHz);

void BM_ModuleFeedbackRequest(benchmark::State& state) {
  Module m(ModuleConfig{}, ModuleIdentity{}, 1);
  m.Tick(0, 1e-3, ImuTruth{});
  std::vector<uint8_t> req(protocol::kMaxMetaBytes), reply(protocol::kMaxMetaBytes);
  req.resize(protocol::EncodeMeta(protocol::ParseMetaText("header { sequence: 1 } command { torque_nm: 0.1 } request { feedback: true }"), req).size);
  double t = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(m.HandleMeta(req, t, reply));
    t += 1e-4;
    if (static_cast<int>(t * 1e4) % 10 == 0) m.Tick(t, 1e-3, ImuTruth{});  // drain the inbox
  }
}
BENCHMARK(BM_ModuleFeedbackRequest);

// One PDO cycle of 16 modules on the simulated 1 Mbit/s bus: 16 RPDO1, SYNC, 32 TPDOs.
void BM_SimCanBusPdoCycle16(benchmark::State& state) {
  SimCanBus bus;
  std::vector<int> nodes;
  for (int i = 0; i < 16; ++i) nodes.push_back(bus.AddNode("module", nullptr));
  auto host = bus.Connect("host");
  std::vector<drivers::CanRxFrame> rx(256);
  double t = 0;
  protocol::CanFrame f;
  for (auto _ : state) {
    for (uint8_t n = 1; n <= 16; ++n) {
      protocol::pdo::CyclicCommand c;
      c.position_rad = 0.1f;
      protocol::pdo::EncodeCommand(n, c, &f);
      (void)host->TrySend(f);
    }
    (void)host->TrySend(protocol::MakeCanFrame(0x080, {}));
    for (int i = 0; i < 16; ++i) {
      protocol::pdo::MotionFeedback m;
      protocol::pdo::EncodeMotion(static_cast<uint8_t>(i + 1), m, &f);
      bus.NodeSend(nodes[static_cast<size_t>(i)], f, t);
      protocol::pdo::ImuFeedback imu;
      protocol::pdo::EncodeImu(static_cast<uint8_t>(i + 1), imu, &f);
      bus.NodeSend(nodes[static_cast<size_t>(i)], f, t);
    }
    t += 0.01;
    bus.AdvanceTo(t);
    benchmark::DoNotOptimize(host->Poll(rx));
  }
}
BENCHMARK(BM_SimCanBusPdoCycle16)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace snake::vcan_sim
