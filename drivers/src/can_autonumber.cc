#include "snake/drivers/can_autonumber.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>
#include <stdexcept>

#include "snake/protocol/object_dictionary.h"

namespace snake::drivers {

namespace canopen = protocol::canopen;
namespace lss = protocol::lss;
namespace od = protocol::od;
using protocol::sdo::Abort;

struct CanAutonumber::Found {
  lss::Identity identity;
  uint8_t previous_node_id = canopen::kUnconfiguredNodeId;  // active node-ID when found
  uint8_t temporary_node_id = 0;
};

namespace {

int64_t ToNs(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

std::string NodeText(uint8_t id) { return "node " + std::to_string(id); }

const char* OrderKindName(IssueKind k) {
  switch (k) {
    case IssueKind::kDuplicateIdentity: return "duplicate identity";
    case IssueKind::kMissingModule: return "missing module";
    case IssueKind::kDisagreement: return "disagreeing neighbour reports";
    case IssueKind::kOneSided: return "one-sided link";
    case IssueKind::kReversedLink: return "reversed link";
    case IssueKind::kBrokenChain: return "broken chain";
    case IssueKind::kCycle: return "ring";
    case IssueKind::kWrongEnd: return "wrong end";
    case IssueKind::kCountMismatch: return "count mismatch";
  }
  return "?";
}

template <typename Issues>
std::string SummaryOf(const Issues& issues) {
  std::string s;
  for (bool errors : {true, false}) {
    for (const CanIssue& i : issues) {
      if (i.error != errors) continue;
      s += errors ? "error: " : "warning: ";
      s += i.message;
      s += "\n";
    }
  }
  return s;
}

}  // namespace

std::string SerialText(uint32_t serial) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", serial);
  return b;
}

const char* ToString(CanIssueKind kind) {
  switch (kind) {
    case CanIssueKind::kChainOrder: return "chain_order";
    case CanIssueKind::kDuplicateNodeId: return "duplicate_node_id";
    case CanIssueKind::kDuplicateIdentity: return "duplicate_identity";
    case CanIssueKind::kNoAnswer: return "no_answer";
    case CanIssueKind::kLssFailed: return "lss_failed";
    case CanIssueKind::kNotBooted: return "not_booted";
    case CanIssueKind::kVerifyFailed: return "verify_failed";
    case CanIssueKind::kArmedRefused: return "armed_refused";
    case CanIssueKind::kIdentityChanged: return "identity_changed";
    case CanIssueKind::kUnknownNode: return "unknown_node";
    case CanIssueKind::kRejoined: return "rejoined";
    case CanIssueKind::kModuleLost: return "module_lost";
    case CanIssueKind::kRebooted: return "rebooted";
    case CanIssueKind::kBusState: return "bus_state";
    case CanIssueKind::kNmtState: return "nmt_state";
    case CanIssueKind::kFault: return "fault";
    case CanIssueKind::kRegistry: return "registry";
    case CanIssueKind::kTooManyModules: return "too_many_modules";
  }
  return "?";
}

bool AutonumberReport::has(CanIssueKind kind) const {
  return std::any_of(issues.begin(), issues.end(), [&](const CanIssue& i) { return i.kind == kind; });
}

bool AutonumberReport::has(IssueKind order_kind) const {
  return std::any_of(issues.begin(), issues.end(), [&](const CanIssue& i) { return i.order_kind == order_kind; });
}

std::vector<uint8_t> AutonumberReport::node_ids() const {
  std::vector<uint8_t> ids;
  if (!ok) return ids;
  for (const CanAssignment& a : assignments) ids.push_back(a.node_id);
  return ids;
}

std::string AutonumberReport::Summary() const { return SummaryOf(issues); }

bool SupervisionReport::has(CanIssueKind kind) const {
  return std::any_of(issues.begin(), issues.end(), [&](const CanIssue& i) { return i.kind == kind; });
}

std::string SupervisionReport::Summary() const { return SummaryOf(issues); }

CanAutonumber::CanAutonumber(CanopenMaster& master, Registry& registry, const Options& options)
    : master_(master), registry_(registry), options_(options), lss_(master, options.lss) {
  if (options_.first_node_id < canopen::kMinNodeId || options_.first_node_id > canopen::kMaxNodeId) {
    throw std::invalid_argument("CanAutonumber::Options::first_node_id: " + std::to_string(options_.first_node_id) +
                                " is outside 1..127");
  }
  if (options_.expected_count > canopen::kMaxNodeId) {
    throw std::invalid_argument("CanAutonumber::Options::expected_count: " + std::to_string(options_.expected_count) +
                                " modules do not fit into 127 node-IDs");
  }
  for (uint8_t id : options_.probe_node_ids) {
    if (id < canopen::kMinNodeId || id > canopen::kMaxNodeId) {
      throw std::invalid_argument("CanAutonumber::Options::probe_node_ids: " + std::to_string(id) +
                                  " is outside 1..127");
    }
  }
  if (!(options_.boot_wait_s > 0) || !(options_.probe_timeout_s > 0)) {
    throw std::invalid_argument("CanAutonumber::Options: boot_wait_s and probe_timeout_s must be positive");
  }
}

void CanAutonumber::Issue(AutonumberReport* r, CanIssueKind kind, bool error, std::string message) {
  r->issues.push_back({kind, error, std::move(message), std::nullopt});
}

void CanAutonumber::DrainEvents(std::vector<CanEvent>* out) {
  std::array<CanEvent, 32> batch;
  for (;;) {
    const size_t n = master_.TakeEvents(batch);
    out->insert(out->end(), batch.begin(), batch.begin() + static_cast<std::ptrdiff_t>(n));
    if (n < batch.size()) break;
  }
}

const ModuleRecord* CanAutonumber::FindByNode(uint8_t node_id) const {
  for (const ModuleRecord& m : registry_.modules()) {
    if (!m.stale && m.node_id == node_id) return &m;
  }
  return nullptr;
}

SdoResult CanAutonumber::Read(uint8_t node_id, uint16_t index, uint8_t sub, uint32_t* value) {
  SdoResult r;
  uint32_t error_frames = 0;
  for (int attempt = 0; attempt <= options_.sdo_retries; ++attempt) {
    r = master_.ReadUnsigned(node_id, index, sub, value);
    error_frames += r.error_frames;
    // Only a timeout is worth repeating; an abort from the module is its answer.
    if (r.ok() || r.aborted_by_server || r.abort != Abort::kTimeout) break;
  }
  r.error_frames = error_frames;
  return r;
}

bool CanAutonumber::ReadModule(uint8_t node_id, ModuleRecord* rec, SdoResult* failure, uint16_t* failed_index,
                               uint8_t* failed_sub) {
  const auto read = [&](uint16_t index, uint8_t sub, uint32_t* v) {
    const SdoResult r = Read(node_id, index, sub, v);
    if (!r.ok()) {
      *failure = r;
      *failed_index = index;
      *failed_sub = sub;
    }
    return r.ok();
  };
  uint32_t vendor = 0, product = 0, revision = 0, serial = 0, type = 0, boots = 0, uptime = 0;
  if (!read(od::kIdentity, 1, &vendor) || !read(od::kIdentity, 2, &product) || !read(od::kIdentity, 3, &revision) ||
      !read(od::kIdentity, 4, &serial) || !read(od::kModuleInfo, 1, &type) || !read(od::kModuleInfo, 4, &boots) ||
      !read(od::kModuleInfo, 5, &uptime)) {
    return false;
  }
  ModuleRecord r;
  r.identity.vendor_id = vendor;
  r.identity.product_code = product;
  r.identity.revision = revision;
  r.identity.serial = serial;
  r.identity.type = static_cast<uint8_t>(type);
  r.node_id = node_id;
  r.boot_count = boots;
  r.uptime_ms = uptime;
  std::string firmware, mac;
  SdoResult s = master_.ReadString(node_id, od::kModuleInfo, 2, &firmware);
  if (!s.ok()) {
    *failure = s;
    *failed_index = od::kModuleInfo;
    *failed_sub = 2;
    return false;
  }
  r.firmware = firmware;
  s = master_.ReadString(node_id, od::kModuleInfo, 6, &mac);
  if (!s.ok()) {
    *failure = s;
    *failed_index = od::kModuleInfo;
    *failed_sub = 6;
    return false;
  }
  for (char c : mac) r.identity.mac = (r.identity.mac << 8) | static_cast<uint8_t>(c);  // most significant first
  for (const uint16_t index : {od::kNeighborProximal, od::kNeighborDistal}) {
    uint32_t present = 0, nserial = 0, port = 0, invalid = 0;
    if (!read(index, 1, &present) || !read(index, 5, &nserial) || !read(index, 6, &port) || !read(index, 8, &invalid)) {
      return false;
    }
    std::optional<NeighborReport> n;
    if (present != 0) {
      n = NeighborReport{nserial, port == 2 ? PortName::kDistal : PortName::kProximal, invalid != 0};
    }
    (index == od::kNeighborProximal ? r.proximal : r.distal) = n;
  }
  r.address_text = NodeText(node_id);
  r.last_seen_ns = master_.time().NowNs();
  *rec = r;
  return true;
}

std::vector<uint8_t> CanAutonumber::WaitForBootUps(int64_t until_ns, const std::vector<uint8_t>& expected,
                                                    std::vector<CanEvent>* events) {
  std::array<uint32_t, 128> boots{};
  std::array<uint64_t, 128> beats{};
  for (size_t id = 1; id < 128; ++id) {
    boots[id] = master_.node(static_cast<uint8_t>(id)).boot_ups;
    beats[id] = master_.node(static_cast<uint8_t>(id)).heartbeats;
  }
  const auto all_in = [&] {
    if (expected.empty()) return false;  // unknown set: wait the whole time
    return std::all_of(expected.begin(), expected.end(),
                       [&](uint8_t id) { return master_.node(id).boot_ups > boots[id]; });
  };
  master_.PumpUntil(until_ns, [&](const CanRxFrame&) { return all_in(); });
  std::vector<uint8_t> seen;
  for (size_t id = 1; id < 128; ++id) {
    const CanNodeStatus& n = master_.node(static_cast<uint8_t>(id));
    if (n.boot_ups > boots[id] || n.heartbeats > beats[id]) seen.push_back(static_cast<uint8_t>(id));
  }
  DrainEvents(events);
  return seen;
}

AutonumberReport CanAutonumber::Run() {
  AutonumberReport r;
  TimeSource& time = master_.time();
  const int64_t t0 = time.NowNs();
  const int lss_before = lss_.requests_sent();
  const uint64_t sdo_before = master_.sdo_transfers();
  const bool armed = registry_.armed();
  const int64_t boot_wait_ns = ToNs(options_.boot_wait_s);
  const auto finish = [&]() -> AutonumberReport {
    DrainEvents(&r.events);
    r.lss_requests = lss_.requests_sent() - lss_before;
    r.sdo_transfers = master_.sdo_transfers() - sdo_before;
    r.duration_s = static_cast<double>(time.NowNs() - t0) * 1e-9;
    r.ok = r.order.complete() && !r.assignments.empty() &&
           std::none_of(r.issues.begin(), r.issues.end(), [](const CanIssue& i) { return i.error; });
    return r;
  };

  std::map<uint8_t, ModuleRecord> records;  // node-ID -> what it reported
  std::vector<Found> fresh;
  std::set<uint8_t> temporary;
  for (int pass = 0; pass < 2; ++pass) {
    if (pass == 1) {
      // The collisions of the first pass are resolved by this one (or reported again).
      for (CanIssue& i : r.issues) {
        if (i.kind == CanIssueKind::kDuplicateNodeId && i.error) {
          i.error = false;
          i.message += " (resolved: numbered afresh)";
        }
      }
    }
    records.clear();
    fresh.clear();
    temporary.clear();
    // 1. Who holds a node-ID already: a reset communication makes every such node boot up
    // (without it, only the heartbeats within boot_wait_s show who is there).
    if (options_.reset_communication_first) master_.SendNmt(canopen::NmtCommand::kResetCommunication, 0);
    std::vector<uint8_t> configured = WaitForBootUps(time.NowNs() + boot_wait_ns, {}, &r.events);
    if (!options_.probe_node_ids.empty()) {
      const double timeout = master_.sdo_timeout_s();
      master_.set_sdo_timeout(options_.probe_timeout_s);
      for (uint8_t id : options_.probe_node_ids) {
        if (std::find(configured.begin(), configured.end(), id) != configured.end()) continue;
        uint32_t vendor = 0;
        if (master_.ReadUnsigned(id, od::kIdentity, 1, &vendor).ok()) configured.push_back(id);
      }
      master_.set_sdo_timeout(timeout);
      std::sort(configured.begin(), configured.end());
    }

    // 2. LSS fastscan: every module that answers gets a temporary node-ID, from 127 down, away
    // from the node-IDs in use and from the final ones at the low end.
    std::set<uint8_t> used(configured.begin(), configured.end());
    uint8_t next_temporary = canopen::kMaxNodeId;
    lss_.SwitchGlobal(lss::Mode::kWaiting);
    for (int k = 0; k < canopen::kMaxNodeId; ++k) {
      LssMaster::FastscanResult fs = lss_.Fastscan();
      // A mismatch is what an answer that missed its window looks like (the verification of
      // every word catches it, so no wrong identity is ever taken): scan again from the reset.
      for (int retry = 0; retry < options_.fastscan_retries && fs.result == lss::FastscanMaster::Result::kMismatch &&
                          !fs.send_failed;
           ++retry) {
        Issue(&r, CanIssueKind::kLssFailed, false, "LSS fastscan: a word was not confirmed; scanning again");
        fs = lss_.Fastscan();
      }
      if (fs.result == lss::FastscanMaster::Result::kNoSlave) break;
      const bool with_known = std::any_of(options_.lss.known.begin(), options_.lss.known.end(),
                                          [](const std::optional<uint32_t>& w) { return w.has_value(); });
      if (fs.result == lss::FastscanMaster::Result::kMismatch && !fs.send_failed && with_known) {
        // Someone answered but not with the expected vendor, product or revision: scan every
        // word instead of trusting the known ones.
        fs = lss_.Fastscan(false);
        if (fs.found()) {
          Issue(&r, CanIssueKind::kLssFailed, false,
                "module " + SerialText(fs.identity.serial) + " has another vendor, product or revision (" +
                    SerialText(fs.identity.vendor_id) + "/" + SerialText(fs.identity.product_code) + "/" +
                    SerialText(fs.identity.revision) + ") than expected: found by a full scan");
        }
      }
      if (fs.result == lss::FastscanMaster::Result::kNoSlave) break;
      if (!fs.found()) {
        Issue(&r, CanIssueKind::kLssFailed, true,
              fs.send_failed ? "LSS fastscan: the bus refused a request"
                             : "LSS fastscan: an identity word was not confirmed (answers changed during the scan)");
        break;
      }
      Found f;
      f.identity = fs.identity;
      uint8_t active = canopen::kUnconfiguredNodeId;
      if (lss_.InquireNodeId(&active).ok()) f.previous_node_id = active;
      while (next_temporary >= canopen::kMinNodeId && used.count(next_temporary)) --next_temporary;
      if (next_temporary < canopen::kMinNodeId) {
        Issue(&r, CanIssueKind::kTooManyModules, true, "no node-ID left for module " + SerialText(f.identity.serial));
        lss_.SwitchGlobal(lss::Mode::kWaiting);
        break;
      }
      const LssMaster::Reply c = lss_.ConfigureNodeId(next_temporary);
      if (!c.ok()) {
        Issue(&r, CanIssueKind::kLssFailed, true,
              "LSS configure node-ID " + std::to_string(next_temporary) + " for module " +
                  SerialText(f.identity.serial) + ": " + ToString(c.status));
        lss_.SwitchGlobal(lss::Mode::kWaiting);
        break;
      }
      lss_.SwitchGlobal(lss::Mode::kWaiting);
      f.temporary_node_id = next_temporary;
      used.insert(next_temporary);
      temporary.insert(next_temporary);
      fresh.push_back(f);
    }
    // Modules answering fastscan while holding a node-ID: a factory default they share.
    std::map<uint8_t, std::vector<uint32_t>> holders;
    for (const Found& f : fresh) {
      if (f.previous_node_id != canopen::kUnconfiguredNodeId) holders[f.previous_node_id].push_back(f.identity.serial);
    }
    for (const auto& [id, serials] : holders) {
      if (serials.size() < 2) continue;
      std::string list;
      for (uint32_t s : serials) list += (list.empty() ? "" : ", ") + SerialText(s);
      Issue(&r, CanIssueKind::kDuplicateNodeId, false,
            "node-ID " + std::to_string(id) + " was held by " + std::to_string(serials.size()) + " modules (" + list +
                "), a shared factory default: each gets a node-ID of its own");
    }

    // 3. The temporary node-IDs take effect.
    std::vector<uint8_t> nodes = configured;
    if (!fresh.empty()) {
      master_.SendNmt(canopen::NmtCommand::kResetCommunication, 0);
      std::vector<uint8_t> expected(temporary.begin(), temporary.end());
      nodes = WaitForBootUps(time.NowNs() + boot_wait_ns, expected, &r.events);
      // The boot-ups of the other configured nodes may still be on their way.
      const std::vector<uint8_t> late = WaitForBootUps(time.NowNs() + boot_wait_ns / 5, {}, &r.events);
      for (uint8_t id : late) {
        if (std::find(nodes.begin(), nodes.end(), id) == nodes.end()) nodes.push_back(id);
      }
      std::sort(nodes.begin(), nodes.end());
      for (uint8_t id : temporary) {
        if (!std::binary_search(nodes.begin(), nodes.end(), id)) {
          Issue(&r, CanIssueKind::kNotBooted, true,
                "module found by fastscan did not boot up with its temporary " + NodeText(id));
        }
      }
    }
    r.found_by_fastscan = static_cast<int>(fresh.size());
    r.found_configured =
        static_cast<int>(std::count_if(nodes.begin(), nodes.end(), [&](uint8_t id) { return !temporary.count(id); }));

    // 4. What every node reports.
    std::vector<uint8_t> collided;
    std::map<uint32_t, uint8_t> by_serial;
    for (uint8_t id : nodes) {
      ModuleRecord rec;
      SdoResult failure;
      uint16_t index = 0;
      uint8_t sub = 0;
      if (!ReadModule(id, &rec, &failure, &index, &sub)) {
        if (failure.error_frames > 0) {
          collided.push_back(id);
          Issue(&r, CanIssueKind::kDuplicateNodeId, true,
                NodeText(id) + ": SDO answers collide on the bus (" + std::to_string(failure.error_frames) +
                    " error frames while reading " + failure.Describe(id, index, sub) +
                    "): two or more modules hold this node-ID");
        } else {
          Issue(&r, CanIssueKind::kNoAnswer, true,
                NodeText(id) + " is on the bus but its object dictionary cannot be read: " +
                    failure.Describe(id, index, sub));
        }
        continue;
      }
      if (temporary.count(id)) {
        const auto it = std::find_if(fresh.begin(), fresh.end(), [&](const Found& f) { return f.temporary_node_id == id; });
        if (it != fresh.end() && it->identity.serial != rec.identity.serial) {
          Issue(&r, CanIssueKind::kVerifyFailed, true,
                NodeText(id) + " was given to module " + SerialText(it->identity.serial) + " but reports serial " +
                    SerialText(rec.identity.serial));
        }
      }
      const auto [dup, inserted] = by_serial.emplace(rec.identity.serial, id);
      if (!inserted) {
        r.issues.push_back({CanIssueKind::kDuplicateIdentity, true,
                            NodeText(dup->second) + " and " + NodeText(id) + " both report serial " +
                                SerialText(rec.identity.serial) + ": two modules with one identity",
                            IssueKind::kDuplicateIdentity});
        continue;
      }
      records[id] = rec;
    }
    if (collided.empty()) break;
    if (armed) {
      Issue(&r, CanIssueKind::kArmedRefused, true,
            "the chain is armed: modules sharing a node-ID are not renumbered (disarm first)");
      return finish();
    }
    if (!options_.reassign_duplicates || pass == 1) return finish();
    // Unconfigure every module (global configuration mode: all answer alike, the answers merge)
    // and number the whole chain afresh. First let the colliding modules come back from
    // bus-off (their controllers restart by themselves, CiA 301 / ISO 11898-1).
    Issue(&r, CanIssueKind::kDuplicateNodeId, false,
          "unconfiguring every module to resolve the shared node-IDs, then numbering the chain afresh");
    master_.PumpUntil(time.NowNs() + ToNs(0.2));
    lss_.SwitchGlobal(lss::Mode::kConfiguration);
    const LssMaster::Reply u = lss_.ConfigureNodeId(canopen::kUnconfiguredNodeId);
    lss_.SwitchGlobal(lss::Mode::kWaiting);
    if (!u.ok()) {
      Issue(&r, CanIssueKind::kLssFailed, true, std::string("LSS unconfigure (global): ") + ToString(u.status));
      return finish();
    }
  }

  // Into the registry. A node-ID change alone is this run's business, not a registry problem.
  for (const auto& [id, rec] : records) {
    const ModuleRecord* known = registry_.Find(rec.identity.serial);
    const bool address_only = known != nullptr && known->identity == rec.identity && !known->stale &&
                              !(rec.boot_count > known->boot_count && known->boot_count != 0);
    const std::optional<std::string> problem = registry_.Update(rec);
    if (problem && !address_only) Issue(&r, CanIssueKind::kRegistry, false, *problem);
  }
  for (uint32_t serial : registry_.MarkStale(t0)) {
    const ModuleRecord* m = registry_.Find(serial);
    Issue(&r, CanIssueKind::kRegistry, true,
          "module " + SerialText(serial) + " (last " + m->address_text + ", chain index " +
              std::to_string(m->chain_index) + ") was not found on the bus");
  }

  // 5. Physical order.
  r.order = registry_.Number(options_.expected_count, options_.segment);
  for (const OrderIssue& i : r.order.issues) {
    r.issues.push_back({CanIssueKind::kChainOrder, i.error, std::string(OrderKindName(i.kind)) + ": " + i.message, i.kind});
  }
  if (!r.order.complete()) {
    if (armed) {
      Issue(&r, CanIssueKind::kArmedRefused, true,
            "the chain is armed: its order and node-IDs are kept as they were (see the order issues)");
    }
    if (!temporary.empty()) {
      Issue(&r, CanIssueKind::kChainOrder, false,
            "no order, so nothing is renumbered or stored; modules found by fastscan keep temporary node-IDs");
    }
    return finish();
  }

  // 6. Target node-IDs, head = first_node_id.
  struct Change {
    uint32_t serial;
    lss::Identity identity;
    uint8_t from;
    uint8_t to;
  };
  std::vector<Change> changes;
  for (size_t i = 0; i < r.order.order.size(); ++i) {
    const ModuleRecord* m = registry_.Find(r.order.order[i]);
    const int target = options_.first_node_id + static_cast<int>(i);
    if (target > canopen::kMaxNodeId) {
      Issue(&r, CanIssueKind::kTooManyModules, true,
            "chain index " + std::to_string(i) + " would need node-ID " + std::to_string(target));
      return finish();
    }
    r.assignments.push_back({m->identity.serial, static_cast<int>(i), m->node_id, static_cast<uint8_t>(target)});
    if (m->node_id != target) {
      changes.push_back({m->identity.serial,
                         lss::Identity{m->identity.vendor_id, m->identity.product_code, m->identity.revision,
                                       m->identity.serial},
                         m->node_id, static_cast<uint8_t>(target)});
    }
  }
  if (!changes.empty() && armed) {
    std::string list;
    for (const Change& c : changes) {
      list += (list.empty() ? "" : ", ") + SerialText(c.serial) + " " + std::to_string(c.from) + "->" + std::to_string(c.to);
    }
    Issue(&r, CanIssueKind::kArmedRefused, true,
          "the chain is armed: " + std::to_string(changes.size()) + " node-ID(s) differ from the physical order (" +
              list + "); renumbering refused (disarm first)");
    for (CanAssignment& a : r.assignments) a.node_id = a.previous_node_id;
    return finish();
  }

  if (!changes.empty()) {
    // 7. Pending node-IDs only take effect at the reset communication, so swaps need no
    // ordering. One failure undoes the others: a half-applied numbering could put two modules
    // on one node-ID.
    std::vector<const Change*> done;
    for (const Change& c : changes) {
      LssMaster::Reply s = lss_.SwitchSelective(c.identity);
      if (s.ok()) s = lss_.ConfigureNodeId(c.to);
      lss_.SwitchGlobal(lss::Mode::kWaiting);
      if (!s.ok()) {
        Issue(&r, CanIssueKind::kLssFailed, true,
              "LSS node-ID " + std::to_string(c.from) + " -> " + std::to_string(c.to) + " for module " +
                  SerialText(c.serial) + ": " + ToString(s.status) + "; the numbering is undone");
        for (const Change* d : done) {
          if (lss_.SwitchSelective(d->identity).ok()) (void)lss_.ConfigureNodeId(d->from);
          lss_.SwitchGlobal(lss::Mode::kWaiting);
        }
        for (CanAssignment& a : r.assignments) a.node_id = a.previous_node_id;
        return finish();
      }
      done.push_back(&c);
    }
    // 8. Into effect.
    master_.SendNmt(canopen::NmtCommand::kResetCommunication, 0);
    std::vector<uint8_t> expected;
    for (const CanAssignment& a : r.assignments) expected.push_back(a.node_id);
    const std::vector<uint8_t> booted = WaitForBootUps(time.NowNs() + boot_wait_ns, expected, &r.events);
    for (uint8_t id : expected) {
      if (std::find(booted.begin(), booted.end(), id) == booted.end()) {
        Issue(&r, CanIssueKind::kNotBooted, true, NodeText(id) + " did not boot up after the renumbering");
      }
    }
    // 9. Every changed node-ID answers with the module meant for it.
    bool verified = true;
    for (const Change& c : changes) {
      uint32_t serial = 0;
      const SdoResult v = Read(c.to, od::kIdentity, 4, &serial);
      if (!v.ok() || serial != c.serial) {
        verified = false;
        Issue(&r, CanIssueKind::kVerifyFailed, true,
              NodeText(c.to) + " should be module " + SerialText(c.serial) + " but " +
                  (v.ok() ? "reports serial " + SerialText(serial) : v.Describe(c.to, od::kIdentity, 4)));
      }
    }
    r.renumbered = true;
    // 10. Stored only once verified, so a power cycle never brings back a numbering that failed.
    if (verified && options_.store) {
      for (const Change& c : changes) {
        LssMaster::Reply s = lss_.SwitchSelective(c.identity);
        if (s.ok()) s = lss_.StoreConfiguration();
        lss_.SwitchGlobal(lss::Mode::kWaiting);
        if (!s.ok()) {
          Issue(&r, CanIssueKind::kLssFailed, true,
                "LSS store configuration for module " + SerialText(c.serial) + " (" + NodeText(c.to) +
                    "): " + ToString(s.status) + "; the node-ID would be lost at power-off");
        }
      }
    }
  }

  // The registry learns the node-IDs; the heartbeat consumer watches exactly the chain.
  std::vector<uint8_t> ids;
  for (const CanAssignment& a : r.assignments) {
    ModuleRecord rec = *registry_.Find(a.serial);
    rec.node_id = a.node_id;
    rec.address_text = NodeText(a.node_id);
    rec.last_seen_ns = time.NowNs();
    (void)registry_.Update(rec);  // same identity, new address: expected here
    ids.push_back(a.node_id);
  }
  master_.MonitorOnly(ids);
  return finish();
}

SupervisionReport CanAutonumber::Supervise() {
  SupervisionReport s;
  DrainEvents(&s.events);
  const auto issue = [&](CanIssueKind kind, bool error, std::string message) {
    s.issues.push_back({kind, error, std::move(message), std::nullopt});
  };
  const auto who = [&](uint8_t id) {
    const ModuleRecord* m = FindByNode(id);
    if (m == nullptr) return NodeText(id);
    return NodeText(id) + " (module " + SerialText(m->identity.serial) + ", chain index " +
           std::to_string(m->chain_index) + ")";
  };
  // One identity check per node, even when several events point at it.
  std::set<uint8_t> checked;
  const auto check_rejoin = [&](uint8_t id) {
    if (!checked.insert(id).second) return;
    const ModuleRecord* known = FindByNode(id);
    uint32_t w[4] = {0, 0, 0, 0};
    uint32_t type = 0, boots = 0;
    for (uint8_t sub = 1; sub <= 4; ++sub) {
      const SdoResult r = Read(id, od::kIdentity, sub, &w[sub - 1]);
      if (!r.ok()) {
        issue(CanIssueKind::kNoAnswer, true, who(id) + " booted but its identity cannot be read: " +
                                                 r.Describe(id, od::kIdentity, sub));
        s.refused.push_back(id);
        return;
      }
    }
    (void)Read(id, od::kModuleInfo, 1, &type);
    (void)Read(id, od::kModuleInfo, 4, &boots);
    if (known == nullptr) {
      issue(CanIssueKind::kUnknownNode, true,
            NodeText(id) + " booted with module " + SerialText(w[3]) +
                ", which is not in the registry: not started (number the chain again to add it)");
      master_.SendNmt(canopen::NmtCommand::kStop, id);
      s.refused.push_back(id);
      return;
    }
    const ModuleIdentity& k = known->identity;
    if (k.vendor_id != w[0] || k.product_code != w[1] || k.revision != w[2] || k.serial != w[3] ||
        (type != 0 && k.type != type)) {
      // Never accepted silently, armed or not: the module at this node-ID is another one.
      issue(CanIssueKind::kIdentityChanged, true,
            who(id) + " came back as another module (serial " + SerialText(w[3]) + ", expected " +
                SerialText(k.serial) + "): left stopped");
      master_.SendNmt(canopen::NmtCommand::kStop, id);
      s.refused.push_back(id);
      return;
    }
    ModuleRecord rec = *known;
    const uint32_t before = rec.boot_count;
    rec.boot_count = boots;
    rec.last_seen_ns = master_.time().NowNs();
    (void)registry_.Update(rec);
    issue(CanIssueKind::kRebooted, false,
          who(id) + " rebooted (boot count " + std::to_string(before) + " -> " + std::to_string(boots) +
              "); identity verified");
    if (options_.start_rejoined) {
      master_.SendNmt(canopen::NmtCommand::kStart, id);
      issue(CanIssueKind::kRejoined, false, who(id) + " started again");
    }
    s.rejoined.push_back(id);
  };
  for (const CanEvent& e : s.events) {
    switch (e.kind) {
      case CanEvent::Kind::kBootUp:
        check_rejoin(e.node_id);
        break;
      case CanEvent::Kind::kNmtState: {
        // A module that fell out of operational without a boot-up we saw (lost on the bus):
        // its boot count tells whether it restarted.
        const ModuleRecord* known = FindByNode(e.node_id);
        if (known != nullptr && e.nmt_state == canopen::NmtState::kPreOperational) {
          uint32_t boots = 0;
          if (Read(e.node_id, od::kModuleInfo, 4, &boots).ok() && boots != known->boot_count) {
            check_rejoin(e.node_id);
            break;
          }
        }
        // Into operational is what a start asks for; anything else is news.
        if (e.nmt_state != canopen::NmtState::kOperational) {
          issue(CanIssueKind::kNmtState, false, who(e.node_id) + " is now " +
                                                    std::string(canopen::NmtStateName(e.nmt_state)));
        }
        break;
      }
      case CanEvent::Kind::kHeartbeatLost:
        issue(CanIssueKind::kModuleLost, true,
              who(e.node_id) + ": no heartbeat for " +
                  std::to_string(static_cast<int>(std::lround(master_.options().heartbeat_timeout_s * 1000))) +
                  " ms: module lost");
        break;
      case CanEvent::Kind::kHeartbeatResumed:
        issue(CanIssueKind::kModuleLost, false, who(e.node_id) + " sends heartbeats again");
        break;
      case CanEvent::Kind::kEmcy:
        issue(CanIssueKind::kFault, protocol::IsFault(e.fault), Describe(e));
        break;
      case CanEvent::Kind::kBusState:
        issue(CanIssueKind::kBusState,
              e.bus_state == CanBusState::kBusOff || e.bus_state == CanBusState::kErrorPassive, Describe(e));
        break;
    }
  }
  return s;
}

}  // namespace snake::drivers
