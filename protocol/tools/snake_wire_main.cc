// snake-wire: encode and decode every snaked wire format from the command line, and run the
// protocol demonstration that the README's first command shows until the daemon exists.
//
//   snake-wire demo
//   snake-wire decode-can 601#4018100100000000 [...]
//   snake-wire decode serial|tcp|udp HEX
//   snake-wire encode serial|tcp|udp 'command { position_rad: 0.1 }'
//   snake-wire budget [--modules N] [--bitrate BPS] [--rate HZ] [--slow-divider N]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <deque>
#include <exception>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <google/protobuf/util/message_differencer.h>

#include "snake/common/bytes.h"
#include "snake/common/hex.h"
#include "snake/protocol/can_decode.h"
#include "snake/protocol/can_frame.h"
#include "snake/protocol/can_timing.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/framing.h"
#include "snake/protocol/lss.h"
#include "snake/protocol/meta_codec.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/protocol/pdo.h"
#include "snake/protocol/sdo.h"

namespace {

using namespace snake;
using namespace snake::protocol;

constexpr const char* kUsage = R"(usage:
  snake-wire demo
      Round-trips meta-messages through the UDP, TCP and serial framings, runs an LSS fastscan
      and SDO transfers against 16 in-process CANopen module state machines on a simulated
      1 Mbit/s bus, and prints the cyclic PDO bus budget.
  snake-wire decode-can FRAME...
      Decodes CAN frames written in cansend syntax (e.g. 601#4018100100000000).
  snake-wire decode serial|tcp|udp HEX
      Decodes framed bytes into meta-messages (protobuf text format).
  snake-wire encode serial|tcp|udp TEXT
      Encodes a meta-message given in protobuf text format; prints the framed bytes as hex.
  snake-wire budget [--modules N] [--bitrate BPS] [--rate HZ] [--slow-divider N]
      Worst-case CAN bus utilisation of the cyclic PDO mapping.
)";

[[noreturn]] void UsageError(const std::string& what) {
  throw std::invalid_argument(what + "\n" + kUsage);
}

double NowSeconds() {
  using Clock = std::chrono::steady_clock;
  return std::chrono::duration<double>(Clock::now().time_since_epoch()).count();
}

// ---------------------------------------------------------------------------------------------
// encode / decode

enum class Framing { kSerial, kTcp, kUdp };

Framing ParseFraming(std::string_view s) {
  if (s == "serial") return Framing::kSerial;
  if (s == "tcp") return Framing::kTcp;
  if (s == "udp") return Framing::kUdp;
  UsageError("framing '" + std::string(s) + "': expected serial, tcp or udp");
}

std::vector<uint8_t> Frame(Framing framing, std::span<const uint8_t> payload) {
  std::vector<uint8_t> out;
  switch (framing) {
    case Framing::kSerial:
      out.resize(SerialFrameMaxSize(payload.size()));
      out.resize(EncodeSerialFrame(payload, out));
      break;
    case Framing::kTcp:
      out.resize(DelimitedMaxSize(payload.size()));
      out.resize(EncodeDelimited(payload, out));
      break;
    case Framing::kUdp:
      out.assign(payload.begin(), payload.end());
      break;
  }
  return out;
}

std::vector<uint8_t> EncodeOrThrow(const v1::MetaMessage& m) {
  std::vector<uint8_t> payload(kMaxMetaBytes);
  const MetaResult r = EncodeMeta(m, payload);
  if (!r.ok()) throw std::invalid_argument("cannot encode: " + r.ToString());
  payload.resize(r.size);
  return payload;
}

int CmdEncode(Framing framing, std::string_view text) {
  const v1::MetaMessage m = ParseMetaText(text);
  const std::vector<uint8_t> payload = EncodeOrThrow(m);
  std::printf("%s\n", ToHex(Frame(framing, payload)).c_str());
  return 0;
}

// Feeds `bytes` to the parser of `framing`; calls on_payload for each complete frame. Returns
// the number of frames that were rejected.
template <typename OnPayload>
int Deframe(Framing framing, std::span<const uint8_t> bytes, OnPayload on_payload) {
  int invalid = 0;
  const auto run = [&](auto& parser) {
    const uint8_t* p = bytes.data();
    const uint8_t* end = p + bytes.size();
    while (p != end) {
      const auto [result, next] = parser.Consume(p, end);
      p = next;
      if (result == FrameResult::kComplete) on_payload(parser.payload());
      if (result == FrameResult::kInvalid) {
        std::printf("# invalid frame: %s\n", FrameErrorName(parser.last_error()));
        ++invalid;
      }
    }
  };
  if (framing == Framing::kSerial) {
    SerialFrameParser parser;
    run(parser);
  } else if (framing == Framing::kTcp) {
    DelimitedParser parser;
    run(parser);
  } else {
    on_payload(bytes);
  }
  return invalid;
}

int CmdDecode(Framing framing, std::string_view hex) {
  const std::vector<uint8_t> bytes = ParseHex(hex);
  int bad = 0;
  int frames = 0;
  bad += Deframe(framing, bytes, [&](std::span<const uint8_t> payload) {
    v1::MetaMessage m;
    const MetaResult r = DecodeMeta(payload, &m);
    ++frames;
    std::printf("# message %d: %zu bytes, %s\n", frames, payload.size(), r.ToString().c_str());
    if (r.ok() || r.status == MetaStatus::kOutOfRange) std::printf("%s", FormatMetaText(m).c_str());
    if (!r.ok()) ++bad;
  });
  if (frames == 0) std::printf("# no complete frame in the input\n");
  return bad == 0 && frames > 0 ? 0 : 1;
}

int CmdDecodeCan(int argc, char** argv) {
  if (argc == 0) UsageError("decode-can needs at least one frame");
  for (int i = 0; i < argc; ++i) {
    const CanFrame f = ParseCanFrame(argv[i]);
    std::printf("%s  %s\n", FormatCanFrame(f).c_str(), DescribeCanFrame(f).c_str());
  }
  return 0;
}

double ParseNumber(std::string_view flag, const char* text) {
  char* end = nullptr;
  const double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || !std::isfinite(v) || v <= 0) {
    throw std::invalid_argument(std::string(flag) + ": '" + text + "' is not a positive number");
  }
  return v;
}

int CmdBudget(int argc, char** argv) {
  pdo::BudgetOptions o;
  for (int i = 0; i < argc; ++i) {
    const std::string_view flag = argv[i];
    if (i + 1 >= argc) UsageError(std::string(flag) + " needs a value");
    const double v = ParseNumber(flag, argv[++i]);
    if (flag == "--modules") o.num_modules = static_cast<int>(v);
    else if (flag == "--bitrate") o.bitrate_bps = v;
    else if (flag == "--rate") o.rate_hz = v;
    else if (flag == "--slow-divider") o.slow_divider = static_cast<int>(v);
    else UsageError("unknown option '" + std::string(flag) + "'");
  }
  const pdo::CyclicBudget b = pdo::ComputeCyclicBudget(o);
  std::printf("%d modules at %.0f Hz on %.0f bit/s (TPDO3/4 every %d SYNC):\n", o.num_modules,
              o.rate_hz, o.bitrate_bps, o.slow_divider);
  std::printf("  %.1f frames and %d bits per cycle (worst-case stuffing)\n", b.frames_per_cycle,
              b.bits_per_cycle);
  std::printf("  utilisation %.1f %%; bus-limited rate %.1f Hz; highest rate at %.0f %%: %.1f Hz\n",
              100 * b.utilisation, b.bus_limited_rate_hz, 100 * o.utilisation_limit, b.max_rate_hz);
  return 0;
}

// ---------------------------------------------------------------------------------------------
// demo

int failures = 0;

void Check(bool ok, const std::string& what) {
  std::printf("  [%s] %s\n", ok ? " ok " : "FAIL", what.c_str());
  if (!ok) ++failures;
}

v1::MetaMessage DemoCommand() {
  v1::MetaMessage m;
  auto* h = m.mutable_header();
  h->set_protocol_version(v1::PROTOCOL_VERSION_1);
  h->set_sequence(4711);
  h->set_host_tx_time_us(123456789);
  h->set_client_id(1);
  auto* c = m.mutable_command();
  c->set_position_rad(0.25f);
  c->set_velocity_rad_s(0.0f);
  c->set_command_lifetime_ms(250);
  auto* t = c->mutable_gains()->mutable_torque();
  t->set_kp(0.75f);
  t->set_kd(0.0524f);
  t->set_d_on_measurement(true);
  m.mutable_request()->set_feedback(true);
  return m;
}

v1::MetaMessage DemoReply() {
  v1::MetaMessage m;
  auto* h = m.mutable_header();
  h->set_protocol_version(v1::PROTOCOL_VERSION_1);
  h->set_sequence(17);
  h->set_ack_sequence(4711);
  h->set_host_tx_time_us(123456789);
  h->set_module_rx_time_us(5000123);
  h->set_module_tx_time_us(5000170);
  auto* f = m.mutable_feedback();
  f->set_position_rad(0.2481f);
  f->set_velocity_rad_s(0.12f);
  f->set_torque_nm(0.31f);
  f->set_deflection_rad(0.0388f);
  f->set_motor_current_a(0.12f);
  f->set_bus_voltage_v(47.9f);
  f->set_board_temperature_c(31.5f);
  f->set_winding_temperature_c(36.2f);
  auto* a = f->mutable_accelerometer_m_s2();
  a->set_x(0.05f);
  a->set_y(-0.12f);
  a->set_z(9.79f);
  auto* g = f->mutable_gyro_rad_s();
  g->set_x(0.001f);
  g->set_y(0.0f);
  g->set_z(-0.02f);
  auto* info = m.mutable_info();
  auto* id = info->mutable_identity();
  id->set_serial(0x5e000a17);
  id->set_mac(0x02534e4b0117);
  id->set_ipv4((127u << 24) | 17u);
  id->set_type(v1::MODULE_TYPE_BODY);
  info->mutable_proximal()->mutable_identity()->set_serial(0x5e000a03);
  info->mutable_proximal()->set_remote_port(v1::PORT_DISTAL);
  info->mutable_distal()->mutable_identity()->set_serial(0x5e000a2c);
  info->mutable_distal()->set_remote_port(v1::PORT_PROXIMAL);
  info->set_firmware_version("snake-fw 0.1.0");
  return m;
}

void DemoFramings() {
  std::printf("\n1. Meta-message round trips (one payload, three framings, parsed byte by byte)\n");
  for (const v1::MetaMessage& m : {DemoCommand(), DemoReply()}) {
    const std::vector<uint8_t> payload = EncodeOrThrow(m);
    std::printf("  %s message: %zu payload bytes\n", m.has_command() ? "command" : "reply",
                payload.size());
    for (Framing framing : {Framing::kUdp, Framing::kTcp, Framing::kSerial}) {
      const std::vector<uint8_t> wire = Frame(framing, payload);
      int delivered = 0;
      bool equal = false;
      // Byte by byte, the way a serial port or a slow TCP stream delivers it.
      if (framing == Framing::kUdp) {
        v1::MetaMessage back;
        equal = DecodeMeta(wire, &back).ok() &&
                google::protobuf::util::MessageDifferencer::Equals(m, back);
        delivered = 1;
      } else {
        const auto check = [&](std::span<const uint8_t> p) {
          v1::MetaMessage back;
          equal = DecodeMeta(p, &back).ok() &&
                  google::protobuf::util::MessageDifferencer::Equals(m, back);
          ++delivered;
        };
        SerialFrameParser serial;
        DelimitedParser tcp;
        for (uint8_t b : wire) {
          const uint8_t* p = &b;
          const auto [result, next] = framing == Framing::kSerial ? serial.Consume(p, p + 1)
                                                                  : tcp.Consume(p, p + 1);
          (void)next;
          if (result == FrameResult::kComplete) {
            check(framing == Framing::kSerial ? serial.payload() : tcp.payload());
          }
        }
      }
      static constexpr const char* kNames[] = {"serial", "tcp", "udp"};
      Check(delivered == 1 && equal,
            std::string(kNames[static_cast<int>(framing)]) + ": " + std::to_string(wire.size()) +
                " bytes on the wire, decoded message identical to the one sent");
    }
  }
  // What a serial link does with garbage in front of a frame: drop it and resynchronise.
  std::vector<uint8_t> noisy = {0x13, 0x37, 0xff, 0x00};
  const std::vector<uint8_t> payload = EncodeOrThrow(DemoCommand());
  const std::vector<uint8_t> frame = Frame(Framing::kSerial, payload);
  noisy.insert(noisy.end(), frame.begin(), frame.end());
  int good = 0;
  SerialFrameParser parser;
  const uint8_t* p = noisy.data();
  const uint8_t* end = p + noisy.size();
  while (p != end) {
    const auto [result, next] = parser.Consume(p, end);
    p = next;
    if (result == FrameResult::kComplete) ++good;
  }
  Check(good == 1 && parser.stats().errors() == 1,
        "serial: 4 garbage bytes before a frame -> " + std::to_string(parser.stats().errors()) +
            " rejected frame, then " + std::to_string(good) + " good frame");
}

// A minimal broadcast medium for the demo: every frame reaches every node; time advances by
// each frame's exact duration on the wire.
struct DemoBus {
  double bitrate_bps = 1e6;
  double now_s = 0;
  uint64_t frames = 0;
  uint64_t bits = 0;
  void Transmit(const CanFrame& f) {
    const int b = ExactFrameBits(f);
    bits += static_cast<uint64_t>(b);
    ++frames;
    now_s += b / bitrate_bps;
  }
};

void DemoCanopen() {
  std::printf("\n2. CANopen against 16 in-process module state machines (LSS slave + SDO server),\n"
              "   on a simulated 1 Mbit/s bus (time = sum of exact frame bit times + timeouts)\n");
  constexpr int kModules = 16;
  constexpr uint32_t kVendor = 0x53454153;  // "SEAS": not a CiA-assigned vendor ID
  constexpr uint32_t kProduct = 0x00000001;
  constexpr uint32_t kRevision = 0x00010000;
  std::mt19937 rng(20261213);  // local seed: the demo prints the same numbers every run
  std::vector<uint32_t> serials(kModules);
  for (auto& s : serials) s = static_cast<uint32_t>(rng());

  struct Module {
    lss::Slave lss;
    od::Store dictionary;
    sdo::Server sdo;
    explicit Module(const lss::Identity& id)
        : lss(id, canopen::kUnconfiguredNodeId),
          dictionary(od::SnakeModuleEntries()),
          sdo(canopen::kUnconfiguredNodeId, &dictionary) {
      dictionary.SetNumber(od::kIdentity, 1, id.vendor_id);
      dictionary.SetNumber(od::kIdentity, 2, id.product_code);
      dictionary.SetNumber(od::kIdentity, 3, id.revision);
      dictionary.SetNumber(od::kIdentity, 4, id.serial);
      dictionary.SetString(od::kModuleInfo, 2, "snake-fw 0.1.0 (state machines of snake_protocol)");
    }
  };
  std::deque<Module> modules;
  for (uint32_t s : serials) modules.emplace_back(lss::Identity{kVendor, kProduct, kRevision, s});

  DemoBus bus;
  const auto to_slaves = [&](const CanFrame& f, std::vector<CanFrame>* replies) {
    bus.Transmit(f);
    for (auto& m : modules) {
      CanFrame r;
      if (m.lss.OnFrame(f, &r)) replies->push_back(r);
    }
    for (const auto& r : *replies) bus.Transmit(r);
  };

  // Fastscan: vendor, product and revision are known for this product line, so each module
  // costs 3 one-step checks plus a 32-step scan of its serial number.
  lss::FastscanMaster::Options fo;
  fo.response_timeout_s = 0.002;
  fo.known = {kVendor, kProduct, kRevision, std::nullopt};
  std::vector<lss::Identity> found;
  int requests = 0;
  const double scan_start = bus.now_s;
  for (int round = 0; round <= kModules; ++round) {
    lss::FastscanMaster master(fo);
    CanFrame out;
    auto step = master.Start(bus.now_s, &out);
    while (step.result == lss::FastscanMaster::Result::kRunning) {
      const double sent_s = bus.now_s;
      if (step.send) {
        std::vector<CanFrame> replies;
        to_slaves(out, &replies);
        for (const auto& r : replies) master.OnFrame(r, bus.now_s, &out);
      }
      // The master waits out the whole response window (see FastscanMaster::OnFrame).
      bus.now_s = std::max(bus.now_s, sent_s + fo.response_timeout_s);
      step = master.Poll(bus.now_s, &out);
    }
    requests += master.requests_sent();
    if (step.result != lss::FastscanMaster::Result::kFound) break;
    found.push_back(master.identity());
    // The found module is in LSS configuration mode: give it the next node-ID and store it.
    std::vector<CanFrame> replies;
    to_slaves(lss::ConfigureNodeId(static_cast<uint8_t>(found.size())), &replies);
    replies.clear();
    to_slaves(lss::StoreConfiguration(), &replies);
    replies.clear();
    to_slaves(lss::SwitchGlobal(lss::Mode::kWaiting), &replies);
  }
  const double scan_s = bus.now_s - scan_start;
  std::vector<uint32_t> found_serials;
  for (const auto& id : found) found_serials.push_back(id.serial);
  std::vector<uint32_t> sorted = serials;
  std::sort(sorted.begin(), sorted.end());
  Check(found_serials == sorted,
        "LSS fastscan found all " + std::to_string(found.size()) + " modules (in identity order, "
        "as LSS does), " + std::to_string(requests) + " requests, " +
            std::to_string(static_cast<int>(scan_s * 1000)) + " ms simulated with 2 ms timeouts");

  // NMT reset communication: every module takes its new node-ID.
  bus.Transmit(canopen::EncodeNmt(canopen::NmtCommand::kResetCommunication, 0));
  for (auto& m : modules) {
    m.lss.ApplyPendingNodeId();
    m.sdo.set_node_id(m.lss.active_node_id());
  }

  // SDO: read every module's identity serial (expedited) and firmware string (segmented).
  int verified = 0;
  int segmented_bytes = 0;
  const double sdo_start = bus.now_s;
  for (uint8_t node = 1; node <= found.size(); ++node) {
    for (const auto& [index, sub] : {std::pair<uint16_t, uint8_t>{od::kIdentity, 4},
                                     std::pair<uint16_t, uint8_t>{od::kModuleInfo, 2}}) {
      sdo::Client client;
      CanFrame out;
      client.StartUpload(node, index, sub, bus.now_s, &out);
      bool send = true;
      while (client.state() == sdo::Client::State::kBusy && send) {
        bus.Transmit(out);
        send = false;
        for (auto& m : modules) {
          CanFrame reply;
          if (m.sdo.OnFrame(out, bus.now_s, &reply)) {
            bus.Transmit(reply);
            const auto step = client.OnFrame(reply, bus.now_s, &out);
            send = step.send;
          }
        }
      }
      if (client.state() != sdo::Client::State::kDone) continue;
      if (index == od::kIdentity) {
        const auto data = client.data();
        const uint32_t serial = data.size() == 4 ? LoadLe32(data.data()) : 0;
        if (serial == found[node - 1].serial) ++verified;
      } else {
        segmented_bytes += static_cast<int>(client.data().size());
      }
    }
  }
  Check(verified == static_cast<int>(found.size()),
        "SDO upload of 0x1018:4 (expedited) from node-IDs 1.." + std::to_string(found.size()) +
            " matches each module's LSS serial");
  Check(segmented_bytes > 0, "SDO segmented upload of 0x2000:2 (firmware string): " +
                                 std::to_string(segmented_bytes) + " bytes from 16 modules, " +
                                 std::to_string(static_cast<int>((bus.now_s - sdo_start) * 1000)) +
                                 " ms simulated");
  std::printf("  bus: %llu frames, %llu bits\n", static_cast<unsigned long long>(bus.frames),
              static_cast<unsigned long long>(bus.bits));
}

void DemoPdo() {
  std::printf("\n3. Cyclic PDOs (fixed mapping, protocol/CAN.md)\n");
  pdo::CyclicCommand c;
  c.position_rad = 0.25f;
  c.velocity_rad_s = 0.5f;
  c.sequence = 42;
  CanFrame f;
  pdo::EncodeCommand(3, c, &f);
  std::printf("  %s  %s\n", FormatCanFrame(f).c_str(), DescribeCanFrame(f).c_str());
  pdo::MotionFeedback m;
  m.position_rad = 0.2481f;
  m.velocity_rad_s = 0.12f;
  m.torque_Nm = 0.31f;
  m.ack_sequence = 42;
  pdo::EncodeMotion(3, m, &f);
  std::printf("  %s  %s\n", FormatCanFrame(f).c_str(), DescribeCanFrame(f).c_str());
  pdo::ImuFeedback imu;
  imu.accel_m_s2 = {0.05f, -0.12f, 9.79f};
  imu.gyro_rad_s = {0.001f, 0.0f, -0.02f};
  pdo::EncodeImu(3, imu, &f);
  std::printf("  %s  %s\n", FormatCanFrame(f).c_str(), DescribeCanFrame(f).c_str());
  const pdo::CyclicBudget b = pdo::ComputeCyclicBudget({});
  char line[200];
  std::snprintf(line, sizeof line,
                "16 modules at 100 Hz on 1 Mbit/s: %d bits per cycle, %.1f %% of the bus "
                "(worst-case stuffing); highest rate at 75 %%: %.0f Hz",
                b.bits_per_cycle, 100 * b.utilisation, b.max_rate_hz);
  Check(b.utilisation <= 0.75, line);
}

int CmdDemo() {
  const double t0 = NowSeconds();
  std::printf("snaked protocol demo: the protocol layer on its own.\n");
  DemoFramings();
  DemoCanopen();
  DemoPdo();
  std::printf("\nThese are the protocol's state machines on their own; the module emulator\n"
              "(snake-sim) serves the same protocol on real sockets.\n");
  std::printf("\n%s: %d check(s) failed; %.0f ms wall time\n", failures ? "FAILED" : "OK",
              failures, (NowSeconds() - t0) * 1000);
  return failures ? 1 : 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc < 2) UsageError("missing command");
    const std::string_view cmd = argv[1];
    if (cmd == "-h" || cmd == "--help" || cmd == "help") {
      std::printf("%s", kUsage);
      return 0;
    }
    if (cmd == "demo") return CmdDemo();
    if (cmd == "decode-can") return CmdDecodeCan(argc - 2, argv + 2);
    if (cmd == "budget") return CmdBudget(argc - 2, argv + 2);
    if (cmd == "decode" || cmd == "encode") {
      if (argc != 4) UsageError(std::string(cmd) + " needs a framing and one argument");
      const Framing framing = ParseFraming(argv[2]);
      return cmd == "decode" ? CmdDecode(framing, argv[3]) : CmdEncode(framing, argv[3]);
    }
    UsageError("unknown command '" + std::string(cmd) + "'");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-wire: %s\n", e.what());
    return 2;
  }
}
