// snake-sim: emulates a chain of SEA Snake modules on UDP, TCP, a serial pty and CAN (an
// in-process bus reached through a Unix-socket hub, or SocketCAN), with fault injection.
#include <signal.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <stdexcept>
#include <string>
#include <string_view>

#include "snake/protocol/can_decode.h"
#include "snake/vcan_sim/canopen_node.h"
#include "snake/vcan_sim/emulator.h"

namespace {

using snake::sim::v1::Scenario;

constexpr const char* kHelp = R"(usage: snake-sim [options]

Emulates a chain of SEA Snake modules (physics, firmware, sensors, faults) and serves them on
the transports asked for. Prints one status line per second; stops on SIGINT or SIGTERM.

Scenario
  --scenario FILE        protobuf text scenario (vcan_sim/proto/snake/sim/v1/scenario.proto;
                         examples in vcan_sim/README.md); the options below override it
  --modules N            modules in the chain, 1..64 (default 16)
  --seed S               seed for identities, noise and faults (default 1)
  --realtime             pace the 1 kHz ticks to the wall clock (default)
  --fast                 run as fast as possible (simulated time)
  --duration S           stop after S simulated seconds (default: run until stopped)
  --truth FILE           write the ground truth (every module's world pose, rates, joint
                         angle) as CSV every --truth-period seconds (default 0.01)
  --truth-period S
  --sensor-log FILE      write what the sensors read (joint encoder, accelerometer, gyro)
                         and the joint commands at the same period, in the estimators'
                         sensor log format (estimators/README.md), for snake-estimate
  --status-period S      seconds between status lines (default 1)
  --motor MODEL          voltage (default, DC motor with back-EMF) or thesis_a (Ch. 8 model)
  --spring K             spring constant in N*m/rad (default 8; App. B says 12)

Transports
  --udp [ADDRESS]        each module on its own address from ADDRESS (default 127.0.0.10,
                         shuffled), port --udp-port; discovery on --discovery-port
  --udp-port P           (default 7100)
  --address-blocks A,B,..  the chain's modules in consecutive blocks of these sizes (head
                         first), each on the next block of addresses, shuffled within it:
                         one snake spread over several chains (sizes add up to --modules)
  --discovery-port P     (default 7101)
  --io-busy-poll         the I/O thread spins instead of sleeping: answers in microseconds on
                         machines whose idle CPUs wake slowly (VMs); costs one core
  --tcp                  each module accepts TCP on its address, port --tcp-port
  --tcp-port P           (default 7102)
  --serial LINK          the serial chain on a pseudo-terminal, reachable through the tail
                         module; LINK becomes a symlink to the pty device
  --can-inprocess        modules on an in-process bit-timed CAN bus (only useful embedded)
  --can-hub PATH         modules on the bit-timed CAN bus, served on a Unix socket at PATH
                         (struct can_frame per packet)
  --can-socketcan IFACE  modules on a SocketCAN interface (e.g. vcan0)
  --bitrate BPS          simulated CAN bitrate (default 1000000)

Link faults (UDP, both directions)
  --loss P               packet loss probability 0..1
  --delay-ms D           one-way delay
  --jitter-ms J          extra uniform delay 0..J
  --duplicate P          duplication probability
  --reorder P            reordering probability

  -h, --help             this text
)";

[[noreturn]] void Usage(const std::string& what) {
  throw std::invalid_argument(what + " (see snake-sim --help)");
}

double Number(const std::string& flag, const char* text, double lo, double hi) {
  char* end = nullptr;
  const double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || !std::isfinite(v)) Usage(flag + ": '" + text + "' is not a number");
  if (v < lo || v > hi) {
    char range[96];
    std::snprintf(range, sizeof range, " is outside [%g, %g]", lo, hi);
    Usage(flag + ": " + text + range);
  }
  return v;
}

Scenario ParseArgs(int argc, char** argv) {
  Scenario s;
  // The scenario file comes first, whatever its position: flags override it.
  for (int i = 1; i < argc; ++i) {
    if (std::string_view(argv[i]) == "--scenario") {
      if (i + 1 >= argc) Usage("--scenario needs a file");
      s = snake::vcan_sim::LoadScenario(argv[i + 1]);
    }
  }
  auto* t = s.mutable_transports();
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    const auto value = [&]() -> const char* {
      if (i + 1 >= argc) Usage(flag + " needs a value");
      return argv[++i];
    };
    if (flag == "-h" || flag == "--help") {
      std::printf("%s", kHelp);
      std::exit(0);
    } else if (flag == "--scenario") {
      value();
    } else if (flag == "--modules") {
      s.set_modules(static_cast<uint32_t>(Number(flag, value(), 1, 64)));
    } else if (flag == "--seed") {
      s.set_seed(static_cast<uint64_t>(Number(flag, value(), 0, 1e15)));
    } else if (flag == "--realtime") {
      s.set_realtime(true);
    } else if (flag == "--fast") {
      s.set_realtime(false);
    } else if (flag == "--duration") {
      s.set_duration_s(Number(flag, value(), 0, 1e9));
    } else if (flag == "--truth") {
      s.set_truth_file(value());
    } else if (flag == "--sensor-log") {
      s.set_sensor_log_file(value());
    } else if (flag == "--truth-period") {
      s.set_truth_period_s(Number(flag, value(), 1e-3, 1e6));
    } else if (flag == "--status-period") {
      s.set_status_period_s(Number(flag, value(), 0.01, 1e6));
    } else if (flag == "--motor") {
      s.mutable_physics()->set_motor_model(value());
    } else if (flag == "--spring") {
      s.mutable_physics()->set_spring_constant_nm_per_rad(Number(flag, value(), 0.1, 100));
    } else if (flag == "--udp") {
      t->mutable_udp()->set_enabled(true);
      if (i + 1 < argc && argv[i + 1][0] != '-') t->mutable_udp()->set_first_address(argv[++i]);
    } else if (flag == "--address-blocks") {
      const std::string list = value();
      std::size_t at = 0;
      while (at <= list.size()) {
        const std::size_t comma = std::min(list.find(',', at), list.size());
        const std::string item = list.substr(at, comma - at);
        t->mutable_udp()->add_address_blocks(static_cast<uint32_t>(Number(flag, item.c_str(), 1, 64)));
        at = comma + 1;
      }
    } else if (flag == "--udp-port") {
      t->mutable_udp()->set_port(static_cast<uint32_t>(Number(flag, value(), 1, 65535)));
    } else if (flag == "--discovery-port") {
      t->mutable_udp()->set_discovery_port(static_cast<uint32_t>(Number(flag, value(), 1, 65535)));
    } else if (flag == "--io-busy-poll") {
      t->set_io_busy_poll(true);
    } else if (flag == "--tcp") {
      t->mutable_tcp()->set_enabled(true);
    } else if (flag == "--tcp-port") {
      t->mutable_tcp()->set_port(static_cast<uint32_t>(Number(flag, value(), 1, 65535)));
    } else if (flag == "--serial") {
      t->mutable_serial()->set_enabled(true);
      t->mutable_serial()->set_link(value());
    } else if (flag == "--can-inprocess") {
      t->mutable_can()->set_mode("inprocess");
    } else if (flag == "--can-hub") {
      t->mutable_can()->set_mode("hub");
      t->mutable_can()->set_hub_path(value());
    } else if (flag == "--can-socketcan") {
      t->mutable_can()->set_mode("socketcan");
      t->mutable_can()->set_interface(value());
    } else if (flag == "--bitrate") {
      t->mutable_can()->set_bitrate_bps(Number(flag, value(), 10e3, 1e6));
    } else if (flag == "--loss" || flag == "--delay-ms" || flag == "--jitter-ms" || flag == "--duplicate" ||
               flag == "--reorder") {
      const bool probability = flag == "--loss" || flag == "--duplicate" || flag == "--reorder";
      const double v = Number(flag, value(), 0, probability ? 1 : 10000);
      for (auto* l : {t->mutable_udp()->mutable_to_module(), t->mutable_udp()->mutable_to_host()}) {
        if (flag == "--loss") l->set_loss(v);
        if (flag == "--delay-ms") l->set_delay_ms(v);
        if (flag == "--jitter-ms") l->set_jitter_ms(v);
        if (flag == "--duplicate") l->set_duplicate(v);
        if (flag == "--reorder") l->set_reorder(v);
      }
    } else {
      Usage("unknown option '" + flag + "'");
    }
  }
  snake::vcan_sim::ValidateScenario(s, "command line");
  return s;
}

// What the modules received on an external CAN bus (SocketCAN), checked frame by frame: one
// line that tests/vcan reads after replaying a capture with canplayer.
void PrintCanMonitor(snake::vcan_sim::Emulator& emulator) {
  const snake::vcan_sim::CanNetwork* net = emulator.can_network();
  if (net == nullptr || net->external_bus() == nullptr) return;
  using snake::protocol::canopen::Service;
  const snake::vcan_sim::CanMonitorStats& m = net->monitor();
  std::string by;
  for (size_t i = 0; i < std::size(m.by_service); ++i) {
    if (m.by_service[i] == 0) continue;
    by += (by.empty() ? "" : ", ") + std::string(snake::protocol::canopen::ServiceName(static_cast<Service>(i))) +
          " " + std::to_string(m.by_service[i]);
  }
  const snake::drivers::CanBusStats bus = net->external_bus()->stats();
  std::fprintf(stderr, "snake-sim: can monitor: %llu frames received, %llu not well formed, %llu dropped (%s)\n",
               static_cast<unsigned long long>(m.frames), static_cast<unsigned long long>(m.not_well_formed),
               static_cast<unsigned long long>(bus.rx_dropped), by.c_str());
  if (m.not_well_formed > 0) {
    std::fprintf(stderr, "snake-sim: can monitor: first frame not well formed: %s  %s\n",
                 snake::protocol::FormatCanFrame(m.first_bad).c_str(),
                 snake::protocol::DescribeCanFrame(m.first_bad).c_str());
  }
}

snake::vcan_sim::Emulator* g_emulator = nullptr;

void OnSignal(int) {
  if (g_emulator != nullptr) g_emulator->Stop();
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Scenario scenario = ParseArgs(argc, argv);
    snake::vcan_sim::Emulator emulator(scenario);
    g_emulator = &emulator;
    struct sigaction sa {};
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    for (const std::string& w : emulator.warnings()) std::fprintf(stderr, "snake-sim: warning: %s\n", w.c_str());
    auto& chain = emulator.chain();
    std::fprintf(stderr, "snake-sim: %d modules, %s", chain.size(),
                 scenario.has_realtime() && !scenario.realtime() ? "simulated time" : "real time");
    if (emulator.udp()) std::fprintf(stderr, ", udp port %u", emulator.udp()->port());
    if (emulator.tcp()) std::fprintf(stderr, ", tcp");
    if (emulator.serial()) std::fprintf(stderr, ", serial %s", emulator.serial()->slave_path().c_str());
    if (emulator.can_hub()) std::fprintf(stderr, ", can hub %s", emulator.can_hub()->path().c_str());
    std::fprintf(stderr, "\n");
    emulator.Run();
    g_emulator = nullptr;
    std::fprintf(stderr, "snake-sim: stopped at t=%.3f s\n", chain.time_s());
    PrintCanMonitor(emulator);
    return 0;
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "snake-sim: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-sim: %s\n", e.what());
    return 1;
  }
}
