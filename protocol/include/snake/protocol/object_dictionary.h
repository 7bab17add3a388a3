#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "snake/protocol/sdo.h"

// The object dictionary seen through SDO, and the snake module's dictionary (protocol/CAN.md).
namespace snake::protocol::od {

enum class Type : uint8_t {
  kBoolean, kU8, kU16, kU32, kI8, kI16, kI32, kReal32, kVisibleString, kOctetString,
};
enum class Access : uint8_t { kConst, kRo, kWo, kRw };

/// Size in bytes of a fixed-size type; 0 for strings.
size_t TypeSize(Type t);
std::string_view TypeName(Type t);

/// One sub-index of the dictionary. Numeric entries have an inclusive [min, max] range that
/// remote writes must respect; string entries have a maximum size.
struct Entry {
  uint16_t index = 0;
  uint8_t subindex = 0;
  Type type = Type::kU8;
  Access access = Access::kRo;
  const char* name = "";
  const char* unit = "";
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  double default_value = 0;
  uint16_t max_size = 0;  // strings only
};

/// What an SDO server reads and writes. Implementations check access rights, sizes and ranges
/// and answer with the CiA 301 abort code of the first problem (kNone on success).
class ObjectDictionary {
 public:
  virtual ~ObjectDictionary() = default;
  /// Copies the value into `out`; *size is its length in bytes.
  virtual sdo::Abort Read(uint16_t index, uint8_t subindex, std::span<uint8_t> out,
                          size_t* size) = 0;
  virtual sdo::Abort Write(uint16_t index, uint8_t subindex, std::span<const uint8_t> data) = 0;
};

/// An in-memory dictionary built from a table of entries. Storage is allocated once, in the
/// constructor. Remote access (Read/Write) enforces the table; the owning device uses the Set*/
/// Get* functions, which bypass access rights (a device updates its own read-only values).
class Store final : public ObjectDictionary {
 public:
  /// Called before a remote write is committed; return kNone to accept, or an abort code.
  using WriteHook = std::function<sdo::Abort(const Entry&, std::span<const uint8_t>)>;

  /// @throws std::invalid_argument on duplicate (index, subindex) pairs or an entry whose
  /// default lies outside its range.
  explicit Store(std::span<const Entry> entries);

  sdo::Abort Read(uint16_t index, uint8_t subindex, std::span<uint8_t> out, size_t* size) override;
  sdo::Abort Write(uint16_t index, uint8_t subindex, std::span<const uint8_t> data) override;

  void set_write_hook(WriteHook hook) { write_hook_ = std::move(hook); }

  const Entry* Find(uint16_t index, uint8_t subindex) const;
  /// Sets a numeric entry (no range check: the device's own value). False if absent or a string.
  bool SetNumber(uint16_t index, uint8_t subindex, double value);
  std::optional<double> GetNumber(uint16_t index, uint8_t subindex) const;
  /// Sets a string entry, truncated to its max_size. False if absent or not a string.
  bool SetString(uint16_t index, uint8_t subindex, std::string_view value);
  std::optional<std::string> GetString(uint16_t index, uint8_t subindex) const;

  std::span<const Entry> entries() const { return entries_; }

 private:
  struct Slot {
    size_t offset = 0;
    size_t capacity = 0;
    size_t size = 0;
  };
  ptrdiff_t Locate(uint16_t index, uint8_t subindex) const;

  std::vector<Entry> entries_;  // sorted by (index, subindex)
  std::vector<Slot> slots_;
  std::vector<uint8_t> storage_;
  WriteHook write_hook_;
};

/// Encodes `value` as `type` (little-endian) into `out` (TypeSize(type) bytes).
void EncodeNumber(Type type, double value, uint8_t* out);
/// Decodes a numeric value of `type` from TypeSize(type) bytes.
double DecodeNumber(Type type, const uint8_t* in);

// ---- The snake module's dictionary (see protocol/CAN.md for every entry) ----
inline constexpr uint16_t kDeviceType = 0x1000;
inline constexpr uint16_t kErrorRegister = 0x1001;
inline constexpr uint16_t kHeartbeatTime = 0x1017;
inline constexpr uint16_t kIdentity = 0x1018;
inline constexpr uint16_t kRpdo1Communication = 0x1400;
inline constexpr uint16_t kTpdo1Communication = 0x1800;  // .. 0x1803 for TPDO4
inline constexpr uint16_t kModuleInfo = 0x2000;
inline constexpr uint16_t kNeighborProximal = 0x2001;
inline constexpr uint16_t kNeighborDistal = 0x2002;
inline constexpr uint16_t kPositionGains = 0x2100;
inline constexpr uint16_t kVelocityGains = 0x2101;
inline constexpr uint16_t kTorqueGains = 0x2102;
inline constexpr uint16_t kActuator = 0x2103;
inline constexpr uint16_t kCommandLifetime = 0x2200;
inline constexpr uint16_t kLifetimePolicy = 0x2201;
inline constexpr uint16_t kActions = 0x2300;
inline constexpr uint16_t kFaultStatus = 0x2400;

/// "save" in ASCII, little-endian (the CiA 301 0x1010 signature): writing it to 0x2300:3
/// persists the settings.
inline constexpr uint32_t kSaveSignature = 0x65766173;

/// The entries of a snake module's dictionary, sorted by (index, subindex).
std::span<const Entry> SnakeModuleEntries();

}  // namespace snake::protocol::od
