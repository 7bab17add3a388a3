#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

// Host-side winding-temperature estimator for every module of a chain (thesis App. B.3.4,
// Fig. B.10; spec thesis_sea_control.md section 8). It supplies the daemon's derating (a scale
// on each module's current/torque limit) and its warning and over-temperature levels.
//
// Model (spec 8.2, reading A11: the sensor-anchored two-node network, placeholder values):
//   P = I^2 R_w20 (1 + alpha (T_w - 20))
//   C_w T_w' = P - (T_w - T_h) / R_wh
//   C_h T_h' = (T_w - T_h) / R_wh - (T_h - T_s) / R_hs
// The spec anchors the network to the measured sensor temperature T_s. Here T_s is a third
// state, a random walk observed by the sensor, so the filter is a small linear Kalman filter:
// the sensor reading corrects T_s, and through the covariance T_h and T_w; the sensor's noise
// and quantisation are filtered instead of being fed straight into the network, and the winding
// estimate gets a standard deviation. With a noise-free sensor (sensor_sigma_K -> 0) it reduces
// to the spec's explicit-Euler model exactly, so the spec's T19-T21 numbers apply.
//
// Steps are explicit Euler with both fluxes computed before either update (spec 8.2), the
// current of the new sample held over the step (as the module firmware does), and steps longer
// than max_substep_s split.
//
// Update() neither allocates, locks nor throws: it returns a status, counted per reason.
namespace snake::estimators {

struct ThermalOptions {
  int num_modules = 16;

  // Network (spec 8.2 placeholders; the thesis gives no values).
  double winding_resistance_20C_ohm = 69.9;
  /// Copper's 0.00393 /K by default, unlike the spec's optional 0: the heat really grows with
  /// the winding temperature, and leaving it out under-estimates a hot winding (at 0.3 A by
  /// 24 K, spec T19 vs T21), the unsafe side for derating. Set 0 for the spec's T19/T20.
  double copper_coefficient_per_K = 0.00393;
  double winding_to_housing_K_per_W = 4.0;   // R_wh
  double winding_capacitance_J_per_K = 2.0;  // C_w
  double housing_to_sensor_K_per_W = 6.0;    // R_hs
  double housing_capacitance_J_per_K = 20.0; // C_h

  // Noise model (interpretation; the thesis has none).
  /// Relative error of the heat input (resistance, current gain), as a process noise on T_w
  /// that is white over `power_error_correlation_s`.
  double power_sigma_fraction = 0.1;
  double power_error_correlation_s = 1.0;
  /// Floors of the process noise of the winding and housing nodes (unmodelled heat paths).
  double winding_process_sigma_K_per_sqrt_s = 0.01;
  double housing_process_sigma_K_per_sqrt_s = 0.01;
  /// The sensor node is the network's boundary, with no model of its own: a random walk.
  double sensor_node_sigma_K_per_sqrt_s = 0.05;
  /// Sensor noise (the emulator's 0.1 K plus 0.0625 K quantisation is about 0.1 K).
  double sensor_sigma_K = 0.1;
  /// At the first sample every node starts at the sensor reading (spec 8.2, power-up); a module
  /// that was already working may be hotter than its sensor, hence a wider winding sigma.
  double initial_winding_sigma_K = 3.0;
  double initial_housing_sigma_K = 1.0;

  // Use of the estimate (spec 8.4, reading A12): derating 1 up to warn_C, linear to 0 at max_C.
  double warn_C = 85.0;
  double max_C = 100.0;
  /// The over-temperature level, entered at max_C, is left only below clear_C (hysteresis, as
  /// the module firmware's fault clear).
  double clear_C = 80.0;
  /// Derate on T_w + margin * sigma (0: on the estimate itself, the spec's reading).
  double derate_sigma_margin = 0.0;

  // Time handling.
  double max_substep_s = 0.05;  // longer steps are split (explicit Euler stays accurate)
  /// A gap longer than this restarts the module's estimate from the sensor (status kRestarted):
  /// the current over the gap is unknown.
  double max_gap_s = 30.0;
};

enum class ThermalStatus : uint8_t {
  kOk = 0,
  kInitialized,         // first sample (or after Reset / a gap): states set from the sensor
  kRestarted,           // gap longer than max_gap_s: re-initialised from the sensor
  kRejectedNaN,         // NaN or infinite input
  kRejectedDt,          // time went backwards (dt < 0)
  kRejectedDuplicateTimestamp,  // dt == 0
  kRejectedModule,      // module index out of range
  kRejectedSpanSize,    // Update(span) with a span not of num_modules samples
};
inline constexpr std::size_t kNumThermalStatuses = 8;
std::string_view ToString(ThermalStatus s);
inline bool Accepted(ThermalStatus s) {
  return s == ThermalStatus::kOk || s == ThermalStatus::kInitialized || s == ThermalStatus::kRestarted;
}

enum class ThermalLevel : uint8_t {
  kUnknown = 0,      // no sample yet
  kNormal,           // below warn_C: derating 1
  kWarning,          // warn_C .. max_C: derating active
  kOverTemperature,  // reached max_C, until below clear_C: derating 0
};
std::string_view ToString(ThermalLevel l);

struct ThermalSample {
  double time_s = 0;     // sample time (module or host clock, monotonic per module)
  double current_A = 0;  // motor winding current (signed or not; only I^2 enters)
  double sensor_C = 0;   // board/housing temperature sensor
};

struct ThermalEstimate {
  double winding_C = 0;
  double winding_sigma_K = 0;
  double housing_C = 0;
  double housing_sigma_K = 0;
  double sensor_C = 0;   // filtered sensor node
  double power_W = 0;    // heat of the last step
  double derating = 1;   // scale of the current/torque limit in [0, 1]
  ThermalLevel level = ThermalLevel::kUnknown;
  bool initialized = false;
};

class ThermalEstimator {
 public:
  /// @throws std::invalid_argument on a non-positive size, resistance, capacitance or step, or
  /// thresholds not ordered clear_C <= max_C and warn_C < max_C.
  explicit ThermalEstimator(const ThermalOptions& options = {});

  /// One sample of one module.
  ThermalStatus Update(std::size_t module, const ThermalSample& sample);
  /// One sample of every module (samples[i] for module i). Returns the number accepted;
  /// per-module results are in last_status().
  std::size_t Update(std::span<const ThermalSample> samples);

  /// Forgets a module's state: the next sample initialises it.
  void Reset(std::size_t module);
  /// Starts a module at known temperatures (e.g. the firmware's own estimate at start-up).
  void Reset(std::size_t module, double time_s, double winding_C, double housing_C, double sensor_C);

  const ThermalEstimate& estimate(std::size_t module) const { return modules_[module].out; }
  ThermalStatus last_status(std::size_t module) const { return modules_[module].last; }
  /// Counts per status, over all modules and per module.
  uint64_t count(ThermalStatus s) const { return counts_[static_cast<std::size_t>(s)]; }
  uint64_t count(std::size_t module, ThermalStatus s) const {
    return modules_[module].counts[static_cast<std::size_t>(s)];
  }
  /// Chain summaries for the daemon: the smallest derating, the highest level, the hottest
  /// winding (modules without a sample are skipped).
  double MinDerating() const;
  ThermalLevel MaxLevel() const;
  double MaxWinding_C() const;

  /// Derating of spec 8.4 for a winding temperature.
  static double Derating(double winding_C, double warn_C, double max_C);

  int num_modules() const { return static_cast<int>(modules_.size()); }
  const ThermalOptions& options() const { return options_; }
  /// New derating levels (a reload of the daemon's temperature limits): they apply from the
  /// next sample; clear_C is lowered to warn_C when above it. False, and nothing changes,
  /// unless 0 <= warn_C < max_C. No allocation.
  bool SetLevels(double warn_C, double max_C) noexcept;

 private:
  struct ModuleState {
    std::array<double, 3> x{};   // T_w, T_h, T_s
    std::array<double, 9> p{};   // covariance, row-major
    double last_time_s = 0;
    ThermalEstimate out;
    ThermalStatus last = ThermalStatus::kOk;
    std::array<uint64_t, kNumThermalStatuses> counts{};
  };

  ThermalStatus Count(ModuleState* m, ThermalStatus s);
  void Initialize(ModuleState* m, double time_s, double winding_C, double housing_C, double sensor_C,
                  double sigma_w, double sigma_h);
  void Predict(ModuleState* m, double current_A, double dt);
  void Correct(ModuleState* m, double sensor_C);
  void Publish(ModuleState* m);

  ThermalOptions options_;
  std::vector<ModuleState> modules_;  // sized once, at construction
  std::array<uint64_t, kNumThermalStatuses> counts_{};
};

}  // namespace snake::estimators
