#pragma once

#include <array>
#include <cstdint>
#include <optional>

#include "snake/drivers/canopen_master.h"
#include "snake/protocol/lss.h"

// The CiA 305 LSS master: fastscan for unconfigured modules, switch state global/selective,
// configure node-ID, store configuration, inquire identity and node-ID. Blocking setup calls on
// the bus thread (they wait through the master's TimeSource, so they run in simulated time
// against the emulator as well as on a real bus); never inside a control cycle.
namespace snake::drivers {

class LssMaster {
 public:
  struct Options {
    /// Wait for the answer of a confirmed service (selective switch, configure, store,
    /// inquire). Modules answer within about 0.3 ms at 1 Mbit/s.
    double response_timeout_s = 0.01;
    /// Fastscan response window: each step waits this long, even after an answer, because
    /// other slaves may still answer (protocol/CAN.md section 7). 2 ms covers a 1 Mbit/s bus.
    double fastscan_window_s = 0.002;
    /// Identity words known in advance (vendor, product, revision of a product line): each
    /// costs one verification instead of 33 steps.
    std::array<std::optional<uint32_t>, 4> known{};
  };

  enum class Status : uint8_t {
    kOk,
    kTimeout,     // no answer within response_timeout_s
    kRefused,     // the module answered with an error code (see Reply::error)
    kSendFailed,  // the bus refused the request
  };
  struct Reply {
    Status status = Status::kTimeout;
    uint8_t error = 0;           // the module's error code (kRefused)
    uint8_t specific_error = 0;
    bool ok() const { return status == Status::kOk; }
  };
  struct FastscanResult {
    protocol::lss::FastscanMaster::Result result = protocol::lss::FastscanMaster::Result::kNoSlave;
    protocol::lss::Identity identity;  // kFound: the slave is now in configuration mode
    int requests = 0;
    bool send_failed = false;
    bool found() const { return result == protocol::lss::FastscanMaster::Result::kFound; }
  };

  /// `master` must outlive this object. @throws std::invalid_argument for non-positive times.
  LssMaster(CanopenMaster& master, const Options& options);
  explicit LssMaster(CanopenMaster& master) : LssMaster(master, Options{}) {}

  /// One fastscan: finds one unconfigured slave and leaves it in configuration mode.
  /// `use_known` false ignores Options::known (every word is scanned bit by bit): for a module
  /// whose vendor, product or revision is not the expected one (the known-word scan gives
  /// kMismatch for it).
  FastscanResult Fastscan(bool use_known = true);
  /// Switch state global (no answer in CiA 305). False when the bus refused the frame.
  bool SwitchGlobal(protocol::lss::Mode mode);
  /// Selects the one slave with this identity (configuration mode); waits for its answer.
  Reply SwitchSelective(const protocol::lss::Identity& identity);
  /// Gives the slave in configuration mode a node-ID (1..127, or 0xff to unconfigure); it takes
  /// effect at the next NMT reset communication.
  Reply ConfigureNodeId(uint8_t node_id);
  /// Makes the configured node-ID survive a power cycle.
  Reply StoreConfiguration();
  /// The 128-bit address of the slave in configuration mode.
  Reply InquireIdentity(protocol::lss::Identity* identity);
  /// The active node-ID of the slave in configuration mode (0xff: unconfigured).
  Reply InquireNodeId(uint8_t* node_id);

  /// Requests sent so far (for budgets and benchmarks).
  int requests_sent() const { return requests_; }
  const Options& options() const { return options_; }

 private:
  /// Sends `request` and waits for a response with command specifier `answer`.
  Reply Confirmed(const protocol::CanFrame& request, protocol::lss::Cs answer, protocol::lss::Message* response);
  bool Send(const protocol::CanFrame& f);

  CanopenMaster& master_;
  Options options_;
  int requests_ = 0;
};

const char* ToString(LssMaster::Status status);

}  // namespace snake::drivers
