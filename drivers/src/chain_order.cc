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

ChainOrder OrderChain(const std::vector<ModuleReport>& modules, int expected_count, bool segment) {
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
  struct Missing {
    uint32_t serial;    // the neighbour that did not answer
    uint32_t reporter;  // who reports it
    bool distal;        // on the reporter's distal port
  };
  std::vector<Missing> missing;  // judged once the order is known (segment mode)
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
        if (reported_missing.insert(n->serial).second) missing.push_back({n->serial, serial, distal});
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
  // Missing neighbours: errors, except beyond a segment's ends in segment mode (judged below,
  // once the order is known).
  const auto reported = [&](const Missing& x) {
    return "module " + Hex(x.serial) + " is reported as the " + (x.distal ? "distal" : "proximal") + " neighbour of " +
           name(x.reporter);
  };
  if (!segment) {
    for (const Missing& x : missing) issue(IssueKind::kMissingModule, true, reported(x) + " but did not answer discovery");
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
  if (segment) {
    for (const Missing& x : missing) {
      const std::vector<uint32_t>* seg = out.segments.size() == 1 ? &out.segments[0] : nullptr;
      const bool at_head = seg != nullptr && !x.distal && x.reporter == seg->front();
      const bool at_tail = seg != nullptr && x.distal && x.reporter == seg->back();
      if (at_head) out.beyond_head = x.serial;
      if (at_tail) out.beyond_tail = x.serial;
      issue(IssueKind::kMissingModule, !(at_head || at_tail),
            reported(x) +
                (at_head   ? " and is beyond this chain's head end (the previous chain's)"
                 : at_tail ? " and is beyond this chain's tail end (the next chain's)"
                           : " but did not answer discovery, and is not beyond this segment's ends"));
    }
  }
  const bool errors = std::any_of(out.issues.begin(), out.issues.end(), [](const OrderIssue& i) { return i.error; });
  if (!errors && out.segments.size() == 1) out.order = out.segments[0];
  return out;
}

std::string SegmentJoins(const std::vector<SegmentEnds>& chains) {
  std::string out;
  const auto add = [&](const std::string& line) { out += (out.empty() ? "" : "\n") + line; };
  if (chains.empty()) return "no chains";
  if (chains.front().beyond_head) {
    add("chain '" + chains.front().chain + "' is first, but its first module " + Hex(chains.front().first_serial) +
        " reports " + Hex(*chains.front().beyond_head) + " before it: the snake's head end is on another chain");
  }
  if (chains.back().beyond_tail) {
    add("chain '" + chains.back().chain + "' is last, but its last module " + Hex(chains.back().last_serial) +
        " reports " + Hex(*chains.back().beyond_tail) + " after it: the snake's tail end is on another chain");
  }
  for (size_t i = 0; i + 1 < chains.size(); ++i) {
    const SegmentEnds& a = chains[i];
    const SegmentEnds& b = chains[i + 1];
    const std::string where = "chains '" + a.chain + "' and '" + b.chain + "'";
    if (a.beyond_tail && *a.beyond_tail != b.first_serial) {
      add(where + " do not join: " + Hex(a.last_serial) + " (last of '" + a.chain + "') reports " +
          Hex(*a.beyond_tail) + " after it, and '" + b.chain + "' starts at " + Hex(b.first_serial));
    }
    if (b.beyond_head && *b.beyond_head != a.last_serial) {
      add(where + " do not join: " + Hex(b.first_serial) + " (first of '" + b.chain + "') reports " +
          Hex(*b.beyond_head) + " before it, and '" + a.chain + "' ends at " + Hex(a.last_serial));
    }
    if (!a.beyond_tail && !b.beyond_head) {
      add(where + ": neither end reports the other (" + Hex(a.last_serial) + " has no distal neighbour, " +
          Hex(b.first_serial) + " no proximal one), so the order of the chains is not confirmed");
    }
  }
  return out;
}

}  // namespace snake::drivers
