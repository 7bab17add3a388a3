#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "snake/common/random.h"
#include "snake/protocol/meta_codec.h"
#include "snake/vcan_sim/firmware.h"
#include "snake/vcan_sim/sea_plant.h"
#include "snake/vcan_sim/sensors.h"
#include "snake/vcan_sim/thermal.h"

// One emulated SEA Snake module: its physics (SeaPlant, ThermalPlant), sensors, firmware, and
// the protocol behaviour of a real module: stateless meta-message transactions on any transport,
// applied between two control ticks (spec 9.3), replies to the sender, the command-lifetime
// lock, the neighbour table fed by the serial links, and the faults that can be injected.
//
// Threads: Tick(), StepPhysics() and the serial-link calls run on the simulation thread.
// HandleMeta() may be called from any transport thread: it validates and replies at once from
// the last published snapshot (as a module's comm thread would) and queues the transaction for
// the next tick. One mutex guards what the two sides share.
namespace snake::vcan_sim {

enum class Port : uint8_t { kProximal = 1, kDistal = 2 };  // values as in meta.proto
inline Port OtherPort(Port p) { return p == Port::kProximal ? Port::kDistal : Port::kProximal; }

enum class ModuleType : uint8_t { kHead = 1, kBody = 2, kTail = 3 };  // as in meta.proto

struct ModuleIdentity {
  uint32_t serial = 0;
  uint64_t mac = 0;
  uint32_t ipv4 = 0;
  uint32_t vendor_id = 0x53454153;  // "SEAS": not a CiA-assigned vendor ID (configuration)
  uint32_t product_code = 1;
  uint32_t revision = 0x00010000;
  ModuleType type = ModuleType::kBody;
  std::string firmware_version = "snake-sim 0.1.0";
  std::string hardware_version = "SEA Snake module (emulated)";
};

struct ModuleConfig {
  SeaPlantParams plant;
  FirmwareConfig firmware;
  SensorParams sensors;
  ThermalPlantParams thermal;
  double supply_voltage_V = 48.0;
  double announce_period_s = 0.1;   // LinkAnnounce on each serial port, about 10 Hz (spec 9.5)
  double neighbor_timeout_s = 0.5;  // T_to: a neighbour entry expires without announcements
};

/// Faults injected into a module (seeded and reproducible through the chain's RNG).
struct ModuleFaults {
  bool dead = false;                  // no motion, no replies, no announcements
  double data_removal_probability = 0;  // each sensor group dropped from feedback (Table 4.3)
  bool remove_all_data = false;       // every sensor group dropped (Table 4.4)
  // Spring softening (thesis 11.3): the true stiffness falls linearly by `softening_fraction`
  // (at most 0.5) over `softening_time_s` from `softening_start_s`.
  double softening_fraction = 0;
  double softening_start_s = 0;
  double softening_time_s = 60;
};

/// What a module hears on one serial port.
struct NeighborEntry {
  bool present = false;
  uint32_t serial = 0;
  uint64_t mac = 0;
  uint32_t ipv4 = 0;
  uint32_t vendor_id = 0, product_code = 0, revision = 0;
  uint8_t type = 0;
  Port remote_port = Port::kProximal;
  double last_rx_s = 0;
  bool link_invalid = false;  // the announcement left from a port that cannot mate with ours
};

/// The true IMU signals of a module (computed by the chain from the world and the kinematics).
struct ImuTruth {
  std::array<double, 3> specific_force_m_s2{0, 0, 9.81};
  std::array<double, 3> angular_rate_rad_s{0, 0, 0};
};

/// What a module reports, as one consistent copy (for the CAN node's PDOs).
struct FeedbackSnapshot {
  FirmwareStatus status;
  ImuReading imu;
  SensorReadings readings;
  double reported_position_rad = 0;
  bool dead = false;
};

/// Per-module counters for tests and status lines.
struct ModuleStats {
  uint64_t messages = 0;
  uint64_t replies = 0;
  uint64_t rejections = 0;
  uint64_t transactions_applied = 0;
  uint64_t commands_dropped = 0;  // accepted, then refused at the tick because a fault latched
  uint64_t announces_sent = 0;
  uint64_t announces_received = 0;
  uint64_t serial_forwarded = 0;
  uint32_t boot_count = 1;
};

class Module {
 public:
  Module(const ModuleConfig& config, const ModuleIdentity& identity, uint64_t seed);

  const ModuleIdentity& identity() const { return identity_; }

  // ---- simulation thread ----
  /// Applies queued transactions, samples the sensors, runs the firmware and publishes the
  /// snapshot replies are built from.
  void Tick(double now_s, double dt, const ImuTruth& imu);
  /// Integrates the physics over dt with the PWM of the last tick.
  void StepPhysics(double external_torque_Nm, double dt, double now_s);
  /// Reboots the module: firmware state, sequence numbers and uptime restart.
  void Reboot(double now_s);

  /// A frame arriving on a serial port: an announcement from a neighbour, a request (handled
  /// and/or passed on away from the host) or a reply (passed on toward the host). Frames to
  /// send go out through `send(port, payload)`.
  using SerialSend = std::function<void(Port, std::span<const uint8_t>)>;
  void OnSerialFrame(Port port, std::span<const uint8_t> payload, double now_s,
                     const SerialSend& send);
  /// The announcement to send on `port` now, if one is due. Returns its size (0 = none).
  size_t MakeAnnounce(Port port, double now_s, std::span<uint8_t> out);
  /// Drops neighbour entries older than the timeout.
  void ExpireNeighbors(double now_s);

  // ---- any thread ----
  /// Handles one meta-message from a transport. Returns the size of the reply written to
  /// `reply` (0: nothing to send back).
  size_t HandleMeta(std::span<const uint8_t> payload, double now_s, std::span<uint8_t> reply);

  /// Queues a cyclic command from the CAN node (applied at the next tick). False while a fault
  /// is latched (the command is refused, as on the other transports).
  bool SubmitCommand(const CommandUpdate& command);
  /// Settings changes from the CAN node's object dictionary (simulation thread).
  template <typename F>
  void WithConfig(F f) {
    std::lock_guard<std::mutex> lock(mu_);
    f(firmware_.mutable_config());
  }
  /// Clears latched faults now (CAN object 0x2300:1; simulation thread).
  uint32_t ClearFaultsNow();
  FeedbackSnapshot snapshot() const;
  uint32_t boot_count() const;

  // Fault injection and introspection (any thread).
  void SetFaults(const ModuleFaults& faults);
  ModuleFaults faults() const;
  SensorFaults* sensor_faults() { return sensors_.mutable_faults(); }  // simulation thread only
  ModuleStats stats() const;
  NeighborEntry neighbor(Port port) const;
  FirmwareStatus firmware_status() const;
  double uptime_s(double now_s) const;

  // Simulation-thread access for ground truth and for the CAN node.
  const SeaPlant& plant() const { return plant_; }
  const ThermalPlant& thermal_plant() const { return thermal_plant_; }
  Firmware* firmware() { return &firmware_; }
  Sensors* sensors() { return &sensors_; }
  const ImuReading& imu_reading() const { return imu_; }
  double reported_position_rad() const { return reported_position_rad_; }
  std::mutex& mutex() const { return mu_; }

 private:
  struct LoopUpdate {
    std::optional<double> kp, ki, kd, deadzone, punch, output_max, integral_limit;
    std::optional<bool> d_on_measurement;
  };
  struct Transaction {
    CommandUpdate command;
    LoopUpdate loops[3];  // position, velocity, torque
    std::optional<double> spring_constant, deflection_offset, torque_feedforward;
    std::optional<uint32_t> lifetime_ms;
    std::optional<LifetimePolicy> policy;
    bool clear_fault = false;
    bool reset = false;
  };

  size_t HandleLocked(const v1::MetaMessage& request, double now_s, std::span<uint8_t> reply,
                      uint32_t serial_source);
  size_t Reject(const v1::MetaMessage& request, double now_s, v1::RejectCode code,
                const std::string& field, const std::string& detail, std::span<uint8_t> reply);
  void FillHeader(const v1::MetaMessage& request, double now_s, v1::Header* h);
  void FillFeedback(v1::Feedback* f);
  void FillInfo(double now_s, v1::Info* info);
  void Apply(const Transaction& t, double now_s);
  size_t Encode(std::span<uint8_t> out);
  bool InternalDead() const { return faults_.dead; }
  void ReceiveAnnounce(Port port, const v1::LinkAnnounce& a, double now_s);

  ModuleConfig config_;
  ModuleIdentity identity_;
  SeaPlant plant_;
  ThermalPlant thermal_plant_;
  Firmware firmware_;
  Sensors sensors_;
  ImuReading imu_;
  double pwm_ = 0;
  double reported_position_rad_ = 0;
  double boot_s_ = 0;
  double next_announce_s_[2] = {0, 0};
  double spring_nominal_Nm_rad_;

  mutable std::mutex mu_;
  // Guarded by mu_:
  std::vector<Transaction> inbox_, applying_;
  FirmwareStatus snapshot_;
  ImuReading imu_snapshot_;
  SensorReadings readings_snapshot_;
  double reported_snapshot_ = 0;
  NeighborEntry neighbors_[2];
  ModuleFaults faults_;
  ModuleStats stats_;
  uint32_t sequence_ = 0;
  uint32_t lease_client_ = 0;
  double lease_until_s_ = -1;
  Rng comm_rng_;
  v1::MetaMessage rx_msg_, tx_msg_;
  std::optional<Port> upstream_port_;  // where host traffic arrives on the serial chain
};

}  // namespace snake::vcan_sim
