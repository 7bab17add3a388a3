// snake-chain: the drivers on their own, against a running snake-sim or real modules:
// discovers a chain, numbers it in physical order from the neighbour links, checks it against
// its manifest (accepting differences only with --accept), and optionally runs the cyclic
// group I/O for a while, moving one joint.
//
//   snake-chain (--udp RANGE | --group ADDRESS | --serial DEVICE [--baud B]) [--modules N]
//               [--port P] [--discovery-port P] [--manifest FILE [--accept]]
//               [--cycle-hz R --cycle-s S [--move INDEX:RAD]]
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"

namespace {

using namespace snake::drivers;

constexpr const char* kUsage =
    "usage: snake-chain (--udp RANGE | --group ADDRESS | --serial DEVICE [--baud B]) [--modules N]\n"
    "                   [--port P] [--discovery-port P] [--manifest FILE [--accept]]\n"
    "                   [--cycle-hz R --cycle-s S [--move INDEX:RAD]]\n"
    "  RANGE: 127.0.0.10-25 or 10.0.0.5-10.0.0.20 (':port' optional)\n";

struct Options {
  std::string udp_range, group, serial;
  unsigned baud = 1000000;
  int modules = 0;
  uint16_t port = 7100, discovery_port = 7101;
  std::string manifest;
  bool accept = false;
  double cycle_hz = 0, cycle_s = 0;
  int move_index = -1;
  double move_rad = 0;
};

double Number(const std::string& flag, const std::string& text, double lo, double hi) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !(v >= lo && v <= hi)) {
    throw std::invalid_argument(flag + ": '" + text + "' is not a number in [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "]");
  }
  return v;
}

Options Parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--accept") {
      o.accept = true;
      continue;
    }
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      std::exit(0);
    }
    if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
    const std::string v = argv[++i];
    if (a == "--udp") o.udp_range = v;
    else if (a == "--group") o.group = v;
    else if (a == "--serial") o.serial = v;
    else if (a == "--baud") o.baud = static_cast<unsigned>(Number(a, v, 1200, 12e6));
    else if (a == "--modules") o.modules = static_cast<int>(Number(a, v, 1, 64));
    else if (a == "--port") o.port = static_cast<uint16_t>(Number(a, v, 1, 65535));
    else if (a == "--discovery-port") o.discovery_port = static_cast<uint16_t>(Number(a, v, 1, 65535));
    else if (a == "--manifest") o.manifest = v;
    else if (a == "--cycle-hz") o.cycle_hz = Number(a, v, 1, 2000);
    else if (a == "--cycle-s") o.cycle_s = Number(a, v, 0.01, 3600);
    else if (a == "--move") {
      const size_t colon = v.find(':');
      if (colon == std::string::npos) throw std::invalid_argument("--move: '" + v + "' is not INDEX:RAD");
      o.move_index = static_cast<int>(Number("--move index", v.substr(0, colon), 0, 63));
      o.move_rad = Number("--move angle", v.substr(colon + 1), -3, 3);
    } else {
      throw std::invalid_argument("unknown option " + a);
    }
  }
  const int transports = !o.udp_range.empty() + !o.group.empty() + !o.serial.empty();
  if (transports != 1) throw std::invalid_argument("give exactly one of --udp, --group and --serial");
  if ((o.cycle_hz > 0) != (o.cycle_s > 0)) throw std::invalid_argument("--cycle-hz and --cycle-s go together");
  return o;
}

const char* TypeName(uint8_t t) { return t == 1 ? "head" : t == 3 ? "tail" : t == 2 ? "body" : "?"; }

int Run(const Options& o) {
  std::unique_ptr<MetaLink> link;
  DiscoveryOptions d;
  d.expected_count = o.modules;
  d.module_port = o.port;
  d.discovery_port = o.discovery_port;
  d.groups.clear();
  if (!o.serial.empty()) {
    link = std::make_unique<SerialLink>(SerialLink::Options{o.serial, o.baud});
  } else {
    UdpLink::Options lo;
    if (o.udp_range.rfind("127.", 0) == 0) lo.local_address = "127.0.0.1";
    link = std::make_unique<UdpLink>(lo);
    if (!o.udp_range.empty()) {
      d.addresses = {ParseAddressRange(o.udp_range)};
    } else {
      d.groups = {o.group};
    }
  }
  const DiscoveryResult found = Discover(*link, d);
  Registry registry;
  const RefreshResult numbered = RefreshRegistry(registry, found, o.modules);
  std::printf("discovered %zu modules over %s in %.0f ms (%d rounds)\n", found.modules.size(), link->name().c_str(),
              found.elapsed_s * 1e3, found.rounds);
  if (!numbered.order.complete()) {
    std::printf("the chain cannot be numbered:\n%s", found.Summary().c_str());
    return 1;
  }
  std::printf("physical order from the neighbour links (index 0 = head end):\n");
  std::printf("  %-5s %-9s %-5s %-20s %s\n", "index", "serial", "type", "address", "firmware");
  for (const ModuleRecord* m : registry.Ordered()) {
    std::printf("  %-5d %08x  %-5s %-20s %s\n", m->chain_index, m->identity.serial, TypeName(m->identity.type),
                m->address_text.c_str(), m->firmware.c_str());
  }
  for (const OrderIssue& i : numbered.order.issues) std::printf("  warning: %s\n", i.message.c_str());

  if (!o.manifest.empty()) {
    const std::string transport = o.serial.empty() ? "udp" : "serial";
    if (o.accept) {
      AcceptManifest(registry, o.manifest, "main", transport);
      std::printf("manifest %s: accepted the current numbering\n", o.manifest.c_str());
    } else {
      const ManifestCheck c = CheckManifest(registry, o.manifest, "main", transport);
      std::printf("manifest: %s\n", c.message.c_str());
      if (!c.may_arm()) {
        std::printf("the chain differs from its manifest: not armed. Run again with --accept to accept it.\n");
        return 3;
      }
    }
  }

  if (o.cycle_hz > 0) {
    MetaGroup group(link.get(), MetaGroup::MembersFrom(registry));
    const size_t n = static_cast<size_t>(group.size());
    std::vector<JointCommand> commands(n);
    std::vector<JointFeedback> feedback(n);
    const auto period = static_cast<int64_t>(1e9 / o.cycle_hz);
    const auto cycles = static_cast<int64_t>(o.cycle_s * o.cycle_hz);
    int64_t ok = 0, partial = 0, missed = 0;
    int64_t next = MonotonicClock::Instance().NowNs();
    for (int64_t c = 0; c < cycles; ++c) {
      MonotonicClock::Instance().SleepUntilNs(next);
      const int64_t now = MonotonicClock::Instance().NowNs();
      for (size_t i = 0; i < n; ++i) {
        commands[i] = JointCommand{};
        commands[i].position_rad = static_cast<int>(i) == o.move_index ? static_cast<float>(o.move_rad) : 0.0f;
        commands[i].expires_ns = now + 5 * period;
      }
      const CycleResult r = group.Cycle(commands, now + period * 8 / 10, feedback);
      ok += r.status == CycleStatus::kOk;
      partial += r.status == CycleStatus::kPartial;
      missed += r.missing;
      next += period;
    }
    LatencyHistogram worst;
    int64_t p50 = 0, p99 = 0, max = 0;
    for (int i = 0; i < group.size(); ++i) {
      const LatencyHistogram& h = group.link_stats(i).round_trip;
      p50 = std::max(p50, h.QuantileNs(0.5));
      p99 = std::max(p99, h.QuantileNs(0.99));
      max = std::max(max, h.max_ns());
    }
    std::printf("group cycles: %lld at %.0f Hz: %lld ok, %lld partial, %.3f %% of feedback missed\n",
                static_cast<long long>(cycles), o.cycle_hz, static_cast<long long>(ok), static_cast<long long>(partial),
                100.0 * static_cast<double>(missed) / (static_cast<double>(cycles) * static_cast<double>(n)));
    std::printf("round trip, worst module: p50 %.0f us, p99 %.0f us, max %.0f us\n", static_cast<double>(p50) * 1e-3,
                static_cast<double>(p99) * 1e-3, static_cast<double>(max) * 1e-3);
    if (o.move_index >= 0 && o.move_index < group.size()) {
      const JointFeedback& f = feedback[static_cast<size_t>(o.move_index)];
      std::printf("module %d commanded to %.3f rad: feedback position %.3f rad, torque %.3f N*m, winding %.1f C\n",
                  o.move_index, o.move_rad, static_cast<double>(f.position_rad), static_cast<double>(f.torque_Nm),
                  static_cast<double>(f.winding_temperature_C));
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return Run(Parse(argc, argv));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-chain: %s\n%s", e.what(), kUsage);
    return 2;
  }
}
