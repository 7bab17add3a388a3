// snake-chain: the drivers on their own, against a running snake-sim or real modules:
// discovers a chain, numbers it in physical order from the neighbour links, checks it against
// its manifest (accepting differences only with --accept), and optionally runs the cyclic
// group I/O for a while, moving one joint. Over CAN (SocketCAN) the numbering is the LSS one:
// fastscan, neighbour entries by SDO, node-IDs in physical order, stored and verified.
//
//   snake-chain (--udp RANGE | --group ADDRESS | --tcp RANGE | --serial DEVICE [--baud B] |
//                --can IFACE [--bitrate BPS] [--lss-known VENDOR:PRODUCT:REVISION] [--lss-window-ms W])
//               [--modules N] [--port P] [--discovery-port P] [--manifest FILE [--accept]]
//               [--cycle-hz R --cycle-s S [--move INDEX:RAD]]
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <cstdlib>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "snake/drivers/can_autonumber.h"
#include "snake/drivers/can_group.h"
#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"
#include "snake/drivers/socketcan_bus.h"
#include "snake/drivers/tcp_link.h"

namespace {

using namespace snake::drivers;

constexpr const char* kUsage =
    "usage: snake-chain (--udp RANGE | --group ADDRESS | --tcp RANGE | --serial DEVICE [--baud B] |\n"
    "                    --can IFACE [--bitrate BPS] [--lss-known V:P:R] [--lss-window-ms W])\n"
    "                   [--modules N] [--port P] [--discovery-port P] [--manifest FILE [--accept]]\n"
    "                   [--cycle-hz R --cycle-s S [--move INDEX:RAD]]\n"
    "  RANGE: 127.0.0.10-25 or 10.0.0.5-10.0.0.20 (':port' optional)\n"
    "  --tcp: a stream per module address; --port defaults to 7102 there (7100 for UDP)\n"
    "  --lss-known: the LSS identity words every module shares, in hex (e.g. 534e4b00:1:10000):\n"
    "               the fastscan then scans only the serial numbers\n"
    "  --lss-window-ms: the fastscan response window (default 2, for a 1 Mbit/s bus); widen it\n"
    "               for slow modules or an emulator on a loaded host (answer timeouts scale with it)\n";

struct Options {
  std::string udp_range, group, tcp_range, serial, can;
  unsigned baud = 1000000;
  double bitrate_bps = 1e6;
  double lss_window_ms = 2;
  std::array<std::optional<uint32_t>, 4> lss_known{};
  int modules = 0;
  std::optional<uint16_t> port;  // default 7100 (UDP) or 7102 (TCP)
  uint16_t discovery_port = 7101;
  std::string manifest;
  bool accept = false;
  double cycle_hz = 0, cycle_s = 0;
  int move_index = -1;
  double move_rad = 0;
};

// "534e4b00:1:10000": vendor, product and revision in hex.
std::array<std::optional<uint32_t>, 4> LssKnown(const std::string& text) {
  std::array<std::optional<uint32_t>, 4> out{};
  size_t start = 0;
  for (int k = 0; k < 3; ++k) {
    const size_t end = k < 2 ? text.find(':', start) : text.size();
    const std::string word = end == std::string::npos ? std::string() : text.substr(start, end - start);
    char* stop = nullptr;
    const unsigned long v = word.empty() ? 0 : std::strtoul(word.c_str(), &stop, 16);
    if (word.empty() || *stop != '\0' || word.size() > 8 || word[0] == '-' || word[0] == '+') {
      throw std::invalid_argument("--lss-known: '" + text + "' is not VENDOR:PRODUCT:REVISION in hex (word " +
                                  std::to_string(k + 1) + " is bad)");
    }
    out[static_cast<size_t>(k)] = static_cast<uint32_t>(v);
    start = end + 1;
  }
  return out;
}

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
    else if (a == "--tcp") o.tcp_range = v;
    else if (a == "--serial") o.serial = v;
    else if (a == "--baud") o.baud = static_cast<unsigned>(Number(a, v, 1200, 12e6));
    else if (a == "--can") o.can = v;
    else if (a == "--bitrate") o.bitrate_bps = Number(a, v, 10e3, 1e6);
    else if (a == "--lss-known") o.lss_known = LssKnown(v);
    else if (a == "--lss-window-ms") o.lss_window_ms = Number(a, v, 0.5, 100);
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
  const int transports =
      !o.udp_range.empty() + !o.group.empty() + !o.tcp_range.empty() + !o.serial.empty() + !o.can.empty();
  if (transports != 1) throw std::invalid_argument("give exactly one of --udp, --group, --tcp, --serial and --can");
  if ((o.cycle_hz > 0) != (o.cycle_s > 0)) throw std::invalid_argument("--cycle-hz and --cycle-s go together");
  return o;
}

const char* TypeName(uint8_t t) { return t == 1 ? "head" : t == 3 ? "tail" : t == 2 ? "body" : "?"; }

void PrintOrder(const Registry& registry, const ChainOrder& order) {
  std::printf("physical order from the neighbour links (index 0 = head end):\n");
  std::printf("  %-5s %-9s %-5s %-20s %s\n", "index", "serial", "type", "address", "firmware");
  for (const ModuleRecord* m : registry.Ordered()) {
    std::printf("  %-5d %08x  %-5s %-20s %s\n", m->chain_index, m->identity.serial, TypeName(m->identity.type),
                m->address_text.c_str(), m->firmware.c_str());
  }
  for (const OrderIssue& i : order.issues) std::printf("  warning: %s\n", i.message.c_str());
}

// 0 when the chain may be armed, else the exit status.
int CheckAgainstManifest(const Options& o, Registry& registry, const std::string& transport) {
  if (o.manifest.empty()) return 0;
  if (o.accept) {
    AcceptManifest(registry, o.manifest, "main", transport);
    std::printf("manifest %s: accepted the current numbering\n", o.manifest.c_str());
    return 0;
  }
  const ManifestCheck c = CheckManifest(registry, o.manifest, "main", transport);
  std::printf("manifest: %s\n", c.message.c_str());
  if (!c.may_arm()) {
    std::printf("the chain differs from its manifest: not armed. Run again with --accept to accept it.\n");
    return 3;
  }
  return 0;
}

void RunCycles(const Options& o, GroupIo& group) {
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
  int64_t p50 = 0, p99 = 0, max = 0;
  for (int i = 0; i < group.size(); ++i) {
    const LatencyHistogram& h = group.link_stats(i).round_trip;
    p50 = std::max(p50, h.QuantileNs(0.5));
    p99 = std::max(p99, h.QuantileNs(0.99));
    max = std::max(max, h.max_ns());
  }
  std::printf("group cycles over %s: %lld at %.0f Hz: %lld ok, %lld partial, %.3f %% of feedback missed\n",
              group.name().c_str(), static_cast<long long>(cycles), o.cycle_hz, static_cast<long long>(ok),
              static_cast<long long>(partial),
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

int RunMeta(const Options& o) {
  std::unique_ptr<MetaLink> link;
  DiscoveryOptions d;
  d.expected_count = o.modules;
  d.module_port = o.port.value_or(o.tcp_range.empty() ? 7100 : 7102);
  d.discovery_port = o.discovery_port;
  d.groups.clear();
  std::string transport = "udp";
  if (!o.serial.empty()) {
    link = std::make_unique<SerialLink>(SerialLink::Options{o.serial, o.baud});
    transport = "serial";
  } else if (!o.tcp_range.empty()) {
    link = std::make_unique<TcpLink>();
    d.addresses = {ParseAddressRange(o.tcp_range)};  // TCP has no multicast
    transport = "tcp";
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
  PrintOrder(registry, numbered.order);
  if (const int status = CheckAgainstManifest(o, registry, transport); status != 0) {
    return status;
  }
  if (o.cycle_hz > 0) {
    MetaGroup group(link.get(), MetaGroup::MembersFrom(registry));
    RunCycles(o, group);
  }
  return 0;
}

int RunCan(const Options& o) {
  SocketCanBus::Options so;
  so.interface = o.can;
  SocketCanBus bus(so);
  CanopenMaster master(bus, MonotonicClock::Instance());
  Registry registry;
  CanAutonumber::Options ao;
  ao.expected_count = o.modules;
  ao.lss.known = o.lss_known;
  // Confirmed services and boot-ups get the same slack as the window (the defaults for 2 ms).
  const double scale = o.lss_window_ms / 2;
  ao.lss.fastscan_window_s = o.lss_window_ms * 1e-3;
  ao.lss.response_timeout_s = 0.01 * scale;
  ao.boot_wait_s *= scale;
  ao.fastscan_retries = 4;
  ao.sdo_retries = 3;
  master.set_sdo_timeout(master.sdo_timeout_s() * scale);
  CanAutonumber numbering(master, registry, ao);
  const AutonumberReport r = numbering.Run();
  std::printf("CAN on %s: %d configured and %d unconfigured modules found, %d LSS requests, %llu SDO transfers, "
              "%.0f ms\n", bus.name().c_str(), r.found_configured, r.found_by_fastscan, r.lss_requests,
              static_cast<unsigned long long>(r.sdo_transfers), r.duration_s * 1e3);
  if (!r.ok) {
    std::printf("the chain cannot be numbered:\n%s", r.Summary().c_str());
    return 1;
  }
  std::printf("node-IDs %s in physical order%s\n", r.renumbered ? "assigned, stored and verified" : "verified",
              r.renumbered ? "" : " (already numbered)");
  PrintOrder(registry, r.order);
  if (const int status = CheckAgainstManifest(o, registry, "can"); status != 0) return status;
  if (o.cycle_hz > 0) {
    CanGroup::Options go;
    go.node_ids = r.node_ids();
    go.bitrate_bps = o.bitrate_bps;
    go.rate_hz = o.cycle_hz;  // refused, naming the highest rate that fits, above 75 % of the bus
    CanGroup group(master, go);
    group.Start();
    RunCycles(o, group);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Options o = Parse(argc, argv);
    return o.can.empty() ? RunMeta(o) : RunCan(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-chain: %s\n%s", e.what(), kUsage);
    return 2;
  }
}
