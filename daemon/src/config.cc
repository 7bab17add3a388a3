#include "snake/daemon/config.h"

#include <arpa/inet.h>
#include <net/if.h>
#include <sys/un.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <map>
#include <numbers>
#include <ostream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/message.h>
#include <google/protobuf/text_format.h>

#include "snake/common/assert.h"
#include "snake/daemon/mission_schema.h"
#include "snake/drivers/discovery.h"
#include "snake/protocol/pdo.h"

namespace snake::daemon {
namespace {

// estimator.rate_divider's default: the filter at about 50 Hz.
uint32_t DefaultRateDivider(uint32_t rate_hz) { return std::clamp<uint32_t>((rate_hz + 25) / 50, 1, 100); }

namespace pb = google::protobuf;
using snaked::v1::CanTransport;
using snaked::v1::Chain;
using snaked::v1::EStopAction;
using snaked::v1::Estimator;
using snaked::v1::LimitStrategy;
using snaked::v1::ModuleLossPolicy;
using snaked::v1::SimTransport;

// ---------------------------------------------------------------------------------------------
// Defaults (config.proto's comments say the same; daemon/README.md too).

constexpr uint32_t kDefaultRateHz = 500;
constexpr uint32_t kDefaultSimModules = 16;
constexpr uint32_t kMaxModules = 64;
constexpr int kMaxChains = 16;
// The SEA Snake's 33 rpm (gaits::JointLimits' default).
constexpr double kDefaultJointVelocityRadS = 33.0 * 2.0 * std::numbers::pi / 60.0;
constexpr std::string_view kSimChainName = "sim";

// ---------------------------------------------------------------------------------------------
// Syntax errors.

class CollectErrors final : public pb::io::ErrorCollector {
 public:
  explicit CollectErrors(std::string_view source) : source_(source) {}
  void AddError(int line, pb::io::ColumnNumber column, const std::string& message) override {
    // protobuf's lines and columns are 0-based.
    errors_.push_back(source_ + ":" + std::to_string(line + 1) + ":" + std::to_string(column + 1) + ": " + message);
  }
  const std::vector<std::string>& errors() const { return errors_; }

 private:
  std::string source_;
  std::vector<std::string> errors_;
};

std::string JoinLines(const std::vector<std::string>& lines) {
  std::string out;
  for (const auto& l : lines) {
    if (!out.empty()) out += '\n';
    out += l;
  }
  return out;
}

std::string Num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

// ---------------------------------------------------------------------------------------------
// Semantic checks: a field path that also knows where in the text the field was (when the
// config came from text), so messages can name file:line:col.

class Where {
 public:
  Where(const pb::Descriptor* descriptor, const pb::TextFormat::ParseInfoTree* tree)
      : descriptor_(descriptor), tree_(tree) {}

  /// The field `name` of this message (index: element of a repeated field; -1 otherwise).
  Where Field(std::string_view name, int index = -1) const {
    const pb::FieldDescriptor* fd = descriptor_->FindFieldByName(std::string(name));
    SNAKE_DEMAND(fd != nullptr);
    Where w(fd->message_type() ? fd->message_type() : descriptor_, nullptr);
    w.path_ = path_.empty() ? std::string(name) : path_ + "." + std::string(name);
    if (index >= 0) w.path_ += "[" + std::to_string(index) + "]";
    w.line_ = line_;
    w.column_ = column_;
    if (tree_ != nullptr && (index >= 0) == fd->is_repeated()) {
      const auto loc = tree_->GetLocation(fd, index);
      if (loc.line >= 0) {
        w.line_ = loc.line;
        w.column_ = loc.column;
      }
      if (fd->message_type() != nullptr) w.tree_ = tree_->GetTreeForNested(fd, index);
    }
    return w;
  }
  const std::string& path() const { return path_; }
  int line() const { return line_; }
  int column() const { return column_; }
  std::string Place(std::string_view source) const {
    std::string s(source);
    if (line_ >= 0) s += ":" + std::to_string(line_ + 1) + ":" + std::to_string(column_ + 1);
    return s;
  }

 private:
  const pb::Descriptor* descriptor_;
  const pb::TextFormat::ParseInfoTree* tree_;
  std::string path_;
  int line_ = -1;
  int column_ = -1;
};

/// The problems found, reported in the order of their place in the text (those without a
/// place, in the order found, last).
class Problems {
 public:
  explicit Problems(std::string_view source) : source_(source) {}
  void Add(const Where& w, const std::string& what) { Push(w, w.path() + ": " + what); }
  /// Closed range check; returns whether v is in range.
  bool Range(const Where& w, double v, double lo, double hi) {
    if (v >= lo && v <= hi) return true;
    Push(w, w.path() + " = " + Num(v) + " is outside [" + Num(lo) + ", " + Num(hi) + "]");
    return false;
  }
  bool Positive(const Where& w, double v, double hi) {
    if (v > 0 && v <= hi) return true;
    Push(w, w.path() + " = " + Num(v) + " is outside (0, " + Num(hi) + "]");
    return false;
  }
  std::vector<std::string> lines() const {
    std::vector<Entry> sorted = entries_;
    std::stable_sort(sorted.begin(), sorted.end(), [](const Entry& x, const Entry& y) { return x.key < y.key; });
    std::vector<std::string> out;
    for (auto& e : sorted) out.push_back(std::move(e.text));
    return out;
  }
  bool empty() const { return entries_.empty(); }

 private:
  struct Entry {
    std::pair<int, int> key;  // (line, column); unplaced: after everything
    std::string text;
  };
  void Push(const Where& w, std::string text) {
    const std::pair<int, int> key = w.line() >= 0 ? std::pair{w.line(), w.column()} : std::pair{INT_MAX, 0};
    entries_.push_back({key, w.Place(source_) + ": " + std::move(text)});
  }
  std::string source_;
  std::vector<Entry> entries_;
};

bool ValidName(std::string_view s, size_t max_length) {
  if (s.empty() || s.size() > max_length) return false;
  for (const char c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

// POSIX-portable user/group names as Debian's adduser accepts them by default.
bool ValidGroupName(std::string_view s) {
  if (s.empty() || s.size() > 32) return false;
  if (!((s[0] >= 'a' && s[0] <= 'z') || s[0] == '_')) return false;
  for (const char c : s) {
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-')) return false;
  }
  return true;
}

bool ValidIpv4(const std::string& s) {
  in_addr a{};
  return inet_pton(AF_INET, s.c_str(), &a) == 1;
}

void CheckPort(Problems& p, const Where& w, uint32_t port) { p.Range(w, port, 1, 65535); }

/// Parses each address into `ranges` (port 0 becomes `default_port`); reports bad ones.
void CheckAddresses(Problems& p, const Where& chain_transport, const pb::RepeatedPtrField<std::string>& addresses,
                    uint32_t default_port, std::vector<drivers::AddressRange>* ranges) {
  for (int i = 0; i < addresses.size(); ++i) {
    try {
      auto r = drivers::ParseAddressRange(addresses.Get(i));
      if (r.port == 0) r.port = static_cast<uint16_t>(default_port);
      ranges->push_back(r);
    } catch (const std::invalid_argument& e) {
      p.Add(chain_transport.Field("addresses", i), e.what());
    }
  }
}

std::string Ipv4Text(uint32_t host_order) {
  in_addr a{};
  a.s_addr = htonl(host_order);
  char buf[INET_ADDRSTRLEN] = {};
  inet_ntop(AF_INET, &a, buf, sizeof(buf));
  return buf;
}

struct Resources {
  std::map<std::string, std::string> can_interfaces;  // interface -> chains[i] path
  std::map<std::string, std::string> serial_devices;
  struct Range {
    drivers::AddressRange range;
    std::string owner;
  };
  std::vector<Range> udp;  // UDP chains and emulated chains on UDP: addresses must not overlap
};

void CheckUdpOverlap(Problems& p, const Where& w, Resources* res, const drivers::AddressRange& r) {
  for (const auto& other : res->udp) {
    if (other.range.port == r.port && r.first_ipv4 <= other.range.last_ipv4 && other.range.first_ipv4 <= r.last_ipv4) {
      const uint32_t first = std::max(r.first_ipv4, other.range.first_ipv4);
      p.Add(w, "addresses overlap " + other.owner + "'s (" + Ipv4Text(first) + ":" + std::to_string(r.port) +
                   " is in both)");
      return;
    }
  }
  res->udp.push_back({r, w.path()});
}

// The cyclic PDOs of `modules` at rate / divider must fit 75 % of the bus (protocol/CAN.md 3).
void CheckCanBudget(Problems& p, const Where& w, uint32_t modules, uint32_t bitrate_bps, uint32_t rate,
                    uint32_t divider, const char* divider_field) {
  protocol::pdo::BudgetOptions b;
  b.num_modules = static_cast<int>(modules);
  b.bitrate_bps = bitrate_bps;
  b.rate_hz = static_cast<double>(rate) / divider;
  const auto budget = protocol::pdo::ComputeCyclicBudget(b);
  if (b.rate_hz > budget.max_rate_hz) {
    const auto needed = static_cast<uint32_t>(std::ceil(static_cast<double>(rate) / budget.max_rate_hz));
    p.Add(w, Num(b.rate_hz) + " Hz (control.rate_hz / " + divider_field + ") is more than " + std::to_string(modules) +
                 " modules at " + std::to_string(bitrate_bps) + " bit/s carry within 75 % of the bus (at most " +
                 Num(std::floor(budget.max_rate_hz)) + " Hz); set " + divider_field + " to " + std::to_string(needed) +
                 " or more");
  }
}

void CheckChain(Problems& p, const DaemonConfig& c, int index, const Where& w, std::set<std::string>* names,
                Resources* res) {
  const Chain& chain = c.chains(index);
  const Where wn = w.Field("name");
  if (!ValidName(chain.name(), 32)) {
    p.Add(wn, "'" + chain.name() + "' is not a chain name (1 to 32 letters, digits, '_' or '-')");
  } else if (!names->insert(chain.name()).second) {
    p.Add(wn, "'" + chain.name() + "' names two chains");
  }
  const Where wm = w.Field("expected_modules");
  bool modules_ok = false;
  if (!chain.has_expected_modules()) {
    p.Add(wm, "unset; give the number of modules in the chain (1..64)");
  } else {
    modules_ok = p.Range(wm, chain.expected_modules(), 1, kMaxModules);
  }
  if (chain.has_discovery_timeout_s()) p.Positive(w.Field("discovery_timeout_s"), chain.discovery_timeout_s(), 60);
  if (chain.has_manifest_file() && chain.manifest_file().empty()) p.Add(w.Field("manifest_file"), "empty");

  switch (chain.transport_case()) {
    case Chain::kSim: {
      const Where ws = w.Field("sim");
      const SimTransport& s = chain.sim();
      if (p.Range(ws.Field("modules"), s.modules(), 1, kMaxModules) && modules_ok &&
          chain.expected_modules() != s.modules()) {
        p.Add(wm, std::to_string(chain.expected_modules()) + " but sim.modules = " + std::to_string(s.modules()) +
                      " (leave it out for an emulated chain)");
      }
      if (s.link() == SimTransport::UDP || s.link() == SimTransport::TCP) {
        const bool tcp = s.link() == SimTransport::TCP;
        const bool port_ok = tcp ? p.Range(ws.Field("tcp_port"), s.tcp_port(), 1, 65535)
                                 : p.Range(ws.Field("udp_port"), s.udp_port(), 1, 65535);
        if (!ValidIpv4(s.udp_first_address())) {
          p.Add(ws.Field("udp_first_address"), "'" + s.udp_first_address() + "' is not an IPv4 address");
        } else if (port_ok) {
          in_addr a{};
          inet_pton(AF_INET, s.udp_first_address().c_str(), &a);
          drivers::AddressRange r;
          r.first_ipv4 = ntohl(a.s_addr);
          r.last_ipv4 = r.first_ipv4 + std::max<uint32_t>(s.modules(), 1) - 1;
          // TCP ports are a space of their own; checking them with the UDP ones only errs on
          // the safe side (two sim chains on one address and port number are refused).
          r.port = static_cast<uint16_t>(tcp ? s.tcp_port() : s.udp_port());
          CheckUdpOverlap(p, ws, res, r);
        }
      }
      if (s.has_scenario_file() && s.scenario_file().empty()) p.Add(ws.Field("scenario_file"), "empty");
      if (s.link() == SimTransport::IN_PROCESS) {
        const uint32_t rate = c.control().rate_hz();
        if (p.Range(ws.Field("can_cycle_divider"), s.can_cycle_divider(), 1, 100) && modules_ok && rate >= 100 &&
            rate <= 1000) {
          CheckCanBudget(p, ws, chain.expected_modules(), 1000000, rate, s.can_cycle_divider(), "can_cycle_divider");
        }
      }
      break;
    }
    case Chain::kUdp: {
      const Where wu = w.Field("udp");
      const auto& u = chain.udp();
      const bool port_ok = u.port() >= 1 && u.port() <= 65535;
      CheckPort(p, wu.Field("port"), u.port());
      CheckPort(p, wu.Field("discovery_port"), u.discovery_port());
      std::vector<drivers::AddressRange> ranges;
      CheckAddresses(p, wu, u.addresses(), port_ok ? u.port() : 0, &ranges);
      for (const auto& r : ranges) CheckUdpOverlap(p, wu, res, r);
      for (int i = 0; i < u.multicast_groups_size(); ++i) {
        if (!ValidIpv4(u.multicast_groups(i))) {
          p.Add(wu.Field("multicast_groups", i), "'" + u.multicast_groups(i) + "' is not an IPv4 address");
        }
      }
      if (u.addresses_size() == 0 && u.multicast_groups_size() == 0) {
        p.Add(wu, "neither addresses nor multicast_groups: discovery would ask no one");
      }
      if (!ValidIpv4(u.local_address())) p.Add(wu.Field("local_address"), "'" + u.local_address() + "' is not an IPv4 address");
      if (!ValidIpv4(u.multicast_interface())) {
        p.Add(wu.Field("multicast_interface"), "'" + u.multicast_interface() + "' is not an IPv4 address");
      }
      break;
    }
    case Chain::kTcp: {
      const Where wt = w.Field("tcp");
      const auto& t = chain.tcp();
      CheckPort(p, wt.Field("port"), t.port());
      if (t.addresses_size() == 0) {
        p.Add(wt.Field("addresses"), "none; give the modules' addresses (e.g. \"192.168.1.10-25\")");
      }
      std::vector<drivers::AddressRange> ranges;
      CheckAddresses(p, wt, t.addresses(), t.port(), &ranges);
      p.Positive(wt.Field("connect_timeout_s"), t.connect_timeout_s(), 10);
      p.Positive(wt.Field("reconnect_period_s"), t.reconnect_period_s(), 10);
      break;
    }
    case Chain::kCan: {
      const Where wc = w.Field("can");
      const CanTransport& can = chain.can();
      const Where wi = wc.Field("interface");
      if (!can.hub_socket().empty()) {
        if (!can.interface().empty()) p.Add(wi, "'" + can.interface() + "' and hub_socket both given; give one");
      } else if (can.interface().empty()) {
        p.Add(wi, "empty; name the SocketCAN interface (e.g. can0), or a vcan_sim hub_socket");
      } else if (can.interface().size() >= IFNAMSIZ || can.interface().find_first_of("/ \t:") != std::string::npos) {
        p.Add(wi, "'" + can.interface() + "' is not a network interface name (at most " + std::to_string(IFNAMSIZ - 1) +
                      " characters, no '/', ':' or spaces)");
      } else if (const auto [it, fresh] = res->can_interfaces.emplace(can.interface(), w.path()); !fresh) {
        p.Add(wi, "'" + can.interface() + "' is already " + it->second + "'s bus");
      }
      static constexpr uint32_t kBitrates[] = {125000, 250000, 500000, 800000, 1000000};
      bool bitrate_ok = false;
      for (const uint32_t b : kBitrates) bitrate_ok = bitrate_ok || b == can.bitrate_bps();
      if (!bitrate_ok) {
        p.Add(wc.Field("bitrate_bps"), std::to_string(can.bitrate_bps()) +
                                           " is not one of 125000, 250000, 500000, 800000, 1000000");
      }
      const bool divider_ok = p.Range(wc.Field("cycle_divider"), can.cycle_divider(), 1, 100);
      p.Range(wc.Field("lss_window_ms"), can.lss_window_ms(), 0.5, 100.0);
      const uint32_t rate = c.control().rate_hz();
      if (bitrate_ok && divider_ok && modules_ok && rate >= 100 && rate <= 1000) {
        CheckCanBudget(p, wc, chain.expected_modules(), can.bitrate_bps(), rate, can.cycle_divider(), "cycle_divider");
      }
      break;
    }
    case Chain::kSerial: {
      const Where ws = w.Field("serial");
      const auto& s = chain.serial();
      const Where wd = ws.Field("device");
      if (s.device().empty()) {
        p.Add(wd, "empty; name the serial device (e.g. /dev/ttyUSB0)");
      } else if (s.device().front() != '/') {
        p.Add(wd, "'" + s.device() + "' is not an absolute path");
      } else if (const auto [it, fresh] = res->serial_devices.emplace(s.device(), w.path()); !fresh) {
        p.Add(wd, "'" + s.device() + "' is already " + it->second + "'s device");
      }
      p.Range(ws.Field("baud"), s.baud(), 9600, 4000000);
      break;
    }
    case Chain::TRANSPORT_NOT_SET:
      p.Add(w, "no transport (ApplyDefaults makes it sim)");
      break;
  }
}

bool ParseMode(const std::string& text, uint32_t* mode) {
  if (text.size() < 3 || text.size() > 4) return false;
  uint32_t m = 0;
  for (const char ch : text) {
    if (ch < '0' || ch > '7') return false;
    m = m * 8 + static_cast<uint32_t>(ch - '0');
  }
  *mode = m;
  return m <= 0777;
}

/// Text format accepts an enum field's number as well as its name, and proto3 keeps numbers
/// no value has: every enum in the configuration must be one of its values.
void CheckEnums(Problems& p, const pb::Message& m, const Where& w) {
  const pb::Descriptor* d = m.GetDescriptor();
  const pb::Reflection* r = m.GetReflection();
  for (int i = 0; i < d->field_count(); ++i) {
    const pb::FieldDescriptor* fd = d->field(i);
    if (fd->cpp_type() == pb::FieldDescriptor::CPPTYPE_ENUM) {
      auto check = [&](int value, const Where& wf) {
        if (fd->enum_type()->FindValueByNumber(value) != nullptr) return;
        std::string names;
        for (int k = 0; k < fd->enum_type()->value_count(); ++k) {
          const auto* v = fd->enum_type()->value(k);
          if (v->number() != 0) names += (names.empty() ? "" : ", ") + v->name();
        }
        p.Add(wf, std::to_string(value) + " is not one of " + names);
      };
      if (fd->is_repeated()) {
        for (int k = 0; k < r->FieldSize(m, fd); ++k) check(r->GetRepeatedEnumValue(m, fd, k), w.Field(fd->name(), k));
      } else if (r->HasField(m, fd)) {
        check(r->GetEnumValue(m, fd), w.Field(fd->name()));
      }
    } else if (fd->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
      if (fd->is_repeated()) {
        for (int k = 0; k < r->FieldSize(m, fd); ++k) CheckEnums(p, r->GetRepeatedMessage(m, fd, k), w.Field(fd->name(), k));
      } else if (r->HasField(m, fd)) {
        CheckEnums(p, r->GetMessage(m, fd), w.Field(fd->name()));
      }
    }
  }
}

void Validate(const DaemonConfig& c, const pb::TextFormat::ParseInfoTree* tree, Problems& p) {
  const Where root(DaemonConfig::descriptor(), tree);
  CheckEnums(p, c, root);

  // control first: the CAN budget and the command lifetime depend on the rate.
  const Where wc = root.Field("control");
  const auto& control = c.control();
  const bool rate_ok = p.Range(wc.Field("rate_hz"), control.rate_hz(), 100, 1000);
  p.Range(wc.Field("require_realtime_above_hz"), control.require_realtime_above_hz(), 0, 1000);
  p.Range(wc.Field("realtime_priority"), control.realtime_priority(), 1, 99);
  std::set<uint32_t> cpus;
  for (int i = 0; i < control.cpu_affinity_size(); ++i) {
    const Where wa = wc.Field("cpu_affinity", i);
    if (p.Range(wa, control.cpu_affinity(i), 0, 1023) && !cpus.insert(control.cpu_affinity(i)).second) {
      p.Add(wa, "CPU " + std::to_string(control.cpu_affinity(i)) + " is listed twice");
    }
  }

  if (c.chains_size() == 0) p.Add(root.Field("chains"), "none (ApplyDefaults adds the emulated chain)");
  if (c.chains_size() > kMaxChains) {
    p.Add(root.Field("chains"), std::to_string(c.chains_size()) + " chains; at most " + std::to_string(kMaxChains));
  }
  std::set<std::string> names;
  Resources resources;
  for (int i = 0; i < c.chains_size(); ++i) CheckChain(p, c, i, root.Field("chains", i), &names, &resources);
  // Several chains are the segments of one snake (the first holds the head): one body for the
  // estimator, the gaits and the safety limits.
  if (c.chains_size() > 1) {
    uint64_t modules = 0;
    for (const auto& ch : c.chains()) modules += ch.expected_modules();
    if (modules > kMaxModules) {
      p.Add(root.Field("chains", c.chains_size() - 1),
            "the chains have " + std::to_string(modules) + " modules in all; they make one snake of at most " +
                std::to_string(kMaxModules));
    }
    for (int i = 0; i < c.chains_size(); ++i) {
      if (c.chains(i).has_sim()) {
        p.Add(root.Field("chains", i).Field("sim"),
              "an emulated chain is a whole snake of its own, and several chains are the segments of one snake; run "
              "one snake-sim with --address-blocks and give each segment as a udp or tcp chain");
      }
    }
  }

  const Where we = root.Field("estimator");
  const auto& est = c.estimator();
  if (est.filter() == Estimator::FILTER_DEFAULT) p.Add(we.Field("filter"), "unset (ApplyDefaults sets SSUKF)");
  p.Positive(we.Field("outlier_threshold"), est.outlier_threshold(), 1000);
  p.Range(we.Field("divergence_nis_per_row"), est.divergence_nis_per_row(), 0, 1000);
  p.Range(we.Field("divergence_after_s"), est.divergence_after_s(), 0.1, 60);
  if (p.Range(we.Field("rate_divider"), est.rate_divider(), 1, 100) && rate_ok &&
      static_cast<double>(control.rate_hz()) / est.rate_divider() < 10) {
    p.Add(we.Field("rate_divider"), std::to_string(est.rate_divider()) + " runs the filter at " +
                                        Num(static_cast<double>(control.rate_hz()) / est.rate_divider()) +
                                        " Hz; at least 10 Hz is needed");
  }

  const Where ws = root.Field("safety");
  const auto& s = c.safety();
  const Where wp = ws.Field("joint_position");
  const bool min_ok = p.Range(wp.Field("min_rad"), s.joint_position().min_rad(), -std::numbers::pi, std::numbers::pi);
  const bool max_ok = p.Range(wp.Field("max_rad"), s.joint_position().max_rad(), -std::numbers::pi, std::numbers::pi);
  if (min_ok && max_ok && !(s.joint_position().min_rad() < s.joint_position().max_rad())) {
    p.Add(wp, "min_rad = " + Num(s.joint_position().min_rad()) + " is not below max_rad = " +
                  Num(s.joint_position().max_rad()));
  }
  const bool velocity_ok = p.Positive(ws.Field("joint_velocity").Field("max_rad_s"), s.joint_velocity().max_rad_s(), 10);
  p.Positive(ws.Field("joint_torque").Field("max_nm"), s.joint_torque().max_nm(), 12);
  const Where wt = ws.Field("temperature");
  const bool warn_ok = p.Range(wt.Field("warn_c"), s.temperature().warn_c(), 0, 100);
  const bool max_c_ok = p.Range(wt.Field("max_c"), s.temperature().max_c(), 0, 100);
  if (warn_ok && max_c_ok && !(s.temperature().warn_c() < s.temperature().max_c())) {
    p.Add(wt, "warn_c = " + Num(s.temperature().warn_c()) + " is not below max_c = " + Num(s.temperature().max_c()));
  }
  if (s.temperature().strategy() == snaked::v1::CLAMP) {
    p.Add(wt.Field("strategy"), "CLAMP does not apply to a temperature; use HOLD, STOP or RELEASE");
  }
  const std::pair<const char*, LimitStrategy> strategies[] = {
      {"joint_position", s.joint_position().strategy()},
      {"joint_velocity", s.joint_velocity().strategy()},
      {"joint_torque", s.joint_torque().strategy()},
      {"temperature", s.temperature().strategy()}};
  for (const auto& [name, strategy] : strategies) {
    if (strategy == snaked::v1::STRATEGY_DEFAULT) p.Add(ws.Field(name).Field("strategy"), "unset (ApplyDefaults sets it)");
  }
  if (s.estop_action() == snaked::v1::ESTOP_DEFAULT) p.Add(ws.Field("estop_action"), "unset (ApplyDefaults sets ESTOP_HOLD)");
  std::set<std::pair<std::string, uint32_t>> overridden;
  for (int i = 0; i < s.estop_overrides_size(); ++i) {
    const Where wo = ws.Field("estop_overrides", i);
    const auto& o = s.estop_overrides(i);
    const Chain* chain = nullptr;
    for (const auto& ch : c.chains()) {
      if (ch.name() == o.chain()) chain = &ch;
    }
    if (chain == nullptr) {
      std::string known;
      for (const auto& ch : c.chains()) known += (known.empty() ? "" : ", ") + ch.name();
      p.Add(wo.Field("chain"), "'" + o.chain() + "' is not a chain (chains: " + known + ")");
    } else if (!o.has_module()) {
      p.Add(wo.Field("module"), "unset; give the module's index in physical order (0 = head)");
    } else if (chain->has_expected_modules() && o.module() >= chain->expected_modules()) {
      p.Add(wo.Field("module"), std::to_string(o.module()) + " is not a module of chain '" + o.chain() + "' (0.." +
                                    std::to_string(chain->expected_modules() - 1) + ")");
    } else if (!overridden.emplace(o.chain(), o.module()).second) {
      p.Add(wo, "module " + std::to_string(o.module()) + " of chain '" + o.chain() + "' is overridden twice");
    }
    if (o.action() == snaked::v1::ESTOP_DEFAULT) p.Add(wo.Field("action"), "unset; ESTOP_HOLD or ESTOP_RELEASE");
  }
  const Where wl = ws.Field("command_lifetime_ms");
  if (p.Range(wl, s.command_lifetime_ms(), 10, 60000) && rate_ok &&
      static_cast<uint64_t>(s.command_lifetime_ms()) * control.rate_hz() < 3000) {
    p.Add(wl, std::to_string(s.command_lifetime_ms()) + " ms is shorter than 3 control periods (" +
                  Num(3000.0 / control.rate_hz()) + " ms at " + std::to_string(control.rate_hz()) + " Hz)");
  }
  if (s.module_loss() == snaked::v1::MODULE_LOSS_DEFAULT) p.Add(ws.Field("module_loss"), "unset (ApplyDefaults sets STOP_CHAIN)");
  p.Range(ws.Field("module_loss_cycles"), s.module_loss_cycles(), 1, 1000);

  const Where wg = root.Field("gaits");
  const auto& g = c.gaits();
  if (!GaitKindFromName(g.default_gait())) {
    std::string known;
    for (int k = 0; k < gaits::kGaitKindCount; ++k) {
      known += (k ? ", " : "") + std::string(gaits::ToString(static_cast<gaits::GaitKind>(k)));
    }
    p.Add(wg.Field("default_gait"), "'" + g.default_gait() + "' is not a gait (" + known + ")");
  }
  if (velocity_ok) {
    p.Positive(wg.Field("max_joint_velocity_rad_s"), g.max_joint_velocity_rad_s(), s.joint_velocity().max_rad_s());
  }
  p.Range(wg.Field("blend_time_s"), g.blend_time_s(), 0, 60);
  p.Range(wg.Field("module_position_kp_nm_per_rad"), g.module_position_kp_nm_per_rad(), 0, 1000);
  p.Range(wg.Field("module_position_kd_nms_per_rad"), g.module_position_kd_nms_per_rad(), 0, 100);
  p.Range(wg.Field("module_velocity_kp_nms_per_rad"), g.module_velocity_kp_nms_per_rad(), 0, 1000);

  const Where wlog = root.Field("log");
  const auto& log = c.log();
  if (log.directory().empty()) p.Add(wlog.Field("directory"), "empty");
  p.Range(wlog.Field("max_age_days"), log.max_age_days(), 0, 3650);
  if (log.max_size_mb() != 0) p.Range(wlog.Field("max_size_mb"), log.max_size_mb(), 16, 1048576);

  const Where wcli = root.Field("cli");
  const auto& cli = c.cli();
  const Where wsock = wcli.Field("socket_path");
  if (cli.socket_path().empty()) {
    p.Add(wsock, "empty");
  } else if (cli.socket_path().size() >= sizeof(sockaddr_un::sun_path)) {
    p.Add(wsock, std::to_string(cli.socket_path().size()) + " bytes; a Unix socket path must be shorter than " +
                     std::to_string(sizeof(sockaddr_un::sun_path)));
  }
  uint32_t mode = 0;
  const Where wmode = wcli.Field("mode");
  if (!ParseMode(cli.mode(), &mode)) {
    p.Add(wmode, "'" + cli.mode() + "' is not an octal mode such as \"0660\"");
  } else if ((mode & 0600) != 0600) {
    p.Add(wmode, "'" + cli.mode() + "' lacks owner read and write (0600): the daemon could not use its own socket");
  } else if ((mode & 0002) != 0) {
    p.Add(wmode, "'" + cli.mode() + "' lets every local user connect and command the robot; use group access (\"0660\")");
  }
  if (!cli.group().empty() && !ValidGroupName(cli.group())) {
    p.Add(wcli.Field("group"), "'" + cli.group() + "' is not a group name");
  }
}

// ---------------------------------------------------------------------------------------------
// Reload rules.

enum class Rule : uint8_t {
  kLive,          // applied
  kRestart,       // refused: needs a restart (reason given)
  kLiveIfLower,   // a limit: applied when the new value is lower (tighter)
  kLiveIfHigher,  // a limit: applied when the new value is higher (tighter)
};
struct ReloadRule {
  Rule rule;
  std::string_view reason;  // kRestart: why
};

const std::map<std::string, ReloadRule, std::less<>>& ReloadRules() {
  static const std::map<std::string, ReloadRule, std::less<>> rules = {
      {"chains", {Rule::kRestart, "the chains are opened and discovered at start"}},
      {"control.rate_hz", {Rule::kRestart, "the control loop's period, the gains and the buses' schedules are set at start"}},
      {"control.require_realtime_above_hz", {Rule::kRestart, "the control thread is set up at start"}},
      {"control.realtime_priority", {Rule::kRestart, "the control thread is set up at start"}},
      {"control.cpu_affinity", {Rule::kRestart, "the control thread is set up at start"}},
      {"estimator.filter", {Rule::kRestart, "a new filter kind would restart the estimate"}},
      {"estimator.outlier_detection", {Rule::kRestart, "the pose filter is configured at start, on its own thread"}},
      {"estimator.outlier_threshold", {Rule::kRestart, "the pose filter is configured at start, on its own thread"}},
      {"estimator.rate_divider", {Rule::kLive, ""}},
      {"estimator.thermal_model", {Rule::kRestart, "the thermal model is set up at start"}},
      {"estimator.divergence_nis_per_row", {Rule::kRestart, "the pose filter is configured at start, on its own thread"}},
      {"estimator.divergence_after_s", {Rule::kRestart, "the pose filter is configured at start, on its own thread"}},
      {"gaits.default_gait", {Rule::kRestart, "it is the gait the chain starts in"}},
      {"gaits.max_joint_velocity_rad_s", {Rule::kLiveIfLower, ""}},
      {"gaits.blend_time_s", {Rule::kRestart, "the gait generator is built with it at start"}},
      {"gaits.module_position_kp_nm_per_rad", {Rule::kRestart, "the control cycle takes the module gains at start"}},
      {"gaits.module_position_kd_nms_per_rad", {Rule::kRestart, "the control cycle takes the module gains at start"}},
      {"gaits.module_velocity_kp_nms_per_rad", {Rule::kRestart, "the control cycle takes the module gains at start"}},
      {"safety.joint_position.min_rad", {Rule::kLiveIfHigher, ""}},
      {"safety.joint_position.max_rad", {Rule::kLiveIfLower, ""}},
      {"safety.joint_position.strategy", {Rule::kRestart, "a limit's strategy changes only at a restart"}},
      {"safety.joint_velocity.max_rad_s", {Rule::kLiveIfLower, ""}},
      {"safety.joint_velocity.strategy", {Rule::kRestart, "a limit's strategy changes only at a restart"}},
      {"safety.joint_torque.max_nm", {Rule::kLiveIfLower, ""}},
      {"safety.joint_torque.strategy", {Rule::kRestart, "a limit's strategy changes only at a restart"}},
      {"safety.temperature.warn_c", {Rule::kLiveIfLower, ""}},
      {"safety.temperature.max_c", {Rule::kLiveIfLower, ""}},
      {"safety.temperature.strategy", {Rule::kRestart, "a limit's strategy changes only at a restart"}},
      {"safety.estop_action", {Rule::kRestart, "e-stop actions change only at a restart, never while one may be under way"}},
      {"safety.estop_overrides", {Rule::kRestart, "e-stop actions change only at a restart, never while one may be under way"}},
      {"safety.command_lifetime_ms", {Rule::kRestart, "the modules are configured with the command lifetime at start"}},
      // DEGRADE = 1 < STOP_CHAIN = 2: higher is stricter.
      {"safety.module_loss", {Rule::kLiveIfHigher, ""}},
      {"safety.module_loss_cycles", {Rule::kLiveIfLower, ""}},
      {"log.directory", {Rule::kRestart, "the telemetry database is opened at start"}},
      {"log.max_age_days", {Rule::kLive, ""}},
      {"log.max_size_mb", {Rule::kLive, ""}},
      {"log.raw_can", {Rule::kRestart, "the CAN buses are wrapped for recording at start"}},
      {"cli.socket_path", {Rule::kRestart, "the socket is bound at start"}},
      {"cli.mode", {Rule::kLive, ""}},
      {"cli.group", {Rule::kLive, ""}},
  };
  return rules;
}

double NumericValue(const pb::Message& m, const pb::FieldDescriptor* fd) {
  const pb::Reflection* r = m.GetReflection();
  switch (fd->cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_INT32: return r->GetInt32(m, fd);
    case pb::FieldDescriptor::CPPTYPE_INT64: return static_cast<double>(r->GetInt64(m, fd));
    case pb::FieldDescriptor::CPPTYPE_UINT32: return r->GetUInt32(m, fd);
    case pb::FieldDescriptor::CPPTYPE_UINT64: return static_cast<double>(r->GetUInt64(m, fd));
    case pb::FieldDescriptor::CPPTYPE_DOUBLE: return r->GetDouble(m, fd);
    case pb::FieldDescriptor::CPPTYPE_FLOAT: return static_cast<double>(r->GetFloat(m, fd));
    case pb::FieldDescriptor::CPPTYPE_BOOL: return r->GetBool(m, fd) ? 1 : 0;
    case pb::FieldDescriptor::CPPTYPE_ENUM: return r->GetEnumValue(m, fd);
    default: return 0;
  }
}

std::string ValueText(const pb::Message& m, const pb::FieldDescriptor* fd, int index) {
  if (index < 0 && !m.GetReflection()->HasField(m, fd)) return "";
  if (index >= 0 && index >= m.GetReflection()->FieldSize(m, fd)) return "";
  std::string s;
  pb::TextFormat::Printer printer;
  printer.SetSingleLineMode(true);
  printer.PrintFieldValueToString(m, fd, index, &s);
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

/// Copies field `fd` (singular or repeated, as a whole) from `from` to `to`.
void CopyField(const pb::Message& from, pb::Message* to, const pb::FieldDescriptor* fd) {
  const pb::Reflection* rf = from.GetReflection();
  const pb::Reflection* rt = to->GetReflection();
  rt->ClearField(to, fd);
  if (fd->is_repeated()) {
    for (int i = 0; i < rf->FieldSize(from, fd); ++i) {
      switch (fd->cpp_type()) {
        case pb::FieldDescriptor::CPPTYPE_INT32: rt->AddInt32(to, fd, rf->GetRepeatedInt32(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_INT64: rt->AddInt64(to, fd, rf->GetRepeatedInt64(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_UINT32: rt->AddUInt32(to, fd, rf->GetRepeatedUInt32(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_UINT64: rt->AddUInt64(to, fd, rf->GetRepeatedUInt64(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_DOUBLE: rt->AddDouble(to, fd, rf->GetRepeatedDouble(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_FLOAT: rt->AddFloat(to, fd, rf->GetRepeatedFloat(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_BOOL: rt->AddBool(to, fd, rf->GetRepeatedBool(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_ENUM: rt->AddEnumValue(to, fd, rf->GetRepeatedEnumValue(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_STRING: rt->AddString(to, fd, rf->GetRepeatedString(from, fd, i)); break;
        case pb::FieldDescriptor::CPPTYPE_MESSAGE: rt->AddMessage(to, fd)->CopyFrom(rf->GetRepeatedMessage(from, fd, i)); break;
      }
    }
    return;
  }
  if (!rf->HasField(from, fd)) return;
  switch (fd->cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_INT32: rt->SetInt32(to, fd, rf->GetInt32(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_INT64: rt->SetInt64(to, fd, rf->GetInt64(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_UINT32: rt->SetUInt32(to, fd, rf->GetUInt32(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_UINT64: rt->SetUInt64(to, fd, rf->GetUInt64(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_DOUBLE: rt->SetDouble(to, fd, rf->GetDouble(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_FLOAT: rt->SetFloat(to, fd, rf->GetFloat(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_BOOL: rt->SetBool(to, fd, rf->GetBool(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_ENUM: rt->SetEnumValue(to, fd, rf->GetEnumValue(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_STRING: rt->SetString(to, fd, rf->GetString(from, fd)); break;
    case pb::FieldDescriptor::CPPTYPE_MESSAGE: rt->MutableMessage(to, fd)->CopyFrom(rf->GetMessage(from, fd)); break;
  }
}

/// Where an applied change is copied from `next` into the result: a field of the message
/// reached through `parents` (singular message fields from the root). Inside an element of a
/// repeated field, the whole repeated field is the unit (ruled and copied as one).
struct Anchor {
  std::string rule_path;  // the rule's key: the path without indices
  const pb::FieldDescriptor* field = nullptr;
  std::vector<const pb::FieldDescriptor*> parents;
};

struct Diff {
  Anchor anchor;
  ConfigChange change;
  double before_value = 0;  // numeric scalars, for the tightening rules
  double after_value = 0;
};

/// The leaves that differ between a and b: scalars one by one, elements of repeated fields
/// and messages present on one side only as a whole, and the fields of messages (also of
/// elements present on both sides) recursed into.
void Walk(const pb::Message& a, const pb::Message& b, const std::string& prefix,
          std::vector<const pb::FieldDescriptor*>& parents, const Anchor* within, std::vector<Diff>* out) {
  const pb::Descriptor* d = a.GetDescriptor();
  const pb::Reflection* ra = a.GetReflection();
  const pb::Reflection* rb = b.GetReflection();
  for (int i = 0; i < d->field_count(); ++i) {
    const pb::FieldDescriptor* fd = d->field(i);
    const std::string path = prefix.empty() ? fd->name() : prefix + "." + fd->name();
    const Anchor here = within ? *within : Anchor{path, fd, parents};
    if (fd->is_repeated()) {
      const int na = ra->FieldSize(a, fd);
      const int nb = rb->FieldSize(b, fd);
      for (int k = 0; k < std::max(na, nb); ++k) {
        const std::string element = path + "[" + std::to_string(k) + "]";
        if (k < na && k < nb && fd->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
          Walk(ra->GetRepeatedMessage(a, fd, k), rb->GetRepeatedMessage(b, fd, k), element, parents, &here, out);
          continue;
        }
        std::string va = ValueText(a, fd, k);
        std::string vb = ValueText(b, fd, k);
        if (k < na && k < nb && va == vb) continue;
        out->push_back(Diff{here, {element, std::move(va), std::move(vb), ""}, 0, 0});
      }
    } else if (fd->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
      const bool ha = ra->HasField(a, fd);
      const bool hb = rb->HasField(b, fd);
      if (ha != hb) {  // e.g. another transport of a chain
        out->push_back(Diff{here, {path, ValueText(a, fd, -1), ValueText(b, fd, -1), ""}, 0, 0});
      } else if (ha) {
        parents.push_back(fd);
        Walk(ra->GetMessage(a, fd), rb->GetMessage(b, fd), path, parents, within, out);
        parents.pop_back();
      }
    } else {
      std::string va = ValueText(a, fd, -1);
      std::string vb = ValueText(b, fd, -1);
      if (va == vb && ra->HasField(a, fd) == rb->HasField(b, fd)) continue;
      out->push_back(Diff{here, {path, std::move(va), std::move(vb), ""}, NumericValue(a, fd), NumericValue(b, fd)});
    }
  }
}

void SetIfAbsent(bool has, const auto& set) {
  if (!has) set();
}

}  // namespace

// ---------------------------------------------------------------------------------------------

ConfigEnvironment ConfigEnvironment::FromProcess() {
  ConfigEnvironment env;
  // systemd joins several directories with ':'; the first is the unit's own.
  auto first = [](const char* v) {
    std::string s = v ? v : "";
    return s.substr(0, s.find(':'));
  };
  if (const std::string r = first(std::getenv("RUNTIME_DIRECTORY")); !r.empty()) {
    env.runtime_directory = r;
  } else {
    env.cli_group = "";
  }
  if (const std::string s = first(std::getenv("STATE_DIRECTORY")); !s.empty()) env.state_directory = s;
  return env;
}

void ApplyDefaults(DaemonConfig* c, const ConfigEnvironment& env) {
  if (c->chains_size() == 0) {
    Chain* sim = c->add_chains();
    sim->set_name(std::string(kSimChainName));
    sim->mutable_sim();
  }
  for (int i = 0; i < c->chains_size(); ++i) {
    Chain* ch = c->mutable_chains(i);
    SetIfAbsent(ch->has_name(), [&] { ch->set_name("chain" + std::to_string(i)); });
    if (ch->transport_case() == Chain::TRANSPORT_NOT_SET) ch->mutable_sim();
    SetIfAbsent(ch->has_manifest_file(),
                [&] { ch->set_manifest_file(env.state_directory + "/manifests/" + ch->name() + ".manifest"); });
    SetIfAbsent(ch->has_discovery_timeout_s(), [&] { ch->set_discovery_timeout_s(2.0); });
    switch (ch->transport_case()) {
      case Chain::kSim: {
        SimTransport* s = ch->mutable_sim();
        SetIfAbsent(s->has_modules(), [&] { s->set_modules(kDefaultSimModules); });
        SetIfAbsent(s->has_seed(), [&] { s->set_seed(1); });
        if (s->link() == SimTransport::LINK_DEFAULT) s->set_link(SimTransport::UDP);
        SetIfAbsent(s->has_can_cycle_divider(), [&] { s->set_can_cycle_divider(1); });
        SetIfAbsent(s->has_udp_first_address(), [&] { s->set_udp_first_address("127.0.0.10"); });
        SetIfAbsent(s->has_udp_port(), [&] { s->set_udp_port(7100); });
        SetIfAbsent(s->has_tcp_port(), [&] { s->set_tcp_port(7102); });
        SetIfAbsent(ch->has_expected_modules(), [&] { ch->set_expected_modules(s->modules()); });
        break;
      }
      case Chain::kUdp: {
        auto* u = ch->mutable_udp();
        SetIfAbsent(u->has_port(), [&] { u->set_port(7100); });
        if (u->addresses_size() == 0 && u->multicast_groups_size() == 0) u->add_multicast_groups("239.255.83.78");
        SetIfAbsent(u->has_discovery_port(), [&] { u->set_discovery_port(7101); });
        SetIfAbsent(u->has_local_address(), [&] { u->set_local_address("0.0.0.0"); });
        SetIfAbsent(u->has_multicast_interface(), [&] { u->set_multicast_interface("0.0.0.0"); });
        SetIfAbsent(u->has_busy_poll(), [&] { u->set_busy_poll(false); });
        break;
      }
      case Chain::kTcp: {
        auto* t = ch->mutable_tcp();
        SetIfAbsent(t->has_port(), [&] { t->set_port(7102); });
        SetIfAbsent(t->has_connect_timeout_s(), [&] { t->set_connect_timeout_s(1.0); });
        SetIfAbsent(t->has_reconnect_period_s(), [&] { t->set_reconnect_period_s(0.2); });
        break;
      }
      case Chain::kCan: {
        auto* can = ch->mutable_can();
        SetIfAbsent(can->has_bitrate_bps(), [&] { can->set_bitrate_bps(1000000); });
        SetIfAbsent(can->has_cycle_divider(), [&] { can->set_cycle_divider(1); });
        SetIfAbsent(can->has_fd(), [&] { can->set_fd(false); });
        SetIfAbsent(can->has_lss_window_ms(), [&] { can->set_lss_window_ms(can->hub_socket().empty() ? 2.0 : 10.0); });
        break;
      }
      case Chain::kSerial: {
        auto* s = ch->mutable_serial();
        SetIfAbsent(s->has_baud(), [&] { s->set_baud(1000000); });
        break;
      }
      case Chain::TRANSPORT_NOT_SET: break;
    }
  }

  auto* control = c->mutable_control();
  SetIfAbsent(control->has_rate_hz(), [&] { control->set_rate_hz(kDefaultRateHz); });
  SetIfAbsent(control->has_require_realtime_above_hz(), [&] { control->set_require_realtime_above_hz(0); });
  SetIfAbsent(control->has_realtime_priority(), [&] { control->set_realtime_priority(80); });

  auto* est = c->mutable_estimator();
  if (est->filter() == Estimator::FILTER_DEFAULT) est->set_filter(Estimator::SSUKF);
  SetIfAbsent(est->has_outlier_detection(), [&] { est->set_outlier_detection(true); });
  SetIfAbsent(est->has_outlier_threshold(), [&] { est->set_outlier_threshold(50); });
  SetIfAbsent(est->has_thermal_model(), [&] { est->set_thermal_model(true); });
  SetIfAbsent(est->has_divergence_nis_per_row(), [&] { est->set_divergence_nis_per_row(10); });
  SetIfAbsent(est->has_divergence_after_s(), [&] { est->set_divergence_after_s(1); });
  // The filter at about 50 Hz: its noise model is per second and was tuned at the thesis's
  // 20 Hz; run every cycle at 500 Hz it costs a fifth of a core and squeezes the group I/O's
  // window for nothing the gaits use.
  SetIfAbsent(est->has_rate_divider(), [&] {
    est->set_rate_divider(DefaultRateDivider(control->rate_hz()));
  });

  auto* g = c->mutable_gaits();
  SetIfAbsent(g->has_default_gait(), [&] { g->set_default_gait("serpenoid"); });
  SetIfAbsent(g->has_max_joint_velocity_rad_s(), [&] { g->set_max_joint_velocity_rad_s(kDefaultJointVelocityRadS); });
  SetIfAbsent(g->has_blend_time_s(), [&] { g->set_blend_time_s(1.0); });
  SetIfAbsent(g->has_module_position_kp_nm_per_rad(), [&] { g->set_module_position_kp_nm_per_rad(5.0); });
  SetIfAbsent(g->has_module_position_kd_nms_per_rad(), [&] { g->set_module_position_kd_nms_per_rad(0.0); });
  SetIfAbsent(g->has_module_velocity_kp_nms_per_rad(), [&] { g->set_module_velocity_kp_nms_per_rad(0.5); });

  auto* s = c->mutable_safety();
  auto default_strategy = [](auto* limit, LimitStrategy strategy) {
    if (limit->strategy() == snaked::v1::STRATEGY_DEFAULT) limit->set_strategy(strategy);
  };
  auto* pos = s->mutable_joint_position();
  SetIfAbsent(pos->has_min_rad(), [&] { pos->set_min_rad(-std::numbers::pi / 2); });
  SetIfAbsent(pos->has_max_rad(), [&] { pos->set_max_rad(std::numbers::pi / 2); });
  default_strategy(pos, snaked::v1::CLAMP);
  auto* vel = s->mutable_joint_velocity();
  SetIfAbsent(vel->has_max_rad_s(), [&] { vel->set_max_rad_s(kDefaultJointVelocityRadS); });
  default_strategy(vel, snaked::v1::CLAMP);
  auto* torque = s->mutable_joint_torque();
  SetIfAbsent(torque->has_max_nm(), [&] { torque->set_max_nm(7.0); });
  default_strategy(torque, snaked::v1::CLAMP);
  auto* temp = s->mutable_temperature();
  SetIfAbsent(temp->has_warn_c(), [&] { temp->set_warn_c(85); });
  SetIfAbsent(temp->has_max_c(), [&] { temp->set_max_c(95); });
  default_strategy(temp, snaked::v1::STOP);
  if (s->estop_action() == snaked::v1::ESTOP_DEFAULT) s->set_estop_action(snaked::v1::ESTOP_HOLD);
  SetIfAbsent(s->has_command_lifetime_ms(), [&] { s->set_command_lifetime_ms(250); });
  if (s->module_loss() == snaked::v1::MODULE_LOSS_DEFAULT) s->set_module_loss(snaked::v1::STOP_CHAIN);
  SetIfAbsent(s->has_module_loss_cycles(), [&] { s->set_module_loss_cycles(10); });

  auto* log = c->mutable_log();
  SetIfAbsent(log->has_directory(), [&] { log->set_directory(env.state_directory + "/log"); });
  SetIfAbsent(log->has_max_age_days(), [&] { log->set_max_age_days(30); });
  SetIfAbsent(log->has_max_size_mb(), [&] { log->set_max_size_mb(1024); });
  SetIfAbsent(log->has_raw_can(), [&] { log->set_raw_can(false); });

  auto* cli = c->mutable_cli();
  SetIfAbsent(cli->has_socket_path(), [&] { cli->set_socket_path(env.runtime_directory + "/snaked.sock"); });
  SetIfAbsent(cli->has_mode(), [&] { cli->set_mode("0660"); });
  SetIfAbsent(cli->has_group(), [&] { cli->set_group(env.cli_group); });
}

void ValidateConfig(const DaemonConfig& config, std::string_view source) {
  Problems p(source);
  Validate(config, nullptr, p);
  if (!p.empty()) throw std::invalid_argument(JoinLines(p.lines()));
}

DaemonConfig ParseConfig(std::string_view text, std::string_view file_name, const ConfigEnvironment& env) {
  DaemonConfig config;
  pb::TextFormat::Parser parser;
  CollectErrors errors(file_name);
  pb::TextFormat::ParseInfoTree tree;
  parser.RecordErrorsTo(&errors);
  parser.WriteLocationsTo(&tree);
  if (!parser.ParseFromString(std::string(text), &config)) {
    if (errors.errors().empty()) throw std::invalid_argument(std::string(file_name) + ": does not parse");
    throw std::invalid_argument(JoinLines(errors.errors()));
  }
  ApplyDefaults(&config, env);
  Problems p(file_name);
  Validate(config, &tree, p);
  if (!p.empty()) throw std::invalid_argument(JoinLines(p.lines()));
  return config;
}

DaemonConfig ParseConfig(std::string_view text, std::string_view file_name) {
  return ParseConfig(text, file_name, ConfigEnvironment::FromProcess());
}

DaemonConfig LoadConfig(const std::filesystem::path& path, const ConfigEnvironment& env) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(path.string() + ": cannot be read");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw std::invalid_argument(path.string() + ": read error");
  return ParseConfig(ss.str(), path.string(), env);
}

DaemonConfig LoadConfig(const std::filesystem::path& path) { return LoadConfig(path, ConfigEnvironment::FromProcess()); }

DaemonConfig DefaultSimConfig(const ConfigEnvironment& env) {
  DaemonConfig c;
  ApplyDefaults(&c, env);
  return c;
}

DaemonConfig DefaultSimConfig() { return DefaultSimConfig(ConfigEnvironment::FromProcess()); }

DaemonConfig WithEmulatedChain(DaemonConfig config, const ConfigEnvironment& env) {
  config.clear_chains();
  auto* overrides = config.mutable_safety()->mutable_estop_overrides();
  for (int i = overrides->size() - 1; i >= 0; --i) {
    if (overrides->Get(i).chain() != kSimChainName) overrides->DeleteSubrange(i, 1);
  }
  ApplyDefaults(&config, env);
  return config;
}

std::string ToText(const DaemonConfig& config) {
  std::string s;
  pb::TextFormat::PrintToString(config, &s);
  return s;
}

int CheckConfigFile(const std::filesystem::path& path, const ConfigEnvironment& env, std::ostream& out,
                    std::ostream& err) {
  try {
    const DaemonConfig c = LoadConfig(path, env);
    out << path.string() << ": OK: " << c.chains_size() << (c.chains_size() == 1 ? " chain" : " chains") << " (";
    for (int i = 0; i < c.chains_size(); ++i) {
      const auto& ch = c.chains(i);
      const pb::FieldDescriptor* t = ch.GetDescriptor()->FindFieldByNumber(static_cast<int>(ch.transport_case()));
      out << (i ? ", " : "") << ch.name() << ": " << (t ? t->name() : "?") << ", " << ch.expected_modules() << " modules";
    }
    out << "), " << c.control().rate_hz() << " Hz, log " << c.log().directory() << ", socket " << c.cli().socket_path()
        << "\n";
    return 0;
  } catch (const std::invalid_argument& e) {
    err << e.what() << "\n";
    return 1;
  }
}

std::string ReloadPlan::Describe() const {
  if (!changed()) return "no changes";
  std::string s;
  auto line = [&](const char* verb, const ConfigChange& c) {
    if (!s.empty()) s += '\n';
    s += std::string(verb) + " " + c.field + ": " + (c.before.empty() ? "(absent)" : c.before) + " -> " +
         (c.after.empty() ? "(absent)" : c.after);
    if (!c.reason.empty()) s += " (" + c.reason + ")";
  };
  for (const auto& c : applied) line("applied", c);
  for (const auto& c : refused) line("refused", c);
  return s;
}

ReloadPlan PlanReload(const DaemonConfig& running, const DaemonConfig& next) {
  ReloadPlan plan;
  plan.result = running;
  std::vector<Diff> diffs;
  std::vector<const pb::FieldDescriptor*> parents;
  Walk(running, next, "", parents, nullptr, &diffs);
  std::set<std::string> copied;  // a repeated field is copied once, as a whole
  for (auto& d : diffs) {
    const auto it = ReloadRules().find(d.anchor.rule_path);
    bool apply = false;
    // The filter's divider defaults to control.rate_hz / 50: a file that changes the rate (a
    // restart-only field) and leaves the divider out would change it too, which nobody asked
    // for. Taken as following the rate when it is that default.
    const bool divider_follows_rate =
        d.anchor.rule_path == "estimator.rate_divider" && next.control().rate_hz() != running.control().rate_hz() &&
        next.estimator().rate_divider() == DefaultRateDivider(next.control().rate_hz());
    if (it == ReloadRules().end()) {
      d.change.reason = "needs a restart: no reload rule covers this field";
    } else if (divider_follows_rate) {
      d.change.reason = "needs a restart: it is the default for control.rate_hz " +
                        std::to_string(next.control().rate_hz()) + ", which changes only at a restart";
    } else {
      switch (it->second.rule) {
        case Rule::kLive: apply = true; break;
        case Rule::kRestart: d.change.reason = "needs a restart: " + std::string(it->second.reason); break;
        case Rule::kLiveIfLower:
          apply = d.after_value <= d.before_value;
          if (!apply) d.change.reason = "needs a restart: it loosens a safety limit (only tightening applies live)";
          break;
        case Rule::kLiveIfHigher:
          apply = d.after_value >= d.before_value;
          if (!apply) d.change.reason = "needs a restart: it loosens a safety limit (only tightening applies live)";
          break;
      }
    }
    if (!apply) {
      plan.refused.push_back(d.change);
      continue;
    }
    pb::Message* target = &plan.result;
    const pb::Message* source = &next;
    for (const auto* p : d.anchor.parents) {
      target = target->GetReflection()->MutableMessage(target, p);
      source = &source->GetReflection()->GetMessage(*source, p);
    }
    if (copied.insert(d.anchor.rule_path).second) CopyField(*source, target, d.anchor.field);
    plan.applied.push_back(d.change);
  }
  if (!plan.applied.empty()) {
    try {
      ValidateConfig(plan.result, "reloaded configuration");
    } catch (const std::invalid_argument& e) {
      std::string first = e.what();
      first = first.substr(0, first.find('\n'));
      for (auto& c : plan.applied) {
        c.reason = "refused with the rest: the live-safe changes alone would leave an inconsistent configuration (" +
                   first + ")";
        plan.refused.push_back(c);
      }
      plan.applied.clear();
      plan.result = running;
    }
  }
  return plan;
}

std::vector<std::string> ReloadRuleFields() {
  std::vector<std::string> out;
  for (const auto& [path, rule] : ReloadRules()) out.push_back(path);
  return out;
}

}  // namespace snake::daemon
