#include "snake/daemon/chain_connection.h"

#include <arpa/inet.h>
#include <sys/resource.h>
#include <time.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "snake/drivers/can_autonumber.h"
#include "snake/drivers/can_group.h"
#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"
#include "snake/drivers/socketcan_bus.h"
#include "snake/drivers/tcp_link.h"
#include "snake/vcan_sim/transports.h"

namespace snake::daemon {
namespace {

using snaked::v1::Chain;
using snaked::v1::SimTransport;

std::runtime_error ChainError(const std::string& chain, const std::string& what) {
  return std::runtime_error("chain '" + chain + "': " + what);
}

std::string Hex8(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

// The emulator of a sim chain, in real time, with the transport the daemon will use.
std::unique_ptr<vcan_sim::Emulator> StartEmulator(const Chain& chain, ChainConnection* c) {
  const SimTransport& s = chain.sim();
  sim::v1::Scenario scenario;
  if (!s.scenario_file().empty()) scenario = vcan_sim::LoadScenario(s.scenario_file());
  scenario.set_modules(s.modules());
  scenario.set_seed(s.seed());
  scenario.set_realtime(true);
  // The emulator's status line would interleave with the daemon's log: once a minute.
  if (!scenario.has_status_period_s()) scenario.set_status_period_s(60);
  auto* t = scenario.mutable_transports();
  if (s.link() == SimTransport::UDP) {
    t->mutable_udp()->set_enabled(true);
    t->mutable_udp()->set_first_address(s.udp_first_address());
    t->mutable_udp()->set_port(s.udp_port());
    t->mutable_udp()->set_discovery_port(s.udp_port() + 1);
  } else if (s.link() == SimTransport::TCP) {
    // The modules' addresses come from the UDP section; only TCP is served on them.
    t->mutable_udp()->set_enabled(false);
    t->mutable_udp()->set_first_address(s.udp_first_address());
    t->mutable_tcp()->set_enabled(true);
    t->mutable_tcp()->set_port(s.tcp_port());
  } else {
    t->mutable_can()->set_mode("inprocess");
  }
  auto emulator = std::make_unique<vcan_sim::Emulator>(scenario);
  vcan_sim::Emulator* e = emulator.get();
  c->emulator_thread = std::thread([e] { e->Run(); });
  return emulator;
}

// The addresses of a sim chain's modules: udp_first_address and the next ones.
drivers::AddressRange SimAddressRange(const Chain& chain, int modules, uint32_t port) {
  uint32_t first = 0;
  if (inet_pton(AF_INET, chain.sim().udp_first_address().c_str(), &first) != 1) {
    throw ChainError(chain.name(), "sim.udp_first_address '" + chain.sim().udp_first_address() + "' is not IPv4");
  }
  drivers::AddressRange r;
  r.first_ipv4 = ntohl(first);
  r.last_ipv4 = r.first_ipv4 + static_cast<uint32_t>(modules) - 1;
  r.port = static_cast<uint16_t>(port);
  return r;
}

void OpenMeta(const Chain& chain, ChainConnection* c,
              const std::function<void(std::string_view)>& log) {
  drivers::DiscoveryOptions d;
  d.expected_count = c->expected_modules;
  d.segment = c->segment;
  d.timeout_s = chain.discovery_timeout_s();
  d.groups.clear();
  const bool sim_tcp = chain.has_sim() && chain.sim().link() == SimTransport::TCP;
  if (chain.has_serial()) {
    c->link = std::make_unique<drivers::SerialLink>(
        drivers::SerialLink::Options{chain.serial().device(), chain.serial().baud()});
  } else if (chain.has_tcp() || sim_tcp) {
    // TCP has no multicast: discovery asks every listed address over its own stream.
    drivers::TcpLink::Options to;
    if (sim_tcp) {
      d.addresses = {SimAddressRange(chain, c->expected_modules, chain.sim().tcp_port())};
      d.module_port = static_cast<uint16_t>(chain.sim().tcp_port());
    } else {
      const auto& t = chain.tcp();
      for (const auto& a : t.addresses()) d.addresses.push_back(drivers::ParseAddressRange(a));
      d.module_port = static_cast<uint16_t>(t.port());
      to.connect_timeout_s = t.connect_timeout_s();
      to.reconnect_period_s = t.reconnect_period_s();
    }
    // Discovery opens a socket per address: say so plainly if that is more than the process
    // may open, instead of reporting the addresses past the limit as silent.
    uint64_t addresses = 0;
    for (const auto& r : d.addresses) addresses += uint64_t{r.last_ipv4} - r.first_ipv4 + 1;
    rlimit fds{};
    if (::getrlimit(RLIMIT_NOFILE, &fds) == 0 && fds.rlim_cur != RLIM_INFINITY && addresses + 64 > fds.rlim_cur) {
      throw ChainError(chain.name(), "tcp: discovery needs a socket for each of the " + std::to_string(addresses) +
                                         " addresses, and this process may open " + std::to_string(fds.rlim_cur) +
                                         " files (RLIMIT_NOFILE) with 64 for the rest; list fewer addresses or "
                                         "raise LimitNOFILE= in snaked.service");
    }
    to.max_connections = static_cast<size_t>(addresses);
    c->link = std::make_unique<drivers::TcpLink>(to);
  } else {
    drivers::UdpLink::Options lo;
    if (chain.has_sim()) {
      lo.local_address = "127.0.0.1";
      lo.multicast_interface = "127.0.0.1";
      d.addresses = {SimAddressRange(chain, c->expected_modules, chain.sim().udp_port())};
      d.module_port = static_cast<uint16_t>(chain.sim().udp_port());
      d.discovery_port = static_cast<uint16_t>(chain.sim().udp_port() + 1);
    } else {
      const auto& u = chain.udp();
      lo.local_address = u.local_address();
      lo.multicast_interface = u.multicast_interface();
      for (const auto& a : u.addresses()) d.addresses.push_back(drivers::ParseAddressRange(a));
      for (const auto& g : u.multicast_groups()) d.groups.push_back(g);
      d.module_port = static_cast<uint16_t>(u.port());
      d.discovery_port = static_cast<uint16_t>(u.discovery_port());
    }
    c->link = std::make_unique<drivers::UdpLink>(lo);
  }
  // A sim chain's emulator needs a moment to bind its sockets: discovery retries until its
  // timeout, so that is covered by the timeout.
  const drivers::DiscoveryResult found = drivers::Discover(*c->link, d);
  const drivers::RefreshResult numbered = drivers::RefreshRegistry(c->registry, found, c->expected_modules, c->segment);
  c->discovery_s = found.elapsed_s;
  std::ostringstream report;
  report << "discovered " << found.modules.size() << " modules over " << c->link->name() << " in "
         << std::lround(found.elapsed_s * 1e3) << " ms (" << found.rounds << " rounds)";
  c->discovery_report = report.str();
  if (!numbered.order.complete()) {
    throw ChainError(chain.name(), "the chain cannot be numbered: " + c->discovery_report + "\n" + found.Summary());
  }
  log(c->discovery_report);
  c->SetEnds(numbered.order);
  if (auto* tcp = dynamic_cast<drivers::TcpLink*>(c->link.get())) {
    // Only the numbered modules keep a stream: the addresses that did not answer are let go.
    std::vector<drivers::MetaAddress> members;
    for (const drivers::ModuleRecord* m : c->registry.Ordered()) members.push_back(m->address);
    tcp->CloseExcept(members);
  }
  drivers::MetaGroup::Options go;
  go.busy_poll = chain.has_udp() && chain.udp().busy_poll();
  c->group = std::make_unique<drivers::MetaGroup>(c->link.get(), drivers::MetaGroup::MembersFrom(c->registry), go);
}

void OpenCan(const snaked::v1::DaemonConfig& config, const Chain& chain, ChainConnection* c,
             const std::function<void(std::string_view)>& log, TelemetryLog* raw_can, int raw_can_bus) {
  double bitrate = 1e6;
  if (chain.has_sim()) {
    c->can_bus = c->emulator->ConnectCan("snaked");
    if (!c->can_bus) throw ChainError(chain.name(), "the emulator has no in-process CAN bus");
    c->io_divider = static_cast<int>(chain.sim().can_cycle_divider());
  } else if (!chain.can().hub_socket().empty()) {
    c->can_bus = std::make_shared<vcan_sim::UnixCanClient>(chain.can().hub_socket());
    bitrate = chain.can().bitrate_bps();
    c->io_divider = static_cast<int>(chain.can().cycle_divider());
  } else {
    drivers::SocketCanBus::Options so;
    so.interface = chain.can().interface();
    c->can_bus = std::make_shared<drivers::SocketCanBus>(so);
    bitrate = chain.can().bitrate_bps();
    c->io_divider = static_cast<int>(chain.can().cycle_divider());
  }
  if (raw_can != nullptr) {
    c->can_bus = std::make_shared<RecordingCanBus>(c->can_bus, raw_can, static_cast<uint8_t>(raw_can_bus));
  }
  c->master = std::make_unique<drivers::CanopenMaster>(*c->can_bus, drivers::MonotonicClock::Instance());
  drivers::CanAutonumber::Options ao;
  ao.expected_count = c->expected_modules;
  ao.segment = c->segment;
  // The fastscan window, and the answer timeouts scaled with it (as snake-chain's
  // --lss-window-ms): the defaults are for 2 ms. The in-process bus is bit-timed in the
  // emulator's thread: 4 ms.
  const double window_ms = chain.has_sim() ? 4.0 : chain.can().lss_window_ms();
  const double scale = window_ms / 2;
  ao.lss.fastscan_window_s = window_ms * 1e-3;
  ao.lss.response_timeout_s = 0.01 * scale;
  ao.boot_wait_s *= scale;
  ao.fastscan_retries = 4;
  ao.sdo_retries = 3;
  c->master->set_sdo_timeout(c->master->sdo_timeout_s() * scale);
  drivers::CanAutonumber numbering(*c->master, c->registry, ao);
  const drivers::AutonumberReport r = numbering.Run();
  c->discovery_s = r.duration_s;
  std::ostringstream report;
  report << "CAN on " << c->can_bus->name() << ": " << r.found_configured << " configured and " << r.found_by_fastscan
         << " unconfigured modules found, " << r.lss_requests << " LSS requests, " << r.sdo_transfers
         << " SDO transfers, " << std::lround(r.duration_s * 1e3) << " ms";
  c->discovery_report = report.str();
  if (!r.ok) throw ChainError(chain.name(), "the chain cannot be numbered: " + c->discovery_report + "\n" + r.Summary());
  log(c->discovery_report);
  c->SetEnds(r.order);
  drivers::CanGroup::Options go;
  go.node_ids = r.node_ids();
  go.bitrate_bps = bitrate;
  go.rate_hz = config.control().rate_hz() / static_cast<double>(c->io_divider);
  go.name = chain.name();
  auto group = std::make_unique<drivers::CanGroup>(*c->master, go);
  group->Start();
  c->group = std::move(group);
}

}  // namespace

ChainConnection::~ChainConnection() {
  group.reset();
  master.reset();
  can_bus.reset();
  link.reset();
  if (emulator) emulator->Stop();
  if (emulator_thread.joinable()) emulator_thread.join();
  emulator.reset();
}

std::vector<ManifestEntry> ChainConnection::ManifestEntries() const {
  std::vector<ManifestEntry> out;
  for (const drivers::ModuleRecord* m : registry.Ordered()) {
    ManifestEntry e;
    e.module = m->chain_index;
    e.serial = Hex8(m->identity.serial);
    e.firmware = m->firmware;
    e.address = transport + ":" + m->address_text;
    out.push_back(std::move(e));
  }
  return out;
}

void ChainConnection::SetEnds(const drivers::ChainOrder& order) {
  ends.chain = name;
  if (!order.order.empty()) {
    ends.first_serial = order.order.front();
    ends.last_serial = order.order.back();
  }
  ends.beyond_head = order.beyond_head;
  ends.beyond_tail = order.beyond_tail;
}

std::string ChainConnection::ManifestMismatch() const {
  if (manifest.may_arm()) return "";
  return "chain '" + name + "' differs from its manifest " + manifest_path + ": " + manifest.message +
         " (accept it with `snakectl chain accept`)";
}

bool RecordingCanBus::TrySend(const protocol::CanFrame& frame) {
  const bool ok = bus_->TrySend(frame);
  if (ok) Record(frame);
  return ok;
}

size_t RecordingCanBus::Poll(std::span<drivers::CanRxFrame> out) {
  const size_t n = bus_->Poll(out);
  for (size_t i = 0; i < n; ++i) Record(out[i].frame);
  return n;
}

void RecordingCanBus::Record(const protocol::CanFrame& frame) noexcept {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);  // candump -l stamps wall time (vDSO: no system call)
  CanLogFrame f;
  f.time_us = static_cast<int64_t>(ts.tv_sec) * 1'000'000 + ts.tv_nsec / 1000;
  f.id = frame.id();
  f.extended = frame.extended();
  f.rtr = (frame.can_id & protocol::kCanRtrFlag) != 0;
  f.len = static_cast<uint8_t>(std::min<unsigned>(frame.len, 8));
  f.bus = bus_index_;
  for (size_t i = 0; i < f.len; ++i) f.data[i] = frame.data[i];
  log_->Push(f);  // a full ring drops the frame and counts it (stats().can_frames.dropped)
}

bool OnCan(const snaked::v1::Chain& chain) {
  return chain.has_can() || (chain.has_sim() && chain.sim().link() == SimTransport::IN_PROCESS);
}

std::string CandumpInterfaceName(const snaked::v1::Chain& chain) {
  if (chain.has_can()) return chain.can().hub_socket().empty() ? chain.can().interface() : "vcan_hub";
  return "vcan_sim";
}

std::vector<std::string> CandumpInterfaces(const snaked::v1::DaemonConfig& config) {
  std::vector<std::string> out;
  for (const Chain& chain : config.chains()) {
    if (!OnCan(chain)) continue;
    const std::string base = CandumpInterfaceName(chain);
    std::string name = base;
    for (int k = 1; std::find(out.begin(), out.end(), name) != out.end(); ++k) name = base + std::to_string(k);
    out.push_back(name);
  }
  return out;
}

std::unique_ptr<ChainConnection> OpenChain(const snaked::v1::DaemonConfig& config, int index,
                                           const std::function<void(std::string_view)>& log,
                                           TelemetryLog* raw_can, int raw_can_bus) {
  const Chain& chain = config.chains(index);
  auto c = std::make_unique<ChainConnection>();
  c->name = chain.name();
  c->expected_modules = static_cast<int>(chain.expected_modules());
  c->manifest_path = chain.manifest_file();
  c->segment = config.chains_size() > 1;
  try {
    switch (chain.transport_case()) {
      case Chain::kSim:
        c->emulator = StartEmulator(chain, c.get());
        if (chain.sim().link() == SimTransport::UDP) {
          c->transport = "sim/udp";
          OpenMeta(chain, c.get(), log);
        } else if (chain.sim().link() == SimTransport::TCP) {
          c->transport = "sim/tcp";
          OpenMeta(chain, c.get(), log);
        } else {
          c->transport = "sim/can";
          OpenCan(config, chain, c.get(), log, raw_can, raw_can_bus);
        }
        break;
      case Chain::kUdp: c->transport = "udp"; OpenMeta(chain, c.get(), log); break;
      case Chain::kSerial: c->transport = "serial"; OpenMeta(chain, c.get(), log); break;
      case Chain::kCan:
        c->transport = chain.can().hub_socket().empty() ? "can" : "can-hub";
        OpenCan(config, chain, c.get(), log, raw_can, raw_can_bus);
        break;
      case Chain::kTcp: c->transport = "tcp"; OpenMeta(chain, c.get(), log); break;
      case Chain::TRANSPORT_NOT_SET: throw ChainError(chain.name(), "no transport");
    }
  } catch (const std::runtime_error&) {
    throw;
  } catch (const std::exception& e) {
    throw ChainError(chain.name(), e.what());
  }
  std::error_code ec;
  const std::filesystem::path parent = std::filesystem::path(c->manifest_path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  if (ec) throw ChainError(chain.name(), "cannot create the manifest directory " + parent.string() + ": " + ec.message());
  c->manifest = drivers::CheckManifest(c->registry, c->manifest_path, c->name, c->transport);
  log("chain '" + c->name + "' manifest " + c->manifest_path + ": " + c->manifest.message);
  return c;
}

}  // namespace snake::daemon
