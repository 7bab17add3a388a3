#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

// Online calibration of each module's series-elastic spring constant k_s (thesis 11, "Online
// Calibration": rubber springs soften by up to 50 % with use; the goal is a torque estimate
// within 10 %; spec thesis_sea_control.md 2.5, 2.7). The module measures torque only through
// k_s * deflection, with a k_s configured once (spec 2.7), so softening goes unseen there. An
// independent torque is the motor's: tau_mot = K_I * I, with K_I = eta K_t efficiency (spec 1.4).
//
// Measurement model (the motor side of spec 3.3, output-referred, J = eta^2 I_m):
//   K_I I - b_m th_g' - J th_g'' - b_s delta' = k_s (delta - delta_0)
// Differentiating encoder angles twice is hopeless (0.5 mrad of jitter becomes ~10^3 rad/s^2
// at 1 kHz), so both sides go through the same low-pass G(s) = w^3/(s + w)^3, whose states give
// the filtered rate and acceleration (the classic filtered regression of adaptive control); the
// equation holds for the filtered signals because G is linear and time-invariant. Third order,
// not second, so that s^2 G is strictly proper: the filtered acceleration is a state, not a
// function of the latest input, which at host rates would add the held input's sawtooth
// (J w^2 th_g' dt/2, a bias of several per cent at 100 Hz).
//
// Estimator: a scalar Kalman filter on k_s with a random-walk model, rather than recursive
// least squares with exponential forgetting: forgetting discounts old information whether or
// not new information arrives, so without excitation the RLS covariance grows exponentially
// (wind-up) and the next sample throws the estimate about; the random walk grows the variance
// only linearly, at a rate stated in physical units (how fast a spring can soften), and the
// measurement noise is a torque in N*m. The variance is also capped.
//
// Excitation heuristic (the thesis's "points in time where the motor current is a reasonable
// estimate", not specified further): a sample updates k_s only when
//   * the filtered deflection is at least min_deflection_rad (else kHeldNotExcited), and
//   * the modelled dynamic terms are at most max_dynamic_fraction of the filtered motor torque
//     (else kHeldDynamic: fast motion, where errors in J and b_m dominate), and
//   * optionally, the motor is turning (min_motor_rate_rad_s; gear stiction holds torque at
//     zero current when it is still, thesis Fig. 7.7; off by default, the emulator has none).
// Otherwise the estimate is held, never drifts, and the reason is counted.
//
// Update() neither allocates, locks nor throws: it returns a status, counted per reason.
namespace snake::estimators {

struct SpringStiffnessOptions {
  int num_modules = 16;

  /// Prior: Table 8.1's 8 N*m/rad, known to about 20 % (thesis 9: springs calibrated "within
  /// about 20 %").
  double initial_stiffness_Nm_per_rad = 8.0;
  double initial_stiffness_sigma_Nm_per_rad = 1.6;
  /// Random walk of k_s. Real springs soften over hours; 0.3 N*m/rad/sqrt(s) also follows the
  /// emulator's harshest fault (50 % within a minute) to within a few per cent.
  double stiffness_drift_Nm_per_rad_sqrt_s = 0.3;
  /// The variance never grows past this many initial sigmas (no wind-up while held).
  double max_sigma_factor = 2.0;
  /// Torque-equation error of the filtered signals (current noise, model errors), N*m.
  double torque_sigma_Nm = 0.1;
  /// Plausible range; the estimate is clamped into it.
  double min_stiffness_Nm_per_rad = 1.0;
  double max_stiffness_Nm_per_rad = 30.0;

  // Actuator model (spec 1.4, 3.2).
  double motor_torque_per_amp_Nm_per_A = 349.0 * 0.0374 * 0.75;  // eta K_t efficiency = 9.789
  double reflected_inertia_kgm2 = 349.0 * 349.0 * 5.1e-7;          // eta^2 I_m = 0.0621
  /// Output-referred mechanical loss of motor and gear. Table 8.1's 0.5 belongs to the torque-
  /// source model, where it also stands in for back-EMF; a measured current already includes
  /// back-EMF, so only the mechanical part remains (the emulator's voltage drive uses 0.05).
  double motor_damping_Nms_per_rad = 0.05;
  double spring_damping_Nms_per_rad = 0.02;  // b_s, Table 8.1
  /// Deflection zero offset delta_0 (spec 2.7), the same one the firmware is configured with;
  /// set_deflection_offset() overrides it per module.
  double deflection_offset_rad = 0.0;

  // Signal filter and excitation heuristic.
  double filter_cutoff_hz = 2.0;
  double min_deflection_rad = 0.03;
  /// With J or b_m wrong by a fraction e, an accepted sample's torque error is at most
  /// e * max_dynamic_fraction of the motor torque (0.2: 10 % for a 50 % inertia error).
  double max_dynamic_fraction = 0.2;
  double min_motor_rate_rad_s = 0.0;
  /// After the first sample or a gap the filters start at rest on that sample; updates wait
  /// until their transient has gone.
  double settle_time_s = 1.0;  // 12/w at 2 Hz: the transient (1 + wt + (wt)^2/2) e^{-wt} < 1e-3
  /// A longer gap between samples restarts the filters (the estimate of k_s is kept).
  double max_gap_s = 0.25;
};

enum class SpringStatus : uint8_t {
  kOk = 0,          // k_s updated
  kHeldNotExcited,  // deflection too small to tell k_s: held
  kHeldDynamic,     // too much of the motor torque is inertia/damping: held
  kHeldMotorStill,  // motor not turning (stiction heuristic, when enabled): held
  kHeldSettling,    // filters settling after the first sample or a gap: held
  kInitialized,     // first sample: filters started
  kRestarted,       // gap longer than max_gap_s: filters restarted
  kRejectedNaN,     // NaN or infinite input
  kRejectedDt,      // time went backwards (dt < 0)
  kRejectedDuplicateTimestamp,  // dt == 0
  kRejectedModule,  // module index out of range
  kRejectedSpanSize,  // Update(span) with a span not of num_modules samples
};
inline constexpr std::size_t kNumSpringStatuses = 12;
std::string_view ToString(SpringStatus s);
/// The sample was used (filters advanced), whether or not k_s was updated.
inline bool Accepted(SpringStatus s) { return s < SpringStatus::kRejectedNaN; }

struct SpringSample {
  double time_s = 0;
  double deflection_rad = 0;   // th_g - th_out, raw (the feedback's deflection)
  double motor_angle_rad = 0;  // th_g, output-referred (the feedback's motor position)
  double motor_current_A = 0;  // signed winding current
};

struct SpringEstimate {
  double stiffness_Nm_per_rad = 0;
  double stiffness_sigma_Nm_per_rad = 0;
  double torque_Nm = 0;  // k_s (delta - delta_0) of the last sample
  bool excited = false;  // the last sample updated k_s
  uint64_t updates = 0;  // samples that updated k_s
};

class SpringStiffnessEstimator {
 public:
  /// @throws std::invalid_argument on a non-positive size, sigma, constant or cut-off, or an
  /// initial stiffness outside [min, max].
  explicit SpringStiffnessEstimator(const SpringStiffnessOptions& options = {});

  SpringStatus Update(std::size_t module, const SpringSample& sample);
  /// One sample of every module. Returns the number accepted; per-module results in
  /// last_status().
  std::size_t Update(std::span<const SpringSample> samples);

  /// Forgets the filters (k_s is kept) or, with a stiffness, restarts k_s at it too.
  void Reset(std::size_t module);
  void Reset(std::size_t module, double stiffness_Nm_per_rad, double sigma_Nm_per_rad);
  void set_deflection_offset(std::size_t module, double offset_rad);

  const SpringEstimate& estimate(std::size_t module) const { return modules_[module].out; }
  SpringStatus last_status(std::size_t module) const { return modules_[module].last; }
  uint64_t count(SpringStatus s) const { return counts_[static_cast<std::size_t>(s)]; }
  uint64_t count(std::size_t module, SpringStatus s) const {
    return modules_[module].counts[static_cast<std::size_t>(s)];
  }

  int num_modules() const { return static_cast<int>(modules_.size()); }
  const SpringStiffnessOptions& options() const { return options_; }

 private:
  /// G(s) = w^3/(s + w)^3 as three first-order stages x1 -> x2 -> x3 = G u.
  struct Filter {
    double x1 = 0, x2 = 0, x3 = 0;
    void Start(double u) { x1 = x2 = x3 = u; }
    void Step(double u, double decay, double wh);
    double Value() const { return x3; }
    double Rate(double w) const { return w * (x2 - x3); }                     // s G u
    double Accel(double w) const { return w * w * (x1 - 2 * x2 + x3); }       // s^2 G u
  };
  struct ModuleState {
    Filter torque, deflection, motor;
    double k = 0, var = 0;
    double offset_rad = 0;
    double last_time_s = 0;
    double settle_until_s = 0;
    bool started = false;
    SpringEstimate out;
    SpringStatus last = SpringStatus::kOk;
    std::array<uint64_t, kNumSpringStatuses> counts{};
  };

  SpringStatus Count(ModuleState* m, SpringStatus s);
  void Start(ModuleState* m, const SpringSample& s);

  SpringStiffnessOptions options_;
  double w_rad_s_ = 0;
  double max_var_ = 0;
  std::vector<ModuleState> modules_;  // sized once, at construction
  std::array<uint64_t, kNumSpringStatuses> counts_{};
};

}  // namespace snake::estimators
