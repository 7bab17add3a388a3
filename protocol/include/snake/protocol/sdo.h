#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "snake/protocol/can_frame.h"
#include "snake/protocol/status.h"

// CiA 301 SDO: expedited and segmented transfers (block transfer is not provided: a block
// request is answered with abort 0x05040001). The codec and both state machines are pure: they
// take frames and the current time and return frames to send; no sockets, no threads, no
// allocation. The client talks to one server at a time; a master keeps one client per node.
namespace snake::protocol::od {
class ObjectDictionary;
}

namespace snake::protocol::sdo {

/// CiA 301 abort codes (Table 22). kNone is not sent on the wire.
enum class Abort : uint32_t {
  kNone = 0,
  kToggleBit = 0x05030000,
  kTimeout = 0x05040000,
  kInvalidCommand = 0x05040001,
  kInvalidBlockSize = 0x05040002,
  kOutOfMemory = 0x05040005,
  kUnsupportedAccess = 0x06010000,
  kWriteOnly = 0x06010001,
  kReadOnly = 0x06010002,
  kNoObject = 0x06020000,
  kCannotMap = 0x06040041,
  kParameterIncompatible = 0x06040043,
  kHardware = 0x06060000,
  kTypeMismatch = 0x06070010,
  kLengthTooHigh = 0x06070012,
  kLengthTooLow = 0x06070013,
  kNoSubindex = 0x06090011,
  kInvalidValue = 0x06090030,
  kValueTooHigh = 0x06090031,
  kValueTooLow = 0x06090032,
  kGeneral = 0x08000000,
  kCannotStore = 0x08000020,
  kLocalControl = 0x08000021,
  kDeviceState = 0x08000022,
};
std::string_view AbortName(Abort a);

/// Largest object either side transfers (segmented). Longer objects abort with kOutOfMemory.
inline constexpr size_t kMaxTransferBytes = 1024;

enum class Direction : uint8_t {
  kClientToServer,  // COB-ID 0x600 + node (host requests)
  kServerToClient,  // COB-ID 0x580 + node (module responses)
};

/// The same five commands exist in both directions; the direction says whether a message is a
/// request (client to server) or its response.
enum class Command : uint8_t {
  kDownloadInitiate,
  kDownloadSegment,
  kUploadInitiate,
  kUploadSegment,
  kAbort,
};

/// One decoded SDO frame.
struct Message {
  Command command = Command::kAbort;
  uint16_t index = 0;           // initiate and abort
  uint8_t subindex = 0;         // initiate and abort
  bool expedited = false;       // initiate: data in the frame
  bool size_indicated = false;  // initiate: `size` (segmented) or data_len (expedited) is valid
  uint32_t size = 0;            // initiate, segmented: total bytes to transfer
  bool toggle = false;          // segment
  bool last = false;            // segment: no more segments follow
  uint8_t data_len = 0;         // expedited (1..4) or segment (0..7) data bytes
  std::array<uint8_t, 7> data{};
  uint32_t abort_code = 0;      // abort
};

CanFrame Encode(Direction direction, uint8_t node_id, const Message& message);
/// Decodes an 8-byte SDO frame for `direction`. kWrongId if the COB-ID is not an SDO of that
/// direction; kUnsupported for block-transfer command specifiers; kMalformed for reserved ones.
DecodeStatus Decode(Direction direction, const CanFrame& frame, uint8_t* node_id, Message* message);

/// Server side (the module). Answers one client; a new initiate aborts a transfer in progress.
class Server {
 public:
  struct Options {
    double segment_timeout_s = 1.0;  // a segmented transfer with no frame for this long aborts
  };
  struct Stats {
    uint64_t requests = 0;
    uint64_t aborts_sent = 0;
    uint64_t malformed = 0;
  };

  /// `dictionary` must outlive the server.
  Server(uint8_t node_id, od::ObjectDictionary* dictionary, Options options);
  Server(uint8_t node_id, od::ObjectDictionary* dictionary) : Server(node_id, dictionary, Options{}) {}

  void set_node_id(uint8_t node_id) { node_id_ = node_id; Reset(); }
  uint8_t node_id() const { return node_id_; }

  /// Handles a frame addressed to 0x600 + node_id. Returns true and fills `reply` when a frame
  /// must be sent. Frames for other identifiers are ignored (false).
  bool OnFrame(const CanFrame& request, double now_s, CanFrame* reply);
  /// Aborts a stalled segmented transfer; returns true with the abort frame to send.
  bool Poll(double now_s, CanFrame* reply);
  /// Drops any transfer in progress (NMT reset communication).
  void Reset();

  bool busy() const { return state_ != State::kIdle; }
  const Stats& stats() const { return stats_; }

 private:
  enum class State : uint8_t { kIdle, kDownloading, kUploading };
  bool SendAbort(uint16_t index, uint8_t subindex, Abort code, CanFrame* reply);

  uint8_t node_id_;
  od::ObjectDictionary* dictionary_;
  Options options_;
  State state_ = State::kIdle;
  uint16_t index_ = 0;
  uint8_t subindex_ = 0;
  bool toggle_ = false;
  size_t size_ = 0;        // download: announced size (0 = not indicated); upload: object size
  size_t offset_ = 0;
  double deadline_s_ = 0;
  std::array<uint8_t, kMaxTransferBytes> buffer_{};
  Stats stats_;
};

/// Client side (the host). One transfer at a time.
class Client {
 public:
  struct Options {
    double timeout_s = 0.05;  // per response
  };
  enum class State : uint8_t { kIdle, kBusy, kDone, kAborted };
  /// What a call produced: maybe a frame to send, and the state after the call.
  struct Step {
    bool send = false;
    State state = State::kIdle;
  };

  Client() : Client(Options{}) {}
  explicit Client(Options options) : options_(options) {}

  /// Starts reading (index, subindex) from `node_id`. False if a transfer is in progress.
  bool StartUpload(uint8_t node_id, uint16_t index, uint8_t subindex, double now_s, CanFrame* out);
  /// Starts writing `data` (1..kMaxTransferBytes bytes). False if busy or `data` is too large.
  bool StartDownload(uint8_t node_id, uint16_t index, uint8_t subindex,
                     std::span<const uint8_t> data, double now_s, CanFrame* out);
  /// Feeds a received frame. Frames that are not this transfer's responses change nothing.
  Step OnFrame(const CanFrame& frame, double now_s, CanFrame* out);
  /// Checks the response timeout; on expiry sends an abort (kTimeout) and ends the transfer.
  Step Poll(double now_s, CanFrame* out);
  /// Abandons the transfer in progress without sending anything.
  void Cancel() { state_ = State::kIdle; }

  State state() const { return state_; }
  /// Upload result once kDone (valid until the next Start*).
  std::span<const uint8_t> data() const { return {buffer_.data(), size_}; }
  Abort abort_code() const { return abort_; }
  bool aborted_by_server() const { return aborted_by_server_; }
  uint16_t index() const { return index_; }
  uint8_t subindex() const { return subindex_; }

 private:
  enum class Phase : uint8_t { kUploadInitiate, kUploadSegment, kDownloadInitiate, kDownloadSegment };
  Step Fail(Abort code, bool send_abort, CanFrame* out);
  void BuildNextDownloadSegment(CanFrame* out);

  Options options_;
  State state_ = State::kIdle;
  Phase phase_ = Phase::kUploadInitiate;
  uint8_t node_id_ = 0;
  uint16_t index_ = 0;
  uint8_t subindex_ = 0;
  bool toggle_ = false;
  size_t size_ = 0;           // bytes received (upload) or to send (download)
  size_t expected_size_ = 0;  // upload: size indicated by the server (0 = not indicated)
  size_t offset_ = 0;         // download: bytes sent
  double deadline_s_ = 0;
  Abort abort_ = Abort::kNone;
  bool aborted_by_server_ = false;
  std::array<uint8_t, kMaxTransferBytes> buffer_{};
};

}  // namespace snake::protocol::sdo
