#pragma once

#include <array>
#include <cstdint>
#include <span>

#include <Eigen/Cholesky>
#include <Eigen/Core>

// Outlier detection of the pose filter (thesis Ch. 4.3, Algorithm 1; spec 4.10): a sensor s (one
// 3-axis accelerometer or gyro) whose leave-one-out squared Mahalanobis distance
// d^-s = r^-sT [S^-s]^-1 r^-s stands out from the other sensors' is flagged.
//
// Readings taken (spec section 6):
// - A8: the statistics run per sensor type (accelerometers and gyros apart), discarding
//   round(group size / 4) smallest distances from each; OutlierGrouping::kSingleGroup is the
//   32-sensor alternative.
// - A9: w = (d^-s - mu)^2 / sigma^2 is compared with xi as written; kSqrtW compares sqrt(w).
// - A10: two-sided (as written); one_sided flags only d^-s < mu.
// - sigma is the sample standard deviation (ddof 1), floored at min_sigma.
// - Missing (or already inflated) sensors are excluded from mu and sigma and never flagged.
// Default xi = 50: the spec's false-flag analysis (7.5 OD-2) gives 0.022 false flags per clean
// sensor per step for groups of 16 at xi = 50 (0.055 at 25, 0.13 at 10) and says to pick
// 25-50; we take the end with the fewest lost clean sensors, since real outliers (sign flips,
// dead IMUs) are "often greater than 100 standard deviations from the mean".
namespace snake::estimators {

inline constexpr int kMaxSensors = 128;  // 2 x kMaxModules 3-axis sensors

enum class OutlierGrouping : uint8_t { kPerSensorType, kSingleGroup };
enum class OutlierThresholdOn : uint8_t { kW, kSqrtW };

struct OutlierOptions {
  double threshold = 50;  // xi
  /// Smallest distances left out of mu and sigma per group; -1 = round(group size / 4) (the
  /// thesis's 4 of 16).
  int discard = -1;
  OutlierGrouping grouping = OutlierGrouping::kPerSensorType;
  OutlierThresholdOn threshold_on = OutlierThresholdOn::kW;
  bool one_sided = false;
  double min_sigma = 1e-9;  // floor of sigma (in units of d)
};

/// The decision of Algorithm 1 from the leave-one-out distances. Allocation-free.
class OutlierClassifier {
 public:
  /// @throws std::invalid_argument naming the bad option.
  explicit OutlierClassifier(const OutlierOptions& options = {});
  const OutlierOptions& options() const { return options_; }

  /// `d_loo[s]`: d^-s; `group[s]`: 0 or 1 (the sensor type; ignored for kSingleGroup);
  /// `valid[s]` 0 excludes s (missing). Writes `flags[s]` (1 = outlier) and, if not empty,
  /// `w[s]`; returns the number flagged. Spans of one size <= kMaxSensors.
  int Classify(std::span<const double> d_loo, std::span<const uint8_t> group, std::span<const uint8_t> valid,
               std::span<uint8_t> flags, std::span<double> w = {}) const;

 private:
  OutlierOptions options_;
};

/// Leave-one-out distances d^-s for 3-row sensor blocks of an innovation r with covariance S.
/// Sized once for the largest S; every call is allocation-free for that size.
class LeaveOneOutDistances {
 public:
  /// `dimension`: rows of S and r; `sensor_rows[s]`: first row of sensor s (3 rows each).
  LeaveOneOutDistances(int dimension, std::span<const int> sensor_rows);
  int sensor_count() const { return sensors_; }

  /// Efficient: S^-1 once, then d^-s = d - u_s^T C_s^-1 u_s with u = S^-1 r and C_s the 3x3
  /// block of S^-1 (spec 4.10's exact shortcut of (4.21)). O(dim^3) once + O(27) per sensor.
  /// Returns false if S is not positive definite. Also writes d (the full distance).
  bool Efficient(const Eigen::Ref<const Eigen::MatrixXd>& s, const Eigen::Ref<const Eigen::VectorXd>& r,
                 std::span<double> d_loo, double* d = nullptr);
  /// (4.21) as printed: [S^-s]^-1 = A - B C^-1 B^T from the blocks of S^-1, then the quadratic
  /// form on r^-s. O(dim^2) per sensor.
  bool BlockInverse(const Eigen::Ref<const Eigen::MatrixXd>& s, const Eigen::Ref<const Eigen::VectorXd>& r,
                    std::span<double> d_loo);
  /// Naive: re-factorise S^-s for every sensor, O(dim^3) per sensor (the benchmark's baseline
  /// and the test's reference).
  bool Naive(const Eigen::Ref<const Eigen::MatrixXd>& s, const Eigen::Ref<const Eigen::VectorXd>& r,
             std::span<double> d_loo);

 private:
  void Reduce(int sensor, const Eigen::Ref<const Eigen::MatrixXd>& full, const Eigen::Ref<const Eigen::VectorXd>& r);

  int dim_;
  int sensors_;
  std::array<int, kMaxSensors> rows_{};
  Eigen::LLT<Eigen::MatrixXd> llt_;        // dim x dim
  Eigen::LLT<Eigen::MatrixXd> llt_small_;  // (dim - 3) x (dim - 3)
  Eigen::MatrixXd inverse_;                // S^-1
  Eigen::MatrixXd reduced_;                // S^-s or [S^-s]^-1
  Eigen::VectorXd u_, r_reduced_, tmp_;
  Eigen::MatrixXd b_;                      // (dim - 3) x 3
  Eigen::MatrixXd cb_;                     // 3 x (dim - 3)
};

}  // namespace snake::estimators
