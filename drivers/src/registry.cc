#include "snake/drivers/registry.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

namespace snake::drivers {
namespace {

std::string Hex(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

class FirstError final : public google::protobuf::io::ErrorCollector {
 public:
  explicit FirstError(std::string source) : source_(std::move(source)) {}
  void AddError(int line, google::protobuf::io::ColumnNumber column, const std::string& message) override {
    if (first_.empty()) first_ = source_ + ":" + std::to_string(line + 1) + ":" + std::to_string(column + 1) + ": " + message;
  }
  const std::string& first() const { return first_; }

 private:
  std::string source_;
  std::string first_;
};

}  // namespace

std::string ManifestDiff::Summary() const {
  std::string s;
  for (const Item& i : items) s += i.message + "\n";
  return s;
}

ModuleRecord* Registry::FindMutable(uint32_t serial) {
  for (ModuleRecord& m : modules_) {
    if (m.identity.serial == serial) return &m;
  }
  return nullptr;
}

const ModuleRecord* Registry::Find(uint32_t serial) const {
  for (const ModuleRecord& m : modules_) {
    if (m.identity.serial == serial) return &m;
  }
  return nullptr;
}

std::optional<std::string> Registry::Update(const ModuleRecord& seen) {
  ModuleRecord* known = FindMutable(seen.identity.serial);
  if (known == nullptr) {
    modules_.push_back(seen);
    modules_.back().chain_index = -1;
    return std::nullopt;
  }
  std::optional<std::string> problem;
  if (!(known->identity == seen.identity)) {
    problem = "module " + Hex(seen.identity.serial) + " came back with another identity (mac, vendor, product, "
              "revision or type differ)";
  } else if (known->address_text != seen.address_text && !known->address_text.empty()) {
    problem = "module " + Hex(seen.identity.serial) + " moved from " + known->address_text + " to " + seen.address_text;
  } else if (seen.boot_count > known->boot_count && known->boot_count != 0) {
    problem = "module " + Hex(seen.identity.serial) + " rebooted (boot count " + std::to_string(known->boot_count) +
              " -> " + std::to_string(seen.boot_count) + ")";
  } else if (known->stale) {
    problem = "module " + Hex(seen.identity.serial) + " (" + seen.address_text + ") rejoined";
  }
  const int index = known->chain_index;
  const std::string alias = known->alias;
  *known = seen;
  known->chain_index = index;  // numbering is Number()'s business, never an update's
  if (!alias.empty()) known->alias = alias;
  known->stale = false;
  return problem;
}

std::vector<uint32_t> Registry::MarkStale(int64_t cutoff_ns) {
  std::vector<uint32_t> out;
  for (ModuleRecord& m : modules_) {
    if (!m.stale && m.last_seen_ns < cutoff_ns) {
      m.stale = true;
      out.push_back(m.identity.serial);
    }
  }
  return out;
}

ChainOrder Registry::Number(int expected_count, bool segment) {
  std::vector<ModuleReport> reports;
  for (const ModuleRecord& m : modules_) {
    if (m.stale) continue;
    reports.push_back({m.identity.serial, m.identity.type, m.address_text, m.proximal, m.distal});
  }
  ChainOrder order = OrderChain(reports, expected_count, segment);
  if (!order.complete()) return order;
  if (armed_) {
    // An armed chain is never renumbered: compare, and refuse any change.
    for (size_t i = 0; i < order.order.size(); ++i) {
      const ModuleRecord* m = Find(order.order[i]);
      if (m->chain_index != static_cast<int>(i)) {
        order.issues.push_back({IssueKind::kCountMismatch, true,
                                "chain is armed: module " + Hex(m->identity.serial) + " would move from index " +
                                    std::to_string(m->chain_index) + " to " + std::to_string(i) +
                                    "; renumbering refused (disarm first)"});
      }
    }
    if (!order.issues.empty() && std::any_of(order.issues.begin(), order.issues.end(), [](const OrderIssue& i) { return i.error; })) {
      order.order.clear();
    }
    return order;
  }
  for (ModuleRecord& m : modules_) m.chain_index = -1;
  for (size_t i = 0; i < order.order.size(); ++i) FindMutable(order.order[i])->chain_index = static_cast<int>(i);
  return order;
}

std::vector<const ModuleRecord*> Registry::Ordered() const {
  std::vector<const ModuleRecord*> out;
  for (const ModuleRecord& m : modules_) {
    if (m.chain_index >= 0) out.push_back(&m);
  }
  std::sort(out.begin(), out.end(), [](const ModuleRecord* a, const ModuleRecord* b) { return a->chain_index < b->chain_index; });
  return out;
}

v1::Manifest Registry::ToManifest(const std::string& chain, const std::string& transport) const {
  v1::Manifest m;
  m.set_version(1);
  m.set_chain(chain);
  m.set_transport(transport);
  for (const ModuleRecord* r : Ordered()) {
    auto* e = m.add_module();
    e->set_index(static_cast<uint32_t>(r->chain_index));
    e->set_serial(r->identity.serial);
    e->set_mac(r->identity.mac);
    e->set_vendor_id(r->identity.vendor_id);
    e->set_product_code(r->identity.product_code);
    e->set_revision(r->identity.revision);
    e->set_type(r->identity.type);
    if (!r->alias.empty()) e->set_alias(r->alias);
    if (r->node_id != 0) e->set_node_id(r->node_id);
  }
  return m;
}

ManifestDiff Registry::Compare(const v1::Manifest& manifest) const {
  ManifestDiff d;
  std::map<uint32_t, const v1::ManifestEntry*> saved;
  for (const auto& e : manifest.module()) saved[e.serial()] = &e;
  std::set<uint32_t> present;
  for (const ModuleRecord* r : Ordered()) {
    present.insert(r->identity.serial);
    const auto it = saved.find(r->identity.serial);
    if (it == saved.end()) {
      d.items.push_back({ManifestDiff::Kind::kNew, r->identity.serial, -1, r->chain_index,
                         "new module " + Hex(r->identity.serial) + " at index " + std::to_string(r->chain_index) +
                             " (" + r->address_text + ") is not in the manifest"});
      continue;
    }
    const v1::ManifestEntry& e = *it->second;
    const ModuleIdentity want{e.serial(), e.mac(), e.vendor_id(), e.product_code(), e.revision(), static_cast<uint8_t>(e.type())};
    if (!(want == r->identity)) {
      d.items.push_back({ManifestDiff::Kind::kIdentityChanged, r->identity.serial, static_cast<int>(e.index()), r->chain_index,
                         "module " + Hex(r->identity.serial) + " has another identity than the manifest records"});
    }
    if (static_cast<int>(e.index()) != r->chain_index) {
      d.items.push_back({ManifestDiff::Kind::kMoved, r->identity.serial, static_cast<int>(e.index()), r->chain_index,
                         "module " + Hex(r->identity.serial) + " moved from index " + std::to_string(e.index()) + " to " +
                             std::to_string(r->chain_index)});
    }
  }
  for (const auto& [serial, e] : saved) {
    if (!present.count(serial)) {
      d.items.push_back({ManifestDiff::Kind::kMissing, serial, static_cast<int>(e->index()), -1,
                         "module " + Hex(serial) + " (manifest index " + std::to_string(e->index()) + ") is missing"});
    }
  }
  return d;
}

void Registry::SaveManifest(const v1::Manifest& m, const std::string& path) {
  std::string text;
  google::protobuf::TextFormat::PrintToString(m, &text);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp);
    if (!out) throw std::runtime_error("manifest: cannot write " + tmp);
    out << "# snaked chain manifest: identity to chain index. Edit only to accept a change.\n" << text;
    if (!out) throw std::runtime_error("manifest: write to " + tmp + " failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw std::runtime_error("manifest: cannot replace " + path);
}

v1::Manifest Registry::LoadManifest(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("manifest: cannot read " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseManifest(ss.str(), path);
}

v1::Manifest Registry::ParseManifest(const std::string& text, const std::string& path) {
  v1::Manifest m;
  google::protobuf::TextFormat::Parser parser;
  FirstError errors(path);
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(text, &m)) {
    throw std::invalid_argument(errors.first().empty() ? path + ": not a manifest" : errors.first());
  }
  if (m.version() != 1) throw std::invalid_argument(path + ": version: " + std::to_string(m.version()) + " is not 1");
  std::set<uint32_t> serials, indices;
  for (int i = 0; i < m.module_size(); ++i) {
    const auto& e = m.module(i);
    if (!serials.insert(e.serial()).second) {
      throw std::invalid_argument(path + ": module[" + std::to_string(i) + "]: serial " + Hex(e.serial()) + " appears twice");
    }
    if (!indices.insert(e.index()).second) {
      throw std::invalid_argument(path + ": module[" + std::to_string(i) + "]: index " + std::to_string(e.index()) + " appears twice");
    }
  }
  return m;
}

ManifestCheck CheckManifest(const Registry& registry, const std::string& path, const std::string& chain,
                            const std::string& transport) {
  ManifestCheck c;
  if (registry.Ordered().empty()) {
    c.status = ManifestCheck::Status::kIncomplete;
    c.message = "chain '" + chain + "' is not numbered; manifest " + path + " not checked";
    return c;
  }
  if (!std::ifstream(path)) {
    Registry::SaveManifest(registry.ToManifest(chain, transport), path);
    c.status = ManifestCheck::Status::kCreated;
    c.message = "chain '" + chain + "': no manifest yet; saved " + std::to_string(registry.Ordered().size()) +
                " modules to " + path;
    return c;
  }
  const v1::Manifest m = Registry::LoadManifest(path);
  c.diff = registry.Compare(m);
  if (c.diff.matches()) {
    c.status = ManifestCheck::Status::kMatches;
    c.message = "chain '" + chain + "' matches " + path;
  } else {
    c.status = ManifestCheck::Status::kDiffers;
    c.message = "chain '" + chain + "' differs from " + path + " (" + std::to_string(c.diff.items.size()) +
                " difference(s); accept explicitly to use it):\n" + c.diff.Summary();
  }
  return c;
}

void AcceptManifest(const Registry& registry, const std::string& path, const std::string& chain,
                    const std::string& transport) {
  if (registry.Ordered().empty()) throw std::runtime_error("manifest: chain '" + chain + "' is not numbered");
  Registry::SaveManifest(registry.ToManifest(chain, transport), path);
}

}  // namespace snake::drivers
