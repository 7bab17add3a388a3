#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

// Physical chain order from neighbour reports (spec thesis_sea_control.md 9.5, host side).
// Every module reports who it hears on its proximal and distal serial ports. An edge A -> B
// (B distal of A) holds when A's distal neighbour is B arriving on B's proximal port and B's
// proximal neighbour is A arriving on A's distal port. A one-sided report is used, with a
// warning, only when the other side is silent; reports that disagree are not used. Pure: the
// same reports always give the same answer, whatever the transport they came over.
namespace snake::drivers {

enum class PortName : uint8_t { kProximal = 1, kDistal = 2 };  // as in meta.proto

struct NeighborReport {
  uint32_t serial = 0;
  PortName remote_port = PortName::kProximal;  // the neighbour's port the link arrives on
  bool link_invalid = false;                   // the module flagged the link itself
};

struct ModuleReport {
  uint32_t serial = 0;
  uint8_t type = 0;            // 1 head, 2 body, 3 tail (meta.proto ModuleType), 0 unknown
  std::string address;         // for messages: "127.0.0.12", "node 5", ...
  std::optional<NeighborReport> proximal;
  std::optional<NeighborReport> distal;
};

enum class IssueKind : uint8_t {
  kDuplicateIdentity,   // two modules report the same serial
  kMissingModule,       // a neighbour is reported that was not discovered
  kDisagreement,        // two modules' reports of one link contradict each other
  kOneSided,            // a link seen from one side only (used; a warning)
  kReversedLink,        // a link that does not pair a proximal with a distal port
  kBrokenChain,         // more than one segment
  kCycle,               // the links form a ring
  kWrongEnd,            // a head module that is not first, or a tail that is not last
  kCountMismatch,       // fewer or more modules than expected
};

struct OrderIssue {
  IssueKind kind;
  bool error = true;      // false: a warning, the order still holds
  std::string message;    // names the modules by serial and address
};

struct ChainOrder {
  /// Serials in physical order (index 0 = the head end), when exactly one segment covers every
  /// module and no error was found.
  std::vector<uint32_t> order;
  /// The segments found, each in physical order (one segment when the chain is whole); the
  /// segment starting at the head module first, the one ending at the tail module last.
  std::vector<std::vector<uint32_t>> segments;
  std::vector<OrderIssue> issues;
  /// Segment mode only: the neighbour reported beyond this chain's first module (on its
  /// proximal port) and beyond its last (distal port), which did not answer this chain's
  /// discovery: the modules of the chains before and after it on the snake. Empty at a real
  /// end of the snake, or when nothing is reported there.
  std::optional<uint32_t> beyond_head;
  std::optional<uint32_t> beyond_tail;
  bool complete() const { return !order.empty(); }
  bool has(IssueKind k) const;
  /// All issues, one per line.
  std::string Summary() const;
};

/// `expected_count` <= 0: no count check. `segment`: the modules are one segment of a snake
/// whose other segments are on other chains (other buses): a neighbour that did not answer is
/// then accepted, with a warning, on the first module's proximal port and the last module's
/// distal port (beyond_head, beyond_tail); anywhere else it is still an error.
ChainOrder OrderChain(const std::vector<ModuleReport>& modules, int expected_count = 0, bool segment = false);

/// One chain's ends, for SegmentJoins.
struct SegmentEnds {
  std::string chain;  // its name, for messages
  uint32_t first_serial = 0;
  uint32_t last_serial = 0;
  std::optional<uint32_t> beyond_head;
  std::optional<uint32_t> beyond_tail;
};

/// Whether chains, in the given order (head segment first), join into one snake: the first
/// has nothing beyond its head, the last nothing beyond its tail, and at each boundary the
/// neighbour reports across it name the other chain's end module. A boundary that one side
/// reports and the other does not is accepted (as a one-sided link within a chain); one that
/// neither side reports is not. "" when they join; otherwise every problem, one per line.
std::string SegmentJoins(const std::vector<SegmentEnds>& chains);

}  // namespace snake::drivers
