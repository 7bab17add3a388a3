#include "snake/drivers/discovery.h"

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <map>
#include <set>
#include <stdexcept>

#include "snake/protocol/meta_codec.h"

namespace snake::drivers {
namespace {

constexpr uint32_t kBroadcastSerial = 0xffffffffu;
constexpr uint32_t kMaxRangeSize = 4096;

bool ParseIpv4(const std::string& s, uint32_t* out) {
  unsigned a, b, c, d;
  char tail;
  if (std::sscanf(s.c_str(), "%u.%u.%u.%u%c", &a, &b, &c, &d, &tail) != 4) return false;
  if (a > 255 || b > 255 || c > 255 || d > 255) return false;
  *out = (a << 24) | (b << 16) | (c << 8) | d;
  return true;
}

std::string Dotted(uint32_t v) {
  return std::to_string(v >> 24) + "." + std::to_string((v >> 16) & 255) + "." + std::to_string((v >> 8) & 255) + "." +
         std::to_string(v & 255);
}

std::string Hex(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

std::optional<NeighborReport> Neighbor(const snake::v1::Info& info, bool distal) {
  if (distal ? !info.has_distal() : !info.has_proximal()) return std::nullopt;
  const snake::v1::Neighbor& n = distal ? info.distal() : info.proximal();
  if (!n.has_identity() || !n.identity().has_serial()) return std::nullopt;
  NeighborReport r;
  r.serial = n.identity().serial();
  r.remote_port = n.remote_port() == snake::v1::PORT_DISTAL ? PortName::kDistal : PortName::kProximal;
  r.link_invalid = n.link_invalid();
  return r;
}

int64_t SecondsToNs(double s) { return static_cast<int64_t>(s * 1e9); }

}  // namespace

AddressRange ParseAddressRange(const std::string& text) {
  const auto bad = [&](const std::string& why) {
    return std::invalid_argument("address '" + text + "': " + why);
  };
  std::string s = text;
  AddressRange r;
  const size_t colon = s.rfind(':');
  if (colon != std::string::npos) {
    const std::string port = s.substr(colon + 1);
    char* end = nullptr;
    const unsigned long p = std::strtoul(port.c_str(), &end, 10);
    if (port.empty() || *end != '\0' || p == 0 || p > 65535) throw bad("port '" + port + "' is not in 1..65535");
    r.port = static_cast<uint16_t>(p);
    s = s.substr(0, colon);
  }
  const size_t dash = s.find('-');
  const std::string first = s.substr(0, dash);
  if (!ParseIpv4(first, &r.first_ipv4)) throw bad("'" + first + "' is not an IPv4 address a.b.c.d");
  r.last_ipv4 = r.first_ipv4;
  if (dash != std::string::npos) {
    const std::string last = s.substr(dash + 1);
    if (last.find('.') == std::string::npos) {
      char* end = nullptr;
      const unsigned long octet = std::strtoul(last.c_str(), &end, 10);
      if (last.empty() || *end != '\0' || octet > 255) throw bad("range end '" + last + "' is not an octet 0..255");
      r.last_ipv4 = (r.first_ipv4 & 0xffffff00u) | static_cast<uint32_t>(octet);
    } else if (!ParseIpv4(last, &r.last_ipv4)) {
      throw bad("range end '" + last + "' is not an IPv4 address");
    }
    if (r.last_ipv4 < r.first_ipv4) throw bad("range end is before its start");
    if (r.last_ipv4 - r.first_ipv4 >= kMaxRangeSize) throw bad("range has more than 4096 addresses");
  }
  return r;
}

std::string AddressText(const MetaAddress& a, bool routed) {
  if (routed) return "serial " + Hex(a.serial);
  return Dotted(a.ipv4) + ":" + std::to_string(a.port);
}

ModuleRecord RecordFromInfo(const snake::v1::Info& info, const MetaAddress& address, int64_t seen_ns) {
  ModuleRecord m;
  const snake::v1::Identity& id = info.identity();
  m.identity.serial = id.serial();
  m.identity.mac = id.mac();
  m.identity.vendor_id = id.vendor_id();
  m.identity.product_code = id.product_code();
  m.identity.revision = id.revision();
  m.identity.type = static_cast<uint8_t>(id.type());
  m.address = address;
  m.firmware = info.firmware_version();
  m.boot_count = info.boot_count();
  m.uptime_ms = info.uptime_ms();
  m.last_seen_ns = seen_ns;
  m.proximal = Neighbor(info, false);
  m.distal = Neighbor(info, true);
  return m;
}

std::string DiscoveryResult::Summary() const {
  std::string s = std::to_string(modules.size()) + " module(s) answered in " + std::to_string(rounds) + " round(s), " +
                  std::to_string(static_cast<int>(elapsed_s * 1000)) + " ms\n";
  if (!silent_addresses.empty()) {
    s += std::to_string(silent_addresses.size()) + " address(es) did not answer:";
    for (size_t i = 0; i < silent_addresses.size() && i < 16; ++i) s += " " + silent_addresses[i];
    if (silent_addresses.size() > 16) s += " ...";
    s += "\n";
  }
  for (const std::string& p : problems) s += p + "\n";
  s += order.Summary();
  return s;
}

DiscoveryResult Discover(MetaLink& link, const DiscoveryOptions& o, TimeSource& time) {
  if (!(o.timeout_s > 0)) throw std::invalid_argument("discovery: timeout_s must be > 0");
  if (!(o.retry_period_s > 0) || o.retry_period_s > o.timeout_s) {
    throw std::invalid_argument("discovery: retry_period_s must be in (0, timeout_s]");
  }
  if (o.expected_count < 0) throw std::invalid_argument("discovery: expected_count must be >= 0");
  std::vector<uint32_t> group_ips;
  for (const std::string& g : o.groups) {
    uint32_t ip = 0;
    if (!ParseIpv4(g, &ip)) throw std::invalid_argument("discovery: group '" + g + "' is not an IPv4 address");
    group_ips.push_back(ip);
  }
  const bool routed = link.routed();

  DiscoveryResult result;
  // Keyed by (serial, address): the same serial at two addresses is a duplicate to report.
  std::map<std::pair<uint32_t, std::string>, size_t> index;
  std::set<uint64_t> answered_addresses;  // ip << 16 | port
  std::vector<MetaAddress> direct;
  for (const AddressRange& r : o.addresses) {
    for (uint64_t ip = r.first_ipv4; ip <= r.last_ipv4; ++ip) {
      direct.push_back(MetaAddress{static_cast<uint32_t>(ip), r.port != 0 ? r.port : o.module_port, 0});
    }
  }

  snake::v1::MetaMessage request;
  snake::v1::MetaMessage reply;
  std::vector<uint8_t> buffer(protocol::kMaxMetaBytes);
  uint32_t sequence = 1;
  const auto encode = [&](uint32_t destination) -> std::span<const uint8_t> {
    request.Clear();
    snake::v1::Header* h = request.mutable_header();
    h->set_protocol_version(snake::v1::PROTOCOL_VERSION_1);
    h->set_sequence(sequence++);
    h->set_client_id(o.client_id);
    h->set_host_tx_time_us(static_cast<uint64_t>(time.NowNs() / 1000));
    if (routed) h->set_destination_serial(destination);
    request.mutable_request()->set_info(true);
    const protocol::MetaResult r = protocol::EncodeMeta(request, buffer);
    return std::span<const uint8_t>(buffer.data(), r.ok() ? r.size : 0);
  };

  const int64_t start = time.NowNs();
  const int64_t end = start + SecondsToNs(o.timeout_s);
  int64_t complete_since = -1;
  for (;;) {
    const int64_t now = time.NowNs();
    if (now >= end) break;
    if (complete_since >= 0 && now - complete_since >= SecondsToNs(o.settle_s)) break;
    ++result.rounds;
    // Ask everyone not yet complete: on serial one broadcast reaches all; on UDP the groups
    // plus every direct address that has not answered plus every module still lacking a
    // neighbour report (a module that booted recently has not heard its neighbours yet).
    if (routed) {
      // Every module answers a broadcast, and all answers share the tail's link (16 Info
      // replies are about 25 ms at 1 Mbaud): rebroadcasting each round would pile replies up
      // faster than the link drains them. Broadcast now and then; ask the incomplete directly.
      if (result.rounds % 10 == 1) {
        link.Send(MetaAddress{}, encode(kBroadcastSerial));
      } else {
        for (const ModuleRecord& m : result.modules) {
          if (!m.proximal || !m.distal) link.Send(m.address, encode(m.identity.serial));
        }
      }
    } else {
      for (uint32_t g : group_ips) link.Send(MetaAddress{g, o.discovery_port, 0}, encode(0));
      for (const MetaAddress& a : direct) {
        if (!answered_addresses.count((uint64_t{a.ipv4} << 16) | a.port)) link.Send(a, encode(0));
      }
      if (result.rounds > 1) {
        for (const ModuleRecord& m : result.modules) {
          if (!m.proximal || !m.distal) link.Send(m.address, encode(0));
        }
      }
    }
    const int64_t round_end = std::min(end, time.NowNs() + SecondsToNs(o.retry_period_s));
    bool changed = false;
    for (;;) {
      MetaRx rx;
      if (!link.Receive(&rx)) {
        const int64_t t = time.NowNs();
        if (t >= round_end) break;
        if (complete_since >= 0 && t - complete_since >= SecondsToNs(o.settle_s)) break;
        link.WaitReadable(round_end);
        continue;
      }
      const protocol::MetaResult r = protocol::DecodeMeta(rx.payload, &reply);
      const MetaAddress from{rx.source_ipv4, rx.source_port, reply.header().source_serial()};
      const std::string from_text = AddressText(from, routed);
      if (!r.ok()) {
        result.problems.push_back("undecodable reply from " + from_text + ": " + r.ToString());
        continue;
      }
      if (reply.has_rejection()) {
        result.problems.push_back("info request rejected by " + from_text + ": " + reply.rejection().detail());
        continue;
      }
      if (!reply.has_info()) continue;  // not an answer to discovery (e.g. a late feedback)
      if (!reply.info().has_identity() || !reply.info().identity().has_serial()) {
        result.problems.push_back("info from " + from_text + " has no identity.serial");
        continue;
      }
      if (routed && reply.info().identity().serial() != reply.header().source_serial()) {
        result.problems.push_back("info from " + from_text + " names serial " + Hex(reply.info().identity().serial()));
        continue;
      }
      answered_addresses.insert((uint64_t{from.ipv4} << 16) | from.port);
      ModuleRecord rec = RecordFromInfo(reply.info(), from, rx.rx_ns);
      rec.address_text = from_text;
      const auto key = std::make_pair(rec.identity.serial, from_text);
      const auto it = index.find(key);
      if (it == index.end()) {
        index.emplace(key, result.modules.size());
        result.modules.push_back(std::move(rec));
        changed = true;
      } else {
        ModuleRecord& known = result.modules[it->second];
        changed |= known.proximal.has_value() != rec.proximal.has_value() ||
                   known.distal.has_value() != rec.distal.has_value();
        known = std::move(rec);
      }
    }
    if (changed || complete_since < 0) {
      std::vector<ModuleReport> reports;
      for (const ModuleRecord& m : result.modules) {
        reports.push_back({m.identity.serial, m.identity.type, m.address_text, m.proximal, m.distal});
      }
      result.order = OrderChain(reports, o.expected_count, o.segment);
      const bool count_ok = o.expected_count <= 0 || static_cast<int>(result.modules.size()) >= o.expected_count;
      if (result.order.complete() && count_ok) {
        if (complete_since < 0) complete_since = time.NowNs();
      } else {
        complete_since = -1;
      }
    }
  }
  for (const MetaAddress& a : direct) {
    if (!answered_addresses.count((uint64_t{a.ipv4} << 16) | a.port)) result.silent_addresses.push_back(AddressText(a, false));
  }
  result.elapsed_s = static_cast<double>(time.NowNs() - start) * 1e-9;
  return result;
}

const char* ToString(ChainEvent::Kind k) {
  switch (k) {
    case ChainEvent::Kind::kNew: return "new";
    case ChainEvent::Kind::kLost: return "lost";
    case ChainEvent::Kind::kRejoined: return "rejoined";
    case ChainEvent::Kind::kIdentityChanged: return "identity_changed";
    case ChainEvent::Kind::kMoved: return "moved";
    case ChainEvent::Kind::kRebooted: return "rebooted";
  }
  return "?";
}

std::string RefreshResult::Summary() const {
  std::string s;
  for (const ChainEvent& e : events) s += std::string(e.error ? "error: " : "") + ToString(e.kind) + ": " + e.message + "\n";
  s += order.Summary();
  return s;
}

RefreshResult RefreshRegistry(Registry& registry, const DiscoveryResult& discovery, int expected_count,
                              bool segment) {
  RefreshResult out;
  std::set<uint32_t> answered;
  std::vector<std::pair<uint32_t, int>> before;
  for (const ModuleRecord& m : registry.modules()) before.emplace_back(m.identity.serial, m.chain_index);
  for (const ModuleRecord& seen : discovery.modules) {
    answered.insert(seen.identity.serial);
    const ModuleRecord* known = registry.Find(seen.identity.serial);
    if (known == nullptr) {
      out.events.push_back({ChainEvent::Kind::kNew, seen.identity.serial, registry.armed(),
                            "module " + Hex(seen.identity.serial) + " at " + seen.address_text + " is new"});
      registry.Update(seen);
      continue;
    }
    const bool identity_changed = !(known->identity == seen.identity);
    const bool moved = !known->address_text.empty() && known->address_text != seen.address_text;
    const bool rebooted = known->boot_count != 0 && seen.boot_count > known->boot_count;
    const bool was_stale = known->stale;
    const std::optional<std::string> problem = registry.Update(seen);
    const std::string text = problem.value_or("module " + Hex(seen.identity.serial));
    if (identity_changed) {
      out.events.push_back({ChainEvent::Kind::kIdentityChanged, seen.identity.serial, true, text});
    } else if (moved) {
      out.events.push_back({ChainEvent::Kind::kMoved, seen.identity.serial, registry.armed(), text});
    } else if (rebooted) {
      out.events.push_back({ChainEvent::Kind::kRebooted, seen.identity.serial, false, text});
    } else if (was_stale) {
      out.events.push_back({ChainEvent::Kind::kRejoined, seen.identity.serial, false,
                            text + " (identity checked: serial, MAC, vendor, product, revision and type match)"});
    }
  }
  for (const ModuleRecord& m : registry.modules()) {
    if (!m.stale && !answered.count(m.identity.serial)) {
      out.events.push_back({ChainEvent::Kind::kLost, m.identity.serial, registry.armed(),
                            "module " + Hex(m.identity.serial) + " (" + m.address_text + ", index " +
                                std::to_string(m.chain_index) + ") did not answer"});
    }
  }
  // Mark exactly the modules that did not answer as stale.
  int64_t newest = 0;
  for (const ModuleRecord& m : registry.modules()) newest = std::max(newest, m.last_seen_ns);
  for (const ModuleRecord& m : discovery.modules) newest = std::max(newest, m.last_seen_ns);
  int64_t oldest_answer = newest;
  for (const ModuleRecord& m : discovery.modules) oldest_answer = std::min(oldest_answer, m.last_seen_ns);
  registry.MarkStale(discovery.modules.empty() ? INT64_MAX : oldest_answer);
  out.order = registry.Number(expected_count, segment);
  for (const auto& [serial, index] : before) {
    const ModuleRecord* m = registry.Find(serial);
    if (m != nullptr && m->chain_index != index && index >= 0) out.renumbered = true;
  }
  return out;
}

}  // namespace snake::drivers
