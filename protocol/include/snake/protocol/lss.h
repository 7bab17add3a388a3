#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

#include "snake/protocol/can_frame.h"
#include "snake/protocol/status.h"

// CiA 305 Layer Setting Services: master requests on 0x7E5, slave responses on 0x7E4, 8 bytes.
// Provided: switch state global and selective, configure node-ID, configure/activate bit timing
// (decoded; answered "not supported" by the module), store configuration, inquire identity and
// node-ID, identify non-configured slave, and fastscan. Pure codec plus the slave and the
// fastscan-master state machines; no I/O, no allocation.
namespace snake::protocol::lss {

/// The 128-bit LSS address: object 0x1018 sub 1..4.
struct Identity {
  uint32_t vendor_id = 0;
  uint32_t product_code = 0;
  uint32_t revision = 0;
  uint32_t serial = 0;
  /// Word `i` of the address (0 vendor, 1 product, 2 revision, 3 serial).
  uint32_t word(int i) const;
  void set_word(int i, uint32_t v);
  friend bool operator==(const Identity&, const Identity&) = default;
};

enum class Cs : uint8_t {
  kSwitchGlobal = 0x04,
  kConfigureNodeId = 0x11,
  kConfigureBitTiming = 0x13,
  kActivateBitTiming = 0x15,
  kStoreConfiguration = 0x17,
  kSwitchSelectiveVendor = 0x40,
  kSwitchSelectiveProduct = 0x41,
  kSwitchSelectiveRevision = 0x42,
  kSwitchSelectiveSerial = 0x43,
  kSwitchSelectiveResponse = 0x44,
  kIdentifyNonConfigured = 0x4c,
  kIdentifySlaveResponse = 0x4f,
  kIdentifyNonConfiguredResponse = 0x50,
  kFastscan = 0x51,
  kInquireVendor = 0x5a,
  kInquireProduct = 0x5b,
  kInquireRevision = 0x5c,
  kInquireSerial = 0x5d,
  kInquireNodeId = 0x5e,
};
std::string_view CsName(Cs cs);

/// LSS modes (switch state global, byte 1).
enum class Mode : uint8_t { kWaiting = 0, kConfiguration = 1 };

/// Fastscan: bit_checked == kFastscanReset asks every unconfigured slave to answer and restart.
inline constexpr uint8_t kFastscanReset = 0x80;

/// One decoded LSS frame; which fields mean something depends on `cs`.
struct Message {
  Cs cs = Cs::kSwitchGlobal;
  uint32_t value = 0;       // selective/inquire/fastscan: identity word; inquire node-ID: id
  uint8_t byte1 = 0;        // switch global: mode; configure node-ID: node-ID or error code;
                            // bit timing: table selector or error; store: error code
  uint8_t byte2 = 0;        // bit timing: table index; responses: specific error
  uint16_t switch_delay_ms = 0;  // activate bit timing
  uint8_t bit_checked = 0;  // fastscan
  uint8_t lss_sub = 0;      // fastscan: which word is checked
  uint8_t lss_next = 0;     // fastscan: the word to check next, after a full match
};

/// Master -> slave (0x7E5) frames.
CanFrame EncodeRequest(const Message& m);
DecodeStatus DecodeRequest(const CanFrame& frame, Message* m);
/// Slave -> master (0x7E4) frames.
CanFrame EncodeResponse(const Message& m);
DecodeStatus DecodeResponse(const CanFrame& frame, Message* m);

// Convenience constructors for master requests.
CanFrame SwitchGlobal(Mode mode);
/// The selective switch is four frames (vendor, product, revision, serial), sent in order.
std::array<CanFrame, 4> SwitchSelective(const Identity& identity);
CanFrame ConfigureNodeId(uint8_t node_id);
CanFrame StoreConfiguration();
CanFrame Inquire(Cs which);  // one of the kInquire* specifiers
CanFrame Fastscan(uint32_t id_number, uint8_t bit_checked, uint8_t lss_sub, uint8_t lss_next);

/// The slave (module) side. An unconfigured module (node-ID 0xff) takes part in fastscan; a
/// configured node-ID becomes active only on the next NMT reset (ApplyPendingNodeId).
class Slave {
 public:
  struct Options {
    /// A slave takes part in fastscan while its pending node-ID equals this value. CiA 305
    /// (and CANopenNode): only unconfigured slaves (0xff) do. The emulator sets a factory
    /// default ID here to model modules that all ship with the same node-ID.
    uint8_t fastscan_node_id = 0xff;
    /// Store configuration support (answered error 1 "not supported" when false).
    bool can_store = true;
  };

  Slave(const Identity& identity, uint8_t node_id, Options options);
  Slave(const Identity& identity, uint8_t node_id) : Slave(identity, node_id, Options{}) {}

  /// Handles a frame on 0x7E5; returns true and fills `reply` when the slave answers.
  bool OnFrame(const CanFrame& request, CanFrame* reply);

  Mode mode() const { return mode_; }
  uint8_t active_node_id() const { return active_node_id_; }
  uint8_t pending_node_id() const { return pending_node_id_; }
  uint8_t stored_node_id() const { return stored_node_id_; }
  bool store_requested() const { return store_count_ > 0; }
  uint32_t store_count() const { return store_count_; }
  const Identity& identity() const { return identity_; }
  /// NMT reset communication: the pending node-ID becomes the active one.
  void ApplyPendingNodeId() { active_node_id_ = pending_node_id_; }
  /// Power cycle: the stored node-ID becomes pending and active; LSS state returns to waiting.
  void PowerCycle();

 private:
  Identity identity_;
  Options options_;
  Mode mode_ = Mode::kWaiting;
  uint8_t active_node_id_;
  uint8_t pending_node_id_;
  uint8_t stored_node_id_;
  uint32_t store_count_ = 0;
  int selective_progress_ = 0;  // how many selective-switch words matched in sequence
  uint8_t fastscan_pos_ = 0;    // LSS_Pos of CiA 305
};

/// The master side of one fastscan (CiA 305 "LSS identify fastscan"): finds one unconfigured
/// slave's identity bit by bit and leaves that slave in configuration mode. Words known in
/// advance (same vendor/product/revision across a product line) are checked in one step each.
class FastscanMaster {
 public:
  struct Options {
    double response_timeout_s = 0.010;  // how long to wait for "identify slave" answers
    std::array<std::optional<uint32_t>, 4> known{};
  };
  enum class Result : uint8_t {
    kRunning,   // waiting; call OnFrame/Poll
    kFound,     // identity() holds the slave now in configuration mode
    kNoSlave,   // no unconfigured slave answered the reset request
    kMismatch,  // a known word was not confirmed, or the final check failed
  };
  struct Step {
    bool send = false;
    Result result = Result::kRunning;
  };

  FastscanMaster() : FastscanMaster(Options{}) {}
  explicit FastscanMaster(Options options) : options_(options) {}

  /// Starts a scan: sends the reset request (bit_checked 0x80).
  Step Start(double now_s, CanFrame* out);
  /// Feeds frames from 0x7E4; identify-slave answers count as matches.
  Step OnFrame(const CanFrame& frame, double now_s, CanFrame* out);
  /// Advances on timeouts (no answer = the tested bit is 1).
  Step Poll(double now_s, CanFrame* out);

  const Identity& identity() const { return id_; }
  /// Requests sent so far in this scan (for the bus budget and benchmarks).
  int requests_sent() const { return requests_; }

 private:
  enum class Phase : uint8_t { kIdle, kReset, kScanBit, kVerify, kDone };
  Step SendCurrent(double now_s, CanFrame* out);
  Step Advance(bool answered, double now_s, CanFrame* out);

  Options options_;
  Phase phase_ = Phase::kIdle;
  Identity id_;
  int sub_ = 0;
  int bit_ = 31;
  bool answered_ = false;
  double deadline_s_ = 0;
  int requests_ = 0;
};

}  // namespace snake::protocol::lss
