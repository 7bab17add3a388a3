#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "snake/drivers/chain_order.h"
#include "snake/drivers/meta_link.h"
#include "snake/drivers/v1/manifest.pb.h"

// The module registry of one chain: every module's identity, address, chain index, alias,
// firmware, last-seen time and stale flag; physical numbering from the neighbour reports; the
// manifest that pins identities to indices across starts. Not real-time: setup and supervision.
namespace snake::drivers {

struct ModuleIdentity {
  uint32_t serial = 0;
  uint64_t mac = 0;
  uint32_t vendor_id = 0;
  uint32_t product_code = 0;
  uint32_t revision = 0;
  uint8_t type = 0;  // 1 head, 2 body, 3 tail
  friend bool operator==(const ModuleIdentity&, const ModuleIdentity&) = default;
};

struct ModuleRecord {
  ModuleIdentity identity;
  MetaAddress address;        // UDP or serial
  uint8_t node_id = 0;        // CAN
  int chain_index = -1;       // -1: not numbered
  std::string alias;
  std::string firmware;
  uint32_t boot_count = 0;
  uint64_t uptime_ms = 0;
  int64_t last_seen_ns = 0;
  bool stale = false;
  std::optional<NeighborReport> proximal;
  std::optional<NeighborReport> distal;
  std::string address_text;   // for reports
};

/// How the current chain compares with the saved manifest.
struct ManifestDiff {
  enum class Kind : uint8_t { kMissing, kNew, kMoved, kIdentityChanged };
  struct Item {
    Kind kind;
    uint32_t serial;
    int manifest_index;  // -1 when not in the manifest
    int chain_index;     // -1 when not in the chain
    std::string message;
  };
  std::vector<Item> items;
  bool matches() const { return items.empty(); }
  std::string Summary() const;
};

class Registry {
 public:
  /// Adds or refreshes a module from an Info reply. Returns a problem to report when a known
  /// serial comes back from another address or with another identity, or when it rebooted.
  std::optional<std::string> Update(const ModuleRecord& seen);

  /// Physical numbering from the neighbour reports. When the chain is armed the indices never
  /// change: the order is computed and compared, and any change is returned as an error issue
  /// instead of being applied.
  /// `segment`: OrderChain's segment mode (one chain of several on one snake).
  ChainOrder Number(int expected_count, bool segment = false);
  /// Marks modules not seen since `cutoff_ns` as stale; returns their serials.
  std::vector<uint32_t> MarkStale(int64_t cutoff_ns);

  void Arm() { armed_ = true; }
  void Disarm() { armed_ = false; }
  bool armed() const { return armed_; }

  const std::vector<ModuleRecord>& modules() const { return modules_; }
  const ModuleRecord* Find(uint32_t serial) const;
  /// Modules in chain order (only after a complete numbering).
  std::vector<const ModuleRecord*> Ordered() const;

  // ---- manifest ----
  v1::Manifest ToManifest(const std::string& chain, const std::string& transport) const;
  ManifestDiff Compare(const v1::Manifest& manifest) const;
  /// @throws std::runtime_error naming the file.
  static void SaveManifest(const v1::Manifest& m, const std::string& path);
  /// @throws std::invalid_argument "<file>:<line>:<col>: ..." or naming the bad entry.
  static v1::Manifest LoadManifest(const std::string& path);
  /// The parser behind LoadManifest (pure: text in, manifest out); `source` names the text.
  static v1::Manifest ParseManifest(const std::string& text, const std::string& source);

 private:
  ModuleRecord* FindMutable(uint32_t serial);

  std::vector<ModuleRecord> modules_;
  bool armed_ = false;
};

/// The start-up check of a chain against its saved manifest. A first start (no file) saves
/// the manifest; a chain that differs is reported and must not be armed until the change is
/// accepted explicitly (AcceptManifest, e.g. `snakectl chain accept`).
struct ManifestCheck {
  enum class Status : uint8_t { kCreated, kMatches, kDiffers, kIncomplete };
  Status status = Status::kIncomplete;
  ManifestDiff diff;
  std::string message;  // one line, plus the diff's lines when it differs
  bool may_arm() const { return status == Status::kCreated || status == Status::kMatches; }
};

/// @throws std::invalid_argument for a manifest file that exists but cannot be parsed.
ManifestCheck CheckManifest(const Registry& registry, const std::string& path, const std::string& chain,
                            const std::string& transport);
/// Saves the registry's current numbering as the manifest (the explicit accept).
/// @throws std::runtime_error when the chain is not numbered or the file cannot be written.
void AcceptManifest(const Registry& registry, const std::string& path, const std::string& chain,
                    const std::string& transport);

}  // namespace snake::drivers
