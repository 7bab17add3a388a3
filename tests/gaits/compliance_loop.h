#pragma once

// The per-tick cycle of gait-based compliant control (gait spec 4.2), shared by the tests that
// close the loop through a lag model and through vcan_sim's emulated chain:
//   feedback z_k -> GaitParameterEkf::Update(z_k, alpha'_cmd of the last two commands)
//                -> CompliantController::Update(alpha_hat) -> theta_cmd.
#include <span>
#include <vector>

#include "snake/estimators/gait_parameter_ekf.h"
#include "snake/gaits/compliant_controller.h"

namespace snake::gaits::testing {

class ComplianceLoop {
 public:
  /// The EKF starts from the controller's first command and rates (gait spec 3.7) at t0_s.
  ComplianceLoop(const CompliantControllerOptions& options, double t0_s)
      : ctl_(options), ekf_(EkfOptions(options)), q_(static_cast<std::size_t>(options.gait.joint_count)) {
    ekf_.Reset(t0_s, ctl_.command(), ctl_.commanded_rates_per_s());
  }

  /// Restarts the EKF at t0_s from the controller's current command and rates.
  void ResetEkf(double t0_s) { ekf_.Reset(t0_s, ctl_.command(), ctl_.commanded_rates_per_s()); }

  static estimators::GaitParameterEkfOptions EkfOptions(const CompliantControllerOptions& options) {
    estimators::GaitParameterEkfOptions e;
    e.gait = options.gait;  // one measurement model for commands and estimates
    return e;
  }

  /// One tick with the joint feedback measured at t_s; the joint commands are in joints().
  CompliantResult Tick(double t_s, std::span<const double> feedback_rad, double dt_s,
                       std::span<const double> external = {}) {
    estimators::GaitMeasurement z;
    z.time_s = t_s;
    z.joint_angles_rad = feedback_rad;
    estimators::GaitCommand c;
    c.rates_per_s = ctl_.commanded_rates_per_s();
    ekf_status_ = ekf_.Update(z, c);
    CompliantInput in;
    in.estimate = ekf_.params();
    in.external = external;
    in.dt_s = dt_s;
    return ctl_.Update(in, q_);
  }

  CompliantController& controller() { return ctl_; }
  const CompliantController& controller() const { return ctl_; }
  const estimators::GaitParameterEkf& ekf() const { return ekf_; }
  estimators::GaitEkfStatus ekf_status() const { return ekf_status_; }
  const std::vector<double>& joints() const { return q_; }
  double estimate(int i) const { return ekf_.params()[static_cast<std::size_t>(i)]; }
  double command(int i) const { return ctl_.command()[static_cast<std::size_t>(i)]; }

 private:
  CompliantController ctl_;
  estimators::GaitParameterEkf ekf_;
  std::vector<double> q_;
  estimators::GaitEkfStatus ekf_status_ = estimators::GaitEkfStatus::kNotInitialized;
};

}  // namespace snake::gaits::testing
