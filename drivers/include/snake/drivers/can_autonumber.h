#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "snake/drivers/canopen_master.h"
#include "snake/drivers/chain_order.h"
#include "snake/drivers/lss_master.h"
#include "snake/drivers/registry.h"

// Discovery and physical-order autonumbering on CAN, and the supervision of a numbered chain.
//
// Run() does, in order (drivers/README.md has the details and the measured times):
//  1. NMT reset communication: every module that holds a node-ID answers with a boot-up
//     (optionally an SDO probe of given node-IDs for devices that do not);
//  2. LSS fastscan: every unconfigured module (or one answering fastscan on a factory-default
//     node-ID) is found by its 128-bit identity and given a temporary node-ID (127 downwards);
//  3. NMT reset communication: the temporary node-IDs take effect;
//  4. SDO reads of every node: identity (0x1018), type, boot count, firmware, MAC (0x2000) and
//     the neighbour entries (0x2001/0x2002), into the Registry;
//  5. Registry::Number(): the physical order from the neighbour reports (OrderChain);
//  6. node-ID (chain index + first_node_id, head = 1) for every module whose node-ID differs,
//     by LSS selective switch, configure node-ID and store - unless the chain is armed, when
//     nothing is renumbered or reordered and the difference is reported;
//  7. NMT reset communication and a check that every node-ID answers with the right serial.
// Blocking, on the bus thread, never during cyclic I/O. Every failure is a CanIssue with a
// message naming the modules (serial, node-ID, chain index).
namespace snake::drivers {

enum class CanIssueKind : uint8_t {
  kChainOrder,         // from OrderChain: broken chain, missing module, disagreement, ... (order_kind)
  kDuplicateNodeId,    // several modules hold one node-ID
  kDuplicateIdentity,  // two node-IDs report the same serial
  kNoAnswer,           // a node that is on the bus does not answer SDO
  kLssFailed,          // an LSS service failed (no answer, refused)
  kNotBooted,          // a node did not boot with its node-ID after reset communication
  kVerifyFailed,       // after renumbering a node-ID answers with another identity, or not at all
  kArmedRefused,       // the chain is armed: a renumbering was needed and refused
  kIdentityChanged,    // a known node-ID came back with another identity (rejoin check)
  kUnknownNode,        // a node-ID that is not in the registry appeared
  kRejoined,           // a module came back and its identity was verified
  kModuleLost,         // heartbeat lost
  kRebooted,           // boot-up or boot-count change of a known module
  kBusState,           // bus-off, error-passive, recovered
  kNmtState,           // a module changed NMT state on its own
  kFault,              // an EMCY
  kRegistry,           // the registry reported a change
  kTooManyModules,     // no node-ID left
};
const char* ToString(CanIssueKind kind);

struct CanIssue {
  CanIssueKind kind = CanIssueKind::kChainOrder;
  bool error = true;  // false: a warning or information; the result still holds
  std::string message;
  std::optional<IssueKind> order_kind;  // kChainOrder: which OrderChain issue
};

/// Where one module ended up.
struct CanAssignment {
  uint32_t serial = 0;
  int chain_index = -1;
  uint8_t previous_node_id = 0;  // as found (temporary for fastscan-found modules)
  uint8_t node_id = 0;           // now
};

struct AutonumberReport {
  bool ok = false;           // the chain is numbered, node-IDs in physical order, verified
  bool renumbered = false;   // node-IDs were changed (and stored)
  int found_configured = 0;  // modules that already held a node-ID
  int found_by_fastscan = 0; // unconfigured modules found by LSS fastscan
  ChainOrder order;          // what Registry::Number() said
  std::vector<CanAssignment> assignments;  // chain order (only when the order is complete)
  std::vector<CanIssue> issues;
  std::vector<CanEvent> events;  // events the master reported meanwhile
  int lss_requests = 0;
  uint64_t sdo_transfers = 0;
  double duration_s = 0;     // TimeSource time from start to end
  bool has(CanIssueKind kind) const;
  bool has(IssueKind order_kind) const;
  /// Node-IDs in chain order (empty unless ok).
  std::vector<uint8_t> node_ids() const;
  /// Every issue, one per line, errors first marked "error:", then "warning:".
  std::string Summary() const;
};

/// What Supervise() found and did.
struct SupervisionReport {
  std::vector<CanEvent> events;
  std::vector<CanIssue> issues;
  std::vector<uint8_t> rejoined;   // node-IDs verified and started again
  std::vector<uint8_t> refused;    // node-IDs that came back with another identity (left stopped)
  bool has(CanIssueKind kind) const;
  std::string Summary() const;
};

class CanAutonumber {
 public:
  struct Options {
    int expected_count = 0;        // <= 0: no count check
    bool segment = false;          // one chain of several on one snake (OrderChain's segment mode)
    uint8_t first_node_id = 1;     // the head's node-ID
    /// Step 1's NMT reset communication. Without it, configured nodes are found only by the
    /// heartbeats they send within boot_wait_s (set that above their heartbeat period).
    bool reset_communication_first = true;
    /// Node-IDs to probe by SDO (0x1018:1) when they did not answer the reset communication
    /// with a boot-up (devices that send none). Empty: no probe.
    std::vector<uint8_t> probe_node_ids;
    double probe_timeout_s = 0.005;
    double boot_wait_s = 0.05;     // for boot-ups after NMT reset communication
    int sdo_retries = 1;           // on timeout (not on an abort from the module)
    /// Fastscans repeated after a word was not confirmed (a late answer on a busy bus or
    /// host); then one scan of every word, for a module of another vendor/product/revision.
    int fastscan_retries = 2;
    /// Several configured modules on one node-ID (seen as colliding SDO answers): unconfigure
    /// every module by LSS and number the whole chain afresh. Never while armed.
    bool reassign_duplicates = true;
    bool store = true;             // LSS store configuration for every changed node-ID
    bool start_rejoined = true;    // Supervise(): NMT start a module whose identity checks out
    LssMaster::Options lss;
  };

  /// `master` and `registry` must outlive this object. @throws std::invalid_argument for a
  /// first_node_id outside 1..127 or an expected_count above 127.
  CanAutonumber(CanopenMaster& master, Registry& registry, const Options& options);

  /// Discovery and numbering (see the file comment). Never throws for what it finds on the bus;
  /// the report says what happened.
  AutonumberReport Run();

  /// Between cycles, on the bus thread: takes the master's events and acts on them. A boot-up
  /// (or a drop out of operational with a changed boot count) of a known node-ID is checked by
  /// reading 0x1018 and 0x2000:4 again: the same identity is started again (start_rejoined), another
  /// identity is reported and left stopped, whatever the arming; an unknown node-ID is
  /// reported. Lost heartbeats, EMCYs and bus-state changes become issues. Blocks for the SDO
  /// reads (a few ms per rejoining module).
  SupervisionReport Supervise();

  LssMaster& lss() { return lss_; }

 private:
  struct Found;
  bool ReadModule(uint8_t node_id, ModuleRecord* record, SdoResult* failure, uint16_t* failed_index,
                  uint8_t* failed_sub);
  SdoResult Read(uint8_t node_id, uint16_t index, uint8_t sub, uint32_t* value);
  void DrainEvents(std::vector<CanEvent>* out);
  void Issue(AutonumberReport* r, CanIssueKind kind, bool error, std::string message);
  std::vector<uint8_t> WaitForBootUps(int64_t until_ns, const std::vector<uint8_t>& expected,
                                      std::vector<CanEvent>* events);
  const ModuleRecord* FindByNode(uint8_t node_id) const;

  CanopenMaster& master_;
  Registry& registry_;
  Options options_;
  LssMaster lss_;
};

/// "0x1a2b3c4d" style serial for messages.
std::string SerialText(uint32_t serial);

}  // namespace snake::drivers
