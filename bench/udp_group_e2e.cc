// snake-udp-bench: the daemon side of the UDP (or TCP) benchmark, against modules in another
// process (snake-sim, or real modules). Discovers and numbers the chain, then runs the group
// cycle at a fixed rate and reports the round trip, missed feedback and period jitter.
//
//   snake-udp-bench --modules 16 --first-address 127.0.8.10 --port 27910 [--rate-hz 1000]
//                   [--duration-s 60] [--deadline-fraction 0.8] [--rt-priority 0]
//                   [--per-second 0|1] [--busy-poll 0|1] [--spin-us 0] [--transport udp|tcp]
// --transport tcp: a stream per module (drivers::TcpLink) to --port, the modules' TCP port.
#include <sched.h>
#include <sys/mman.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"
#include "snake/drivers/tcp_link.h"

namespace {

using namespace snake::drivers;

struct Options {
  int modules = 16;
  std::string first_address = "127.0.8.10";
  uint16_t port = 27910;
  double rate_hz = 1000;
  double duration_s = 60;
  double deadline_fraction = 0.8;
  int rt_priority = 0;
  bool per_second = false;  // one line per second: cycles with missed feedback
  bool busy_poll = false;   // MetaGroup::Options::busy_poll
  double spin_us = 0;       // sleep until this long before each cycle start, then spin
  bool tcp = false;         // TcpLink instead of UdpLink
};

[[noreturn]] void Usage(const std::string& why) {
  std::fprintf(stderr, "snake-udp-bench: %s\nusage: snake-udp-bench --modules N --first-address A --port P "
                       "[--rate-hz R] [--duration-s S] [--deadline-fraction F] [--rt-priority P] [--per-second 0|1] [--busy-poll 0|1] [--spin-us US] [--transport udp|tcp]\n", why.c_str());
  std::exit(2);
}

double Number(const char* flag, const char* text, double lo, double hi) {
  char* end = nullptr;
  const double v = std::strtod(text, &end);
  if (*end != '\0' || !(v >= lo && v <= hi)) {
    Usage(std::string(flag) + ": '" + text + "' is not a number in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  }
  return v;
}

Options Parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) Usage(a + " needs a value");
    const char* v = argv[++i];
    if (a == "--modules") o.modules = static_cast<int>(Number("--modules", v, 1, 64));
    else if (a == "--first-address") o.first_address = v;
    else if (a == "--port") o.port = static_cast<uint16_t>(Number("--port", v, 1, 65535));
    else if (a == "--rate-hz") o.rate_hz = Number("--rate-hz", v, 1, 10000);
    else if (a == "--duration-s") o.duration_s = Number("--duration-s", v, 0.1, 86400);
    else if (a == "--deadline-fraction") o.deadline_fraction = Number("--deadline-fraction", v, 0.05, 1);
    else if (a == "--rt-priority") o.rt_priority = static_cast<int>(Number("--rt-priority", v, 0, 99));
    else if (a == "--per-second") o.per_second = std::string(v) == "1";
    else if (a == "--busy-poll") o.busy_poll = std::string(v) == "1";
    else if (a == "--spin-us") o.spin_us = Number("--spin-us", v, 0, 10000);
    else if (a == "--transport") {
      if (std::string(v) != "udp" && std::string(v) != "tcp") Usage(std::string("--transport: '") + v + "' is neither udp nor tcp");
      o.tcp = std::string(v) == "tcp";
    }
    else Usage("unknown option " + a);
  }
  return o;
}

double Us(int64_t ns) { return static_cast<double>(ns) * 1e-3; }

}  // namespace

int main(int argc, char** argv) {
  const Options o = Parse(argc, argv);
  if (o.rt_priority > 0) {
    sched_param p{};
    p.sched_priority = o.rt_priority;
    if (sched_setscheduler(0, SCHED_FIFO, &p) != 0) std::fprintf(stderr, "warning: SCHED_FIFO: %s\n", std::strerror(errno));
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) std::fprintf(stderr, "warning: mlockall: %s\n", std::strerror(errno));
  }
  try {
    UdpLink::Options lo;
    lo.local_address = "127.0.0.1";
    std::unique_ptr<MetaLink> owned;
    if (o.tcp) {
      owned = std::make_unique<TcpLink>();
    } else {
      owned = std::make_unique<UdpLink>(lo);
    }
    MetaLink& link = *owned;
    DiscoveryOptions d;
    d.groups.clear();
    AddressRange r = ParseAddressRange(o.first_address);
    r.last_ipv4 = r.first_ipv4 + static_cast<uint32_t>(o.modules - 1);
    r.port = o.port;
    d.addresses = {r};
    d.expected_count = o.modules;
    const int64_t t0 = MonotonicClock::Instance().NowNs();
    const DiscoveryResult found = Discover(link, d);
    Registry registry;
    for (const ModuleRecord& m : found.modules) registry.Update(m);
    const ChainOrder order = registry.Number(o.modules);
    const int64_t t1 = MonotonicClock::Instance().NowNs();
    std::printf("discovery + autonumbering: %zu modules in %.1f ms (%d rounds), order %s\n", found.modules.size(),
                Us(t1 - t0) * 1e-3, found.rounds, order.complete() ? "complete" : "INCOMPLETE");
    if (!order.complete()) {
      std::fprintf(stderr, "%s", found.Summary().c_str());
      return 1;
    }

    MetaGroup::Options go;
    go.busy_poll = o.busy_poll;
    MetaGroup group(&link, MetaGroup::MembersFrom(registry), go);
    const size_t n = static_cast<size_t>(group.size());
    std::vector<JointCommand> commands(n);
    std::vector<JointFeedback> feedback(n);
    const auto period_ns = static_cast<int64_t>(1e9 / o.rate_hz);
    const auto deadline_ns = static_cast<int64_t>(static_cast<double>(period_ns) * o.deadline_fraction);
    const auto cycles = static_cast<int64_t>(o.duration_s * o.rate_hz);
    LatencyHistogram wake_error, cycle_time;
    int64_t missed = 0, partial = 0, not_ok = 0;
    int64_t next = MonotonicClock::Instance().NowNs() + period_ns;
    for (int64_t c = 0; c < cycles; ++c) {
      const auto spin_ns = static_cast<int64_t>(o.spin_us * 1e3);
      MonotonicClock::Instance().SleepUntilNs(next - spin_ns);
      while (MonotonicClock::Instance().NowNs() < next) {
      }
      const int64_t start = MonotonicClock::Instance().NowNs();
      wake_error.Record(start - next);
      for (JointCommand& cmd : commands) {
        cmd.torque_Nm = 0;  // a zero-torque command: exercises the command path, moves nothing
        cmd.expires_ns = start + 20 * period_ns;
      }
      const CycleResult res = group.Cycle(commands, start + deadline_ns, feedback);
      cycle_time.Record(res.finished_ns - res.started_ns);
      missed += res.missing;
      partial += res.status == CycleStatus::kPartial;
      not_ok += res.status != CycleStatus::kOk;
      if (o.per_second && res.missing > 0) {
        std::printf("  t=%.3f s: %d missing, cycle took %.0f us, woke %.0f us late\n", static_cast<double>(c) / o.rate_hz,
                    res.missing, Us(res.finished_ns - res.started_ns), Us(start - next));
      }
      next += period_ns;
      if (MonotonicClock::Instance().NowNs() > next + 10 * period_ns) next = MonotonicClock::Instance().NowNs();
    }
    LatencyHistogram all_rtt;  // merged: the per-module histograms share bin edges
    uint64_t late = 0, dup = 0, reboots = 0;
    int64_t worst_module_p99 = 0;
    for (int i = 0; i < group.size(); ++i) {
      const ModuleLinkStats& s = group.link_stats(i);
      late += s.late;
      dup += s.duplicates;
      reboots += s.reboots;
      worst_module_p99 = std::max(worst_module_p99, s.round_trip.QuantileNs(0.99));
    }
    // The merged median: the median of per-module medians is close, but report the exact one.
    std::vector<int64_t> p50s;
    for (int i = 0; i < group.size(); ++i) p50s.push_back(group.link_stats(i).round_trip.QuantileNs(0.5));
    std::sort(p50s.begin(), p50s.end());
    const double total = static_cast<double>(cycles) * static_cast<double>(n);
    std::printf("cycles: %lld at %.0f Hz (%.1f s), deadline %.0f us after each start\n", static_cast<long long>(cycles),
                o.rate_hz, o.duration_s, Us(deadline_ns));
    std::printf("feedback missed: %.4f %% (%lld of %.0f); cycles not ok: %.3f %% (partial %lld); late %llu, duplicate %llu, reboots %llu\n",
                100.0 * static_cast<double>(missed) / total, static_cast<long long>(missed), total,
                100.0 * static_cast<double>(not_ok) / static_cast<double>(cycles), static_cast<long long>(partial),
                static_cast<unsigned long long>(late), static_cast<unsigned long long>(dup),
                static_cast<unsigned long long>(reboots));
    std::printf("round trip per module: median of medians %.0f us (modules %.0f..%.0f us), worst module p99 %.0f us\n",
                Us(p50s[p50s.size() / 2]), Us(p50s.front()), Us(p50s.back()), Us(worst_module_p99));
    std::printf("whole cycle (send 16, collect 16): p50 %.0f us, p99 %.0f us, max %.0f us\n", Us(cycle_time.QuantileNs(0.5)),
                Us(cycle_time.QuantileNs(0.99)), Us(cycle_time.max_ns()));
    std::printf("wake-up error: p50 %.0f us, p99 %.0f us, max %.0f us\n", Us(wake_error.QuantileNs(0.5)),
                Us(wake_error.QuantileNs(0.99)), Us(wake_error.max_ns()));
    const bool pass = Us(p50s[p50s.size() / 2]) < 500 && static_cast<double>(missed) / total < 0.001;
    std::printf("targets (median round trip < 500 us, missed < 0.1 %%): %s\n", pass ? "met" : "NOT MET");
    return pass ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-udp-bench: %s\n", e.what());
    return 1;
  }
}
