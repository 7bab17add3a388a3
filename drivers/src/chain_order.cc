#include "snake/drivers/chain_order.h"

#include <algorithm>
#include <cstdio>
#include <map>
#include <set>

namespace snake::drivers {
namespace {

std::string Hex(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

}  // namespace

bool ChainOrder::has(IssueKind k) const {
  return std::any_of(issues.begin(), issues.end(), [k](const OrderIssue& i) { return i.kind == k; });
}

std::string ChainOrder::Summary() const {
  std::string s;
  for (const OrderIssue& i : issues) s += std::string(i.error ? "error: " : "warning: ") + i.message + "\n";
  return s;
}

ChainOrder OrderChain(const std::vector<ModuleReport>& modules, int expected_count) {
  ChainOrder out;
  const auto issue = [&](IssueKind k, bool error, std::string m) { out.issues.push_back({k, error, std::move(m)}); };
  std::map<uint32_t, const ModuleReport*> by_serial;
  for (const ModuleReport& m : modules) {
    const auto [it, fresh] = by_serial.emplace(m.serial, &m);
    if (!fresh) {
      issue(IssueKind::kDuplicateIdentity, true,
            "serial " + Hex(m.serial) + " is reported by two modules (" + it->second->address + " and " + m.address + ")");
    }
  }
  const auto name = [&](uint32_t serial) {
    const auto it = by_serial.find(serial);
    return Hex(serial) + (it != by_serial.end() && !it->second->address.empty() ? " (" + it->second->address + ")" : "");
  };
  if (expected_count > 0 && static_cast<int>(by_serial.size()) != expected_count) {
    issue(IssueKind::kCountMismatch, true,
          "found " + std::to_string(by_serial.size()) + " modules, expected " + std::to_string(expected_count));
  }
  // Successor and predecessor from each side's view.
  std::map<uint32_t, uint32_t> next, prev;
  std::set<uint32_t> reported_missing;
  for (const auto& [serial, m] : by_serial) {
    for (const bool distal : {true, false}) {
      const std::optional<NeighborReport>& n = distal ? m->distal : m->proximal;
      if (!n) continue;
      const char* my_port = distal ? "distal" : "proximal";
      const PortName expected_remote = distal ? PortName::kProximal : PortName::kDistal;
      if (n->link_invalid || n->remote_port != expected_remote) {
        issue(IssueKind::kReversedLink, true,
              "the link from " + name(serial) + "'s " + my_port + " port arrives on " + name(n->serial) + "'s " +
                  (n->remote_port == PortName::kDistal ? "distal" : "proximal") +
                  " port: a reversed module or miswired link");
        continue;
      }
      const auto other = by_serial.find(n->serial);
      if (other == by_serial.end()) {
        if (reported_missing.insert(n->serial).second) {
          issue(IssueKind::kMissingModule, true,
                "module " + Hex(n->serial) + " is reported as the " + my_port + " neighbour of " + name(serial) +
                    " but did not answer discovery");
        }
        continue;
      }
      const std::optional<NeighborReport>& back = distal ? other->second->proximal : other->second->distal;
      const uint32_t from = distal ? serial : n->serial;
      const uint32_t to = distal ? n->serial : serial;
      if (back && back->serial != serial) {
        if (distal) {
          issue(IssueKind::kDisagreement, true,
                name(serial) + " reports " + name(n->serial) + " on its distal port, but " + name(n->serial) +
                    " reports " + name(back->serial) + " on its proximal port");
        }
        continue;
      }
      if (!back) {
        issue(IssueKind::kOneSided, false,
              "the link " + name(from) + " -> " + name(to) + " is reported by " + name(serial) + " only");
      }
      next[from] = to;
      prev[to] = from;
    }
  }
  // Segments: follow successors from every module without a predecessor.
  std::set<uint32_t> placed;
  for (const auto& [serial, m] : by_serial) {
    if (prev.count(serial)) continue;
    std::vector<uint32_t> seg;
    for (uint32_t s = serial;;) {
      seg.push_back(s);
      placed.insert(s);
      const auto it = next.find(s);
      if (it == next.end() || placed.count(it->second)) break;
      s = it->second;
    }
    out.segments.push_back(std::move(seg));
  }
  // Report order: the segment that starts at the head module first, the one that ends at the
  // tail module last, the others by their first serial (stable across runs).
  const auto rank = [&](const std::vector<uint32_t>& seg) {
    if (by_serial[seg.front()]->type == 1) return 0;
    if (by_serial[seg.back()]->type == 3) return 2;
    return 1;
  };
  std::stable_sort(out.segments.begin(), out.segments.end(),
                   [&](const auto& a, const auto& b) { return rank(a) < rank(b); });
  if (placed.size() < by_serial.size()) {
    std::string ring;
    for (const auto& [serial, m] : by_serial) {
      if (!placed.count(serial)) ring += (ring.empty() ? "" : ", ") + name(serial);
    }
    issue(IssueKind::kCycle, true, "the links form a ring with no head end: " + ring);
  }
  if (out.segments.size() > 1) {
    std::string text = "the chain is broken into " + std::to_string(out.segments.size()) + " segments:";
    for (const auto& seg : out.segments) {
      text += " [" + name(seg.front()) + (seg.size() > 1 ? " .. " + name(seg.back()) : "") + ", " +
              std::to_string(seg.size()) + " modules]";
    }
    issue(IssueKind::kBrokenChain, true, text);
  }
  if (out.segments.size() == 1) {
    const std::vector<uint32_t>& seg = out.segments[0];
    for (size_t i = 0; i < seg.size(); ++i) {
      const uint8_t type = by_serial[seg[i]]->type;
      if (type == 1 && i != 0) issue(IssueKind::kWrongEnd, true, "head module " + name(seg[i]) + " is not at the head end");
      if (type == 3 && i + 1 != seg.size()) {
        issue(IssueKind::kWrongEnd, true, "tail module " + name(seg[i]) + " is not at the tail end");
      }
    }
  }
  const bool errors = std::any_of(out.issues.begin(), out.issues.end(), [](const OrderIssue& i) { return i.error; });
  if (!errors && out.segments.size() == 1) out.order = out.segments[0];
  return out;
}

}  // namespace snake::drivers
