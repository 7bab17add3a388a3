#pragma once

#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "snake/daemon/telemetry_log.h"
#include "snake/drivers/can_bus.h"
#include "snake/drivers/canopen_master.h"
#include "snake/drivers/group_io.h"
#include "snake/drivers/meta_link.h"
#include "snake/drivers/registry.h"
#include "snake/vcan_sim/emulator.h"
#include "snaked/v1/config.pb.h"

// One configured chain, brought up: its transport opened, its modules discovered and numbered
// in physical order (meta links: drivers::Discover + RefreshRegistry from the neighbour links;
// CAN: LSS fastscan and renumbering, drivers::CanAutonumber), checked against the accepted
// manifest, and the cyclic group I/O built over it. A sim chain also owns its emulator: it
// runs in real time on a thread of its own and serves UDP on loopback (link UDP), or the
// in-process bit-timed CAN bus (link IN_PROCESS); the daemon then talks to it through exactly
// the drivers it uses for hardware. Setup code: allocates, throws with context.
namespace snake::daemon {

/// A CAN bus that copies every frame sent and received into the telemetry log's raw CAN log
/// (candump -l; log.raw_can). A decorator: everything else goes to the bus it wraps. Real-time
/// safe like the bus it wraps (the log's Push copies into a ring). One thread at a time uses it
/// (discovery, then the control thread), as TelemetryLog's single producer needs.
class RecordingCanBus final : public drivers::CanBus {
 public:
  /// `bus_index`: the frames' CanLogFrame::bus (the log's interface name for this bus).
  RecordingCanBus(std::shared_ptr<drivers::CanBus> bus, TelemetryLog* log, uint8_t bus_index = 0)
      : bus_(std::move(bus)), log_(log), bus_index_(bus_index) {}
  bool TrySend(const protocol::CanFrame& frame) override;
  size_t Poll(std::span<drivers::CanRxFrame> out) override;
  size_t FlushTx() override { return bus_->FlushTx(); }
  bool WaitReadable(int64_t deadline_ns) override { return bus_->WaitReadable(deadline_ns); }
  drivers::CanBusStats stats() const override { return bus_->stats(); }
  std::string name() const override { return bus_->name(); }

 private:
  void Record(const protocol::CanFrame& frame) noexcept;
  std::shared_ptr<drivers::CanBus> bus_;
  TelemetryLog* log_;
  uint8_t bus_index_;
};

struct ChainConnection {
  ChainConnection() = default;
  ~ChainConnection();  // the group, then the transport, then the emulator
  ChainConnection(const ChainConnection&) = delete;
  ChainConnection& operator=(const ChainConnection&) = delete;

  std::string name;
  std::string transport;  // "sim/udp", "sim/tcp", "sim/can", "udp", "tcp", "can", "can-hub", "serial"
  int expected_modules = 0;
  /// On a snake of several chains: the snake index of this chain's module 0 (the modules of
  /// the chains before it); 0 for a single chain.
  int first_module = 0;
  drivers::Registry registry;
  drivers::ManifestCheck manifest;
  std::string manifest_path;
  double discovery_s = 0;          // how long discovery and numbering took
  std::string discovery_report;    // multi-line, for the log
  /// The group runs every io_divider-th control cycle (CAN's cycle_divider; 1 otherwise).
  int io_divider = 1;
  /// One of several chains of one snake: numbered in segment mode (drivers::OrderChain), and
  /// `ends` says what its end modules hear beyond it (drivers::SegmentJoins checks the joins).
  bool segment = false;
  drivers::SegmentEnds ends;
  void SetEnds(const drivers::ChainOrder& order);

  // Owned resources, in construction order (destroyed in reverse by the destructor).
  std::unique_ptr<vcan_sim::Emulator> emulator;
  std::thread emulator_thread;
  std::unique_ptr<drivers::MetaLink> link;
  std::shared_ptr<drivers::CanBus> can_bus;
  std::unique_ptr<drivers::CanopenMaster> master;
  std::unique_ptr<drivers::GroupIo> group;

  /// The manifest entries for the telemetry log, in chain order.
  std::vector<ManifestEntry> ManifestEntries() const;
  /// "" when discovery agrees with the manifest, else what differs (ArmConditions).
  std::string ManifestMismatch() const;
};

/// Brings up chain `index` of a validated configuration. `log` gets progress lines.
/// @throws std::runtime_error naming the chain when it cannot be opened, discovered or
/// numbered (the message includes the discovery report).
/// `raw_can`: when not null, a CAN chain's frames are recorded there (RecordingCanBus) as bus
/// `raw_can_bus` (CandumpInterfaces gives each CAN chain's).
std::unique_ptr<ChainConnection> OpenChain(const snaked::v1::DaemonConfig& config, int index,
                                           const std::function<void(std::string_view)>& log,
                                           TelemetryLog* raw_can = nullptr, int raw_can_bus = 0);
/// True for the chains on a CAN bus (SocketCAN, a hub, the emulator's in-process bus).
bool OnCan(const snaked::v1::Chain& chain);
/// The interface name a chain's frames carry in the candump log: its SocketCAN interface, or
/// "vcan_hub" / "vcan_sim" for vcan_sim's buses.
std::string CandumpInterfaceName(const snaked::v1::Chain& chain);
/// The candump log's interface names, one per CAN chain in configured order (CanLogFrame::bus
/// is the index): CandumpInterfaceName, with a number added where a name would repeat (two
/// hub sockets). Empty without CAN chains.
std::vector<std::string> CandumpInterfaces(const snaked::v1::DaemonConfig& config);

}  // namespace snake::daemon
