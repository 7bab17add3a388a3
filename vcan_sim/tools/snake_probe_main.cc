// snake-probe: talks to a running snake-sim (or real modules) with the protocol codecs alone,
// on every transport it serves, and prints what it finds. It is the client half of the README's
// demo until snaked exists; it is not the daemon (no registry, no autonumbering, no control loop).
//
//   snake-probe --modules 16 [--first-address 127.0.0.10] [--udp-port 7100]
//               [--discovery-port 7101] [--tcp-port 7102] [--serial LINK] [--can-hub PATH]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "snake/common/bytes.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/lss.h"
#include "snake/protocol/meta_codec.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/protocol/sdo.h"
#include "snake/vcan_sim/clients.h"
#include "snake/vcan_sim/transports.h"

namespace {

using namespace snake;
using namespace snake::vcan_sim::clients;

int failures = 0;

void Check(bool ok, const std::string& what) {
  std::printf("  [%s] %s\n", ok ? " ok " : "FAIL", what.c_str());
  if (!ok) ++failures;
}

Bytes Payload(const std::string& text) {
  Bytes out(protocol::kMaxMetaBytes);
  const protocol::MetaResult r = protocol::EncodeMeta(protocol::ParseMetaText(text), out);
  if (!r.ok()) throw std::invalid_argument("bad request: " + r.ToString());
  out.resize(r.size);
  return out;
}

bool Decode(const Bytes& b, v1::MetaMessage* m) { return !b.empty() && protocol::DecodeMeta(b, m).ok(); }

struct Options {
  int modules = 16;
  std::string first_address = "127.0.0.10";
  uint16_t udp_port = 7100;
  uint16_t discovery_port = 7101;
  uint16_t tcp_port = 7102;
  std::string group = "239.255.83.78";
  std::string serial;
  std::string can_hub;
};

struct Found {
  uint32_t ip = 0;
  v1::Info info;
};

std::string Hex32(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

const char* TypeName(v1::ModuleType t) {
  switch (t) {
    case v1::MODULE_TYPE_HEAD: return "head";
    case v1::MODULE_TYPE_TAIL: return "tail";
    case v1::MODULE_TYPE_BODY: return "body";
    default: return "?";
  }
}

std::map<uint32_t, Found> DiscoverUdp(const Options& o, UdpClient& udp) {
  std::map<uint32_t, Found> found;  // by serial
  udp.Send(o.group, o.discovery_port, Payload("header { sequence: 1 } request { info: true }"));
  for (;;) {
    uint32_t from = 0;
    const Bytes b = udp.Receive(300, &from);
    if (b.empty()) break;
    v1::MetaMessage m;
    if (Decode(b, &m) && m.has_info()) found[m.info().identity().serial()] = {from, m.info()};
  }
  return found;
}

void Udp(const Options& o, std::map<uint32_t, Found>* modules) {
  std::printf("\nUDP: discovery by multicast (%s:%u), then one request per module\n", o.group.c_str(),
              o.discovery_port);
  UdpClient udp;
  *modules = DiscoverUdp(o, udp);
  Check(static_cast<int>(modules->size()) == o.modules,
        std::to_string(modules->size()) + " of " + std::to_string(o.modules) + " modules answered the discovery request");
  std::printf("  %-15s %-9s %-5s %-9s %-9s %s\n", "address", "serial", "type", "proximal", "distal", "firmware");
  for (const auto& [serial, f] : *modules) {
    const auto neighbour = [](const v1::Info& i, bool proximal) {
      const bool has = proximal ? i.has_proximal() : i.has_distal();
      return has ? Hex32((proximal ? i.proximal() : i.distal()).identity().serial()) : std::string("-");
    };
    std::printf("  %-15s %08x  %-5s %-9s %-9s %s\n", Dotted(f.ip).c_str(), serial,
                TypeName(f.info.identity().type()), neighbour(f.info, true).c_str(),
                neighbour(f.info, false).c_str(), f.info.firmware_version().c_str());
  }
  // Each module's IMU at rest: gravity.
  int gravity_ok = 0;
  for (const auto& [serial, f] : *modules) {
    udp.Send(Dotted(f.ip), o.udp_port, Payload("request { feedback: true }"));
    v1::MetaMessage m;
    if (Decode(udp.Receive(500), &m) && m.feedback().has_accelerometer_m_s2()) {
      const auto& a = m.feedback().accelerometer_m_s2();
      const double g = std::sqrt(static_cast<double>(a.x() * a.x() + a.y() * a.y() + a.z() * a.z()));
      gravity_ok += std::abs(g - 9.81) < 1.5;
    }
  }
  Check(gravity_ok == static_cast<int>(modules->size()),
        "every module's accelerometer reads gravity at rest (" + std::to_string(gravity_ok) + " of " +
            std::to_string(modules->size()) + ")");
  // A closed-loop command: the head module moves to 0.3 rad under its own firmware.
  const auto head = std::find_if(modules->begin(), modules->end(), [](const auto& kv) {
    return kv.second.info.identity().type() == v1::MODULE_TYPE_HEAD;
  });
  if (head == modules->end()) {
    Check(false, "a head module among the modules found");
    return;
  }
  const std::string ip = Dotted(head->second.ip);
  std::printf("  head module %08x at %s: position command 0.3 rad (refreshed at 50 Hz), feedback:\n",
              head->first, ip.c_str());
  double last = 0;
  for (int k = 0; k <= 50; ++k) {
    udp.Send(ip, o.udp_port,
             Payload("header { client_id: 7 sequence: " + std::to_string(100 + k) +
                     " } command { position_rad: 0.3 velocity_rad_s: 0 } request { feedback: true }"));
    v1::MetaMessage m;
    if (Decode(udp.Receive(200), &m)) {
      last = m.feedback().position_rad();
      if (k % 10 == 0) {
        std::printf("    t=%4d ms  position %.3f rad  torque %+.3f N*m  winding %.1f C\n", k * 20, last,
                    static_cast<double>(m.feedback().torque_nm()), static_cast<double>(m.feedback().winding_temperature_c()));
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  Check(std::abs(last - 0.3) < 0.05, "the joint reached the commanded 0.3 rad (now " + std::to_string(last).substr(0, 5) + ")");
  udp.Send(ip, o.udp_port, Payload("header { client_id: 7 } command { torque_nm: nan position_rad: nan velocity_rad_s: nan }"));
}

void Tcp(const Options& o, const std::map<uint32_t, Found>& modules) {
  std::printf("\nTCP: delimited request to every module\n");
  int ok = 0;
  for (const auto& [serial, f] : modules) {
    TcpClient tcp(Dotted(f.ip), o.tcp_port);
    if (!tcp.connected() || !tcp.Send(Payload("request { info: true }"))) continue;
    v1::MetaMessage m;
    if (Decode(tcp.Receive(1000), &m) && m.info().identity().serial() == serial) ++ok;
  }
  Check(ok == static_cast<int>(modules.size()), std::to_string(ok) + " modules answered over TCP");
}

void Serial(const Options& o) {
  std::printf("\nSerial: broadcast info request on %s (reaches the chain through the tail)\n", o.serial.c_str());
  SerialClient serial(o.serial);
  if (!serial.ok()) {
    Check(false, "open " + o.serial);
    return;
  }
  serial.Send(Payload("header { sequence: 5 destination_serial: 0xffffffff } request { info: true }"));
  std::set<uint32_t> serials;
  int max_hops = 0;
  for (int i = 0; i < 100 && static_cast<int>(serials.size()) < o.modules; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    for (const Bytes& b : serial.Receive()) {
      v1::MetaMessage m;
      if (Decode(b, &m)) {
        serials.insert(m.header().source_serial());
        max_hops = std::max(max_hops, static_cast<int>(m.header().hops()));
      }
    }
  }
  Check(static_cast<int>(serials.size()) == o.modules,
        std::to_string(serials.size()) + " modules answered over the serial chain (farthest reply: " +
            std::to_string(max_hops) + " hops)");
}

void Can(const Options& o, const std::map<uint32_t, Found>& modules) {
  std::printf("\nCAN: LSS fastscan through the hub %s, node-IDs 1..N, then SDO reads of 0x1018:4\n",
              o.can_hub.c_str());
  vcan_sim::UnixCanClient bus(o.can_hub);
  std::vector<drivers::CanRxFrame> rx(256);
  const auto drain = [&](auto on_frame) {
    for (;;) {
      const size_t n = bus.Poll(rx);
      for (size_t i = 0; i < n; ++i) on_frame(rx[i].frame);
      if (n < rx.size()) break;
    }
  };
  const auto now = [] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  };
  // Vendor, product and revision are known from the UDP info (one product line).
  protocol::lss::FastscanMaster::Options fo;
  fo.response_timeout_s = 0.004;
  if (!modules.empty()) {
    const auto& id = modules.begin()->second.info.identity();
    fo.known = {id.vendor_id(), id.product_code(), id.revision(), std::nullopt};
  }
  std::vector<uint32_t> found;
  const double t0 = now();
  // Real time over a socket hub: a reply can miss a 4 ms window when the machine is loaded, and a
  // missed reply ends a round without a module. Such a round is repeated with a doubled window
  // (at most twice), and the retries are reported.
  int retries = 0;
  for (int round = 0; round <= o.modules; ++round) {
    bool found_one = false;
    for (int attempt = 0; attempt < 3 && !found_one; ++attempt) {
      if (attempt > 0) ++retries;
      protocol::lss::FastscanMaster::Options ao = fo;
      ao.response_timeout_s = fo.response_timeout_s * (1 << attempt);
      protocol::lss::FastscanMaster master(ao);
      protocol::CanFrame out;
      auto step = master.Start(now(), &out);
      while (step.result == protocol::lss::FastscanMaster::Result::kRunning) {
        if (step.send) (void)bus.TrySend(out);
        std::this_thread::sleep_for(std::chrono::microseconds(500));
        drain([&](const protocol::CanFrame& f) { master.OnFrame(f, now(), &out); });
        step = master.Poll(now(), &out);
      }
      if (step.result != protocol::lss::FastscanMaster::Result::kFound) {
        // No module left unconfigured (the expected end) needs no retry once all are found.
        if (found.size() >= modules.size()) break;
        continue;
      }
      found_one = true;
      found.push_back(master.identity().serial);
      (void)bus.TrySend(protocol::lss::ConfigureNodeId(static_cast<uint8_t>(found.size())));
      (void)bus.TrySend(protocol::lss::SwitchGlobal(protocol::lss::Mode::kWaiting));
      std::this_thread::sleep_for(std::chrono::milliseconds(3));
      drain([](const protocol::CanFrame&) {});
    }
    if (!found_one) break;
  }
  const double scan_s = now() - t0;
  std::set<uint32_t> udp_serials;
  for (const auto& [serial, f] : modules) udp_serials.insert(serial);
  Check(std::set<uint32_t>(found.begin(), found.end()) == udp_serials,
        "fastscan found " + std::to_string(found.size()) + " modules, the same serials as UDP (" +
            std::to_string(static_cast<int>(scan_s * 1000)) + " ms wall time, real time over the hub, " +
            std::to_string(retries) + " rounds retried)");
  (void)bus.TrySend(protocol::canopen::EncodeNmt(protocol::canopen::NmtCommand::kResetCommunication, 0));
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  drain([](const protocol::CanFrame&) {});
  int verified = 0;
  for (uint8_t node = 1; node <= found.size(); ++node) {
    protocol::sdo::Client client;
    protocol::CanFrame out;
    client.StartUpload(node, protocol::od::kIdentity, 4, now(), &out);
    (void)bus.TrySend(out);
    while (client.state() == protocol::sdo::Client::State::kBusy) {
      std::this_thread::sleep_for(std::chrono::microseconds(300));
      drain([&](const protocol::CanFrame& f) {
        if (client.OnFrame(f, now(), &out).send) (void)bus.TrySend(out);
      });
      client.Poll(now(), &out);
    }
    if (client.state() == protocol::sdo::Client::State::kDone && client.data().size() == 4 &&
        LoadLe32(client.data().data()) == found[node - 1u]) {
      ++verified;
    }
  }
  Check(verified == static_cast<int>(found.size()),
        "SDO 0x1018:4 of node-IDs 1.." + std::to_string(found.size()) + " gives each module's serial");
}

uint16_t Port(const char* text) {
  const long v = std::strtol(text, nullptr, 10);
  if (v < 1 || v > 65535) throw std::invalid_argument(std::string("port '") + text + "' is outside 1..65535");
  return static_cast<uint16_t>(v);
}

}  // namespace

int main(int argc, char** argv) {
  try {
    Options o;
    for (int i = 1; i < argc; ++i) {
      const std::string flag = argv[i];
      if (flag == "-h" || flag == "--help") {
        std::printf("usage: snake-probe [--modules N] [--first-address A] [--udp-port P] [--discovery-port P]\n"
                    "                   [--tcp-port P] [--group G] [--serial LINK] [--can-hub PATH]\n");
        return 0;
      }
      if (i + 1 >= argc) throw std::invalid_argument(flag + " needs a value");
      const char* v = argv[++i];
      if (flag == "--modules") o.modules = std::atoi(v);
      else if (flag == "--first-address") o.first_address = v;
      else if (flag == "--udp-port") o.udp_port = Port(v);
      else if (flag == "--discovery-port") o.discovery_port = Port(v);
      else if (flag == "--tcp-port") o.tcp_port = Port(v);
      else if (flag == "--group") o.group = v;
      else if (flag == "--serial") o.serial = v;
      else if (flag == "--can-hub") o.can_hub = v;
      else throw std::invalid_argument("unknown option '" + flag + "'");
    }
    std::map<uint32_t, Found> modules;
    Udp(o, &modules);
    Tcp(o, modules);
    if (!o.serial.empty()) Serial(o);
    if (!o.can_hub.empty()) Can(o, modules);
    std::printf("\nsnake-probe: %s (%d check(s) failed)\n", failures ? "FAILED" : "OK", failures);
    return failures ? 1 : 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-probe: %s\n", e.what());
    return 2;
  }
}
