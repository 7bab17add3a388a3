#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "snake/drivers/meta_link.h"
#include "snake/drivers/registry.h"
#include "snake/drivers/time_source.h"

// Discovery of the modules of one chain over a meta link (UDP or the serial chain): ask every
// module for its Info (identity, firmware, neighbour links) and keep asking those whose
// neighbour reports are not yet enough to order the chain, until the chain orders completely
// or the timeout. Setup code: may allocate and block (through the TimeSource).
namespace snake::drivers {

/// One IPv4 address to ask directly, or a range of them (for loopback emulators and networks
/// without multicast).
struct AddressRange {
  uint32_t first_ipv4 = 0;  // host order
  uint32_t last_ipv4 = 0;
  uint16_t port = 0;        // 0: DiscoveryOptions::module_port
};

/// Parses "a.b.c.d", "a.b.c.d:port", "a.b.c.d-e.f.g.h" or "a.b.c.d-h" (last octet), each
/// optionally followed by ":port". At most 4096 addresses per range.
/// @throws std::invalid_argument naming the text and what is wrong with it.
AddressRange ParseAddressRange(const std::string& text);

struct DiscoveryOptions {
  /// Multicast groups (and broadcast addresses, e.g. "255.255.255.255") an info request is
  /// sent to, on discovery_port. Every module answers from its own address.
  std::vector<std::string> groups = {"239.255.83.78"};
  uint16_t discovery_port = 7101;
  /// Addresses asked directly, on their port or module_port.
  std::vector<AddressRange> addresses;
  uint16_t module_port = 7100;
  /// Modules expected (0: unknown). Discovery ends early once this many order completely.
  int expected_count = 0;
  /// The modules are one segment of a snake spread over several chains (OrderChain's segment
  /// mode): neighbours beyond the segment's ends do not keep the order from completing.
  bool segment = false;
  double timeout_s = 1.0;
  /// Requests are repeated at this period to modules (and addresses) not yet complete.
  double retry_period_s = 0.02;
  /// After the chain orders completely, listen this long for late answers (duplicates).
  double settle_s = 0.01;
  uint32_t client_id = 0x534e4b44;  // "SNKD"
};

struct DiscoveryResult {
  /// Every module that answered, one record per (serial, address): a serial seen at two
  /// addresses appears twice, so OrderChain reports the duplicate.
  std::vector<ModuleRecord> modules;
  /// Addresses asked directly that never answered ("127.0.0.30:7100").
  std::vector<std::string> silent_addresses;
  /// Replies that could not be used (undecodable, no identity, rejected), one line each.
  std::vector<std::string> problems;
  /// The order as of the last answer; complete() when discovery ended early.
  ChainOrder order;
  double elapsed_s = 0;
  int rounds = 0;
  /// Multi-line report: modules found, silent addresses, problems and order issues.
  std::string Summary() const;
};

/// The registry record of a module from its Info reply.
ModuleRecord RecordFromInfo(const snake::v1::Info& info, const MetaAddress& address, int64_t seen_ns);
/// "127.0.0.12:7100" or "serial 1a2b3c4d".
std::string AddressText(const MetaAddress& address, bool routed);

/// Discovers over `link` (UDP: groups + addresses; serial: a broadcast request, destination
/// 0xffffffff, forwarded by every module). Never throws for what modules do; throws
/// std::invalid_argument for bad options (naming the option). Meta links wait on
/// CLOCK_MONOTONIC, so `time` must be that clock (a parameter for the sake of tests' stamps).
DiscoveryResult Discover(MetaLink& link, const DiscoveryOptions& options,
                         TimeSource& time = MonotonicClock::Instance());

/// What changed in a chain between two discoveries (supervision while running).
struct ChainEvent {
  enum class Kind : uint8_t {
    kNew,              // a serial never seen before
    kLost,             // a known module did not answer (now stale)
    kRejoined,         // a stale module answered again, with the identity on record
    kIdentityChanged,  // a known serial answered with another MAC, vendor, product, revision or type
    kMoved,            // a known module answered from another address
    kRebooted,         // its boot count went up
  };
  Kind kind;
  uint32_t serial = 0;
  bool error = false;  // needs an operator: identity changes, and any change while armed
  std::string message;
};
const char* ToString(ChainEvent::Kind k);

struct RefreshResult {
  std::vector<ChainEvent> events;
  ChainOrder order;          // the numbering attempted after the update
  bool renumbered = false;   // indices changed (never while the registry is armed)
  std::string Summary() const;
};

/// Folds a new discovery into `registry`: every answer is checked against the record of its
/// serial, modules that did not answer become stale, and the chain is renumbered unless the
/// registry is armed (then a changed order is an error event and the indices stay).
/// `segment`: as DiscoveryOptions::segment.
RefreshResult RefreshRegistry(Registry& registry, const DiscoveryResult& discovery, int expected_count,
                              bool segment = false);

}  // namespace snake::drivers
