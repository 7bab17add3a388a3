// Codec micro-benchmarks. Run: scripts/setup.sh bench (release preset, 5 repetitions, medians).
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "snake/protocol/can_timing.h"
#include "snake/protocol/framing.h"
#include "snake/protocol/lss.h"
#include "snake/protocol/meta_codec.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/protocol/pdo.h"
#include "snake/protocol/sdo.h"

namespace snake::protocol {
namespace {

v1::MetaMessage Command() {
  return ParseMetaText(R"pb(
    header { protocol_version: PROTOCOL_VERSION_1 sequence: 1234 host_tx_time_us: 5555555 }
    command { position_rad: 0.25 velocity_rad_s: 0 torque_nm: 0.1 command_lifetime_ms: 250 }
    request { feedback: true })pb");
}

v1::MetaMessage Feedback() {
  return ParseMetaText(R"pb(
    header { sequence: 99 ack_sequence: 1234 host_tx_time_us: 5555555 module_rx_time_us: 7777777
             module_tx_time_us: 7777800 }
    feedback { position_rad: 0.2481 velocity_rad_s: 0.12 torque_nm: 0.31 deflection_rad: 0.0388
               motor_position_rad: 0.2869 motor_current_a: 0.12 bus_voltage_v: 47.9
               board_temperature_c: 31.5 winding_temperature_c: 36.2
               accelerometer_m_s2 { x: 0.05 y: -0.12 z: 9.79 } gyro_rad_s { x: 0.001 y: 0 z: -0.02 }
               fault_flags: 0 limit_flags: 0 })pb");
}

std::vector<uint8_t> Wire(const v1::MetaMessage& m) {
  std::vector<uint8_t> out(kMaxMetaBytes);
  out.resize(EncodeMeta(m, out).size);
  return out;
}

void BM_EncodeCommand(benchmark::State& state) {
  v1::MetaMessage m = Command();
  std::vector<uint8_t> out(kMaxMetaBytes);
  uint32_t seq = 0;
  for (auto _ : state) {
    m.mutable_header()->set_sequence(++seq);
    benchmark::DoNotOptimize(EncodeMeta(m, out).size);
  }
}
BENCHMARK(BM_EncodeCommand);

void BM_DecodeFeedback(benchmark::State& state) {
  const std::vector<uint8_t> wire = Wire(Feedback());
  v1::MetaMessage m;
  for (auto _ : state) benchmark::DoNotOptimize(DecodeMeta(wire, &m).ok());
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(wire.size()));
}
BENCHMARK(BM_DecodeFeedback);

void BM_SerialFrameEncode(benchmark::State& state) {
  const std::vector<uint8_t> payload = Wire(Feedback());
  std::vector<uint8_t> out(SerialFrameMaxSize(payload.size()));
  for (auto _ : state) benchmark::DoNotOptimize(EncodeSerialFrame(payload, out));
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(payload.size()));
}
BENCHMARK(BM_SerialFrameEncode);

void BM_SerialFrameParse(benchmark::State& state) {
  const std::vector<uint8_t> payload = Wire(Feedback());
  std::vector<uint8_t> frame(SerialFrameMaxSize(payload.size()));
  frame.resize(EncodeSerialFrame(payload, frame));
  SerialFrameParser parser;
  for (auto _ : state) {
    benchmark::DoNotOptimize(parser.Consume(frame.data(), frame.data() + frame.size()).first);
  }
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(frame.size()));
}
BENCHMARK(BM_SerialFrameParse);

void BM_DelimitedParse(benchmark::State& state) {
  const std::vector<uint8_t> payload = Wire(Feedback());
  std::vector<uint8_t> frame(DelimitedMaxSize(payload.size()));
  frame.resize(EncodeDelimited(payload, frame));
  DelimitedParser parser;
  for (auto _ : state) {
    benchmark::DoNotOptimize(parser.Consume(frame.data(), frame.data() + frame.size()).first);
  }
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(frame.size()));
}
BENCHMARK(BM_DelimitedParse);

// One cycle's PDO work for 16 modules: encode 16 RPDO1, decode 16 TPDO1 + 16 TPDO2.
void BM_PdoCycle16(benchmark::State& state) {
  std::vector<CanFrame> tpdo1(16), tpdo2(16);
  for (uint8_t n = 0; n < 16; ++n) {
    pdo::MotionFeedback m;
    m.position_rad = 0.1f * n;
    m.velocity_rad_s = 0.2f;
    m.torque_Nm = 0.3f;
    pdo::EncodeMotion(static_cast<uint8_t>(n + 1), m, &tpdo1[n]);
    pdo::ImuFeedback imu;
    imu.accel_m_s2 = {0.1f, 0.2f, 9.8f};
    imu.gyro_rad_s = {0.01f, 0.02f, 0.03f};
    pdo::EncodeImu(static_cast<uint8_t>(n + 1), imu, &tpdo2[n]);
  }
  CanFrame out;
  for (auto _ : state) {
    for (uint8_t n = 0; n < 16; ++n) {
      pdo::CyclicCommand c;
      c.position_rad = 0.01f * n;
      c.sequence = n;
      pdo::EncodeCommand(static_cast<uint8_t>(n + 1), c, &out);
      benchmark::DoNotOptimize(out);
      uint8_t node;
      pdo::MotionFeedback m;
      pdo::ImuFeedback imu;
      benchmark::DoNotOptimize(pdo::DecodeMotion(tpdo1[n], &node, &m));
      benchmark::DoNotOptimize(pdo::DecodeImu(tpdo2[n], &node, &imu));
    }
  }
}
BENCHMARK(BM_PdoCycle16);

void BM_ExactFrameBits(benchmark::State& state) {
  CanFrame f = MakeCanFrame(0x181, {1, 2, 3, 4, 5, 6, 7, 8});
  for (auto _ : state) {
    f.data[0]++;
    benchmark::DoNotOptimize(ExactFrameBits(f));
  }
}
BENCHMARK(BM_ExactFrameBits);

// A complete expedited SDO read (client request, server lookup and reply, client decode).
void BM_SdoExpeditedUpload(benchmark::State& state) {
  od::Store store(od::SnakeModuleEntries());
  sdo::Server server(5, &store);
  sdo::Client client;
  CanFrame req, rep;
  for (auto _ : state) {
    client.StartUpload(5, od::kIdentity, 4, 0, &req);
    server.OnFrame(req, 0, &rep);
    benchmark::DoNotOptimize(client.OnFrame(rep, 0, &req).state);
  }
}
BENCHMARK(BM_SdoExpeditedUpload);

// LSS fastscan of 16 unconfigured modules (known vendor/product/revision), state machines only:
// the CPU cost per scan, independent of the bus timeouts that dominate in real time.
void BM_Fastscan16(benchmark::State& state) {
  std::mt19937 rng(1);
  std::vector<lss::Identity> ids;
  for (int i = 0; i < 16; ++i) ids.push_back({0x53454153, 1, 0x10000, static_cast<uint32_t>(rng())});
  lss::FastscanMaster::Options o;
  o.known = {0x53454153u, 1u, 0x10000u, std::nullopt};
  for (auto _ : state) {
    std::vector<lss::Slave> slaves;
    for (const auto& id : ids) slaves.emplace_back(id, 0xff);
    double now = 0;
    for (int round = 0; round < 16; ++round) {
      lss::FastscanMaster master(o);
      CanFrame out, reply;
      auto step = master.Start(now, &out);
      while (step.result == lss::FastscanMaster::Result::kRunning) {
        if (step.send) {
          for (auto& s : slaves) {
            if (s.OnFrame(out, &reply)) master.OnFrame(reply, now, &out);
          }
        }
        now += o.response_timeout_s;
        step = master.Poll(now, &out);
      }
      for (auto& s : slaves) {
        if (s.mode() == lss::Mode::kConfiguration) s.OnFrame(lss::ConfigureNodeId(static_cast<uint8_t>(round + 1)), &reply);
        s.OnFrame(lss::SwitchGlobal(lss::Mode::kWaiting), &reply);
      }
    }
    benchmark::DoNotOptimize(slaves.data());
  }
}
BENCHMARK(BM_Fastscan16);

}  // namespace
}  // namespace snake::protocol
