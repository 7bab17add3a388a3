#include "snake/estimators/outlier_detector.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <string>

#include <Eigen/LU>

#include "snake/common/assert.h"

namespace snake::estimators {

OutlierClassifier::OutlierClassifier(const OutlierOptions& options) : options_(options) {
  ThrowUnless(std::isfinite(options.threshold) && options.threshold > 0,
              "OutlierOptions::threshold must be finite and > 0, got " + std::to_string(options.threshold));
  ThrowUnless(options.discard >= -1 && options.discard < kMaxSensors,
              "OutlierOptions::discard must be -1 (a quarter) or 0.." + std::to_string(kMaxSensors - 1));
  ThrowUnless(std::isfinite(options.min_sigma) && options.min_sigma > 0, "OutlierOptions::min_sigma must be > 0");
}

int OutlierClassifier::Classify(std::span<const double> d_loo, std::span<const uint8_t> group,
                                std::span<const uint8_t> valid, std::span<uint8_t> flags,
                                std::span<double> w_out) const {
  const size_t n = d_loo.size();
  SNAKE_DEMAND(n <= static_cast<size_t>(kMaxSensors) && group.size() == n && valid.size() == n && flags.size() == n);
  SNAKE_DEMAND(w_out.empty() || w_out.size() == n);
  std::fill(flags.begin(), flags.end(), uint8_t{0});
  int flagged = 0;
  const int groups = options_.grouping == OutlierGrouping::kSingleGroup ? 1 : 2;
  for (int g = 0; g < groups; ++g) {
    std::array<double, kMaxSensors> sorted{};
    size_t count = 0;
    for (size_t s = 0; s < n; ++s) {
      if (valid[s] == 0 || (groups == 2 && group[s] != g)) continue;
      sorted[count++] = d_loo[s];
    }
    const int discard = options_.discard >= 0 ? options_.discard
                                              : static_cast<int>(std::lround(static_cast<double>(count) / 4.0));
    // Mean and sample deviation of the presumed inliers need two of them.
    if (count < static_cast<size_t>(discard) + 2) continue;
    std::sort(sorted.begin(), sorted.begin() + static_cast<long>(count));
    double mean = 0;
    const auto first = static_cast<size_t>(discard);
    for (size_t k = first; k < count; ++k) mean += sorted[k];
    const double kept = static_cast<double>(count - first);
    mean /= kept;
    double ss = 0;
    for (size_t k = first; k < count; ++k) ss += (sorted[k] - mean) * (sorted[k] - mean);
    const double sigma = std::max(std::sqrt(ss / (kept - 1)), options_.min_sigma);
    for (size_t s = 0; s < n; ++s) {
      if (valid[s] == 0 || (groups == 2 && group[s] != g)) continue;
      const double dev = d_loo[s] - mean;
      const double w = dev * dev / (sigma * sigma);
      if (!w_out.empty()) w_out[s] = w;
      const double score = options_.threshold_on == OutlierThresholdOn::kSqrtW ? std::sqrt(w) : w;
      if (score > options_.threshold && (!options_.one_sided || dev < 0)) {
        flags[s] = 1;
        ++flagged;
      }
    }
  }
  return flagged;
}

LeaveOneOutDistances::LeaveOneOutDistances(int dimension, std::span<const int> sensor_rows)
    : dim_(dimension),
      sensors_(static_cast<int>(sensor_rows.size())),
      llt_(dimension),
      llt_small_(std::max(dimension - 3, 1)),
      inverse_(dimension, dimension),
      reduced_(std::max(dimension - 3, 1), std::max(dimension - 3, 1)),
      u_(dimension),
      r_reduced_(std::max(dimension - 3, 1)),
      tmp_(std::max(dimension - 3, 1)),
      b_(std::max(dimension - 3, 1), 3),
      cb_(3, std::max(dimension - 3, 1)) {
  ThrowUnless(dimension >= 4, "LeaveOneOutDistances: dimension must be >= 4");
  ThrowUnless(sensor_rows.size() <= static_cast<size_t>(kMaxSensors), "LeaveOneOutDistances: too many sensors");
  for (size_t s = 0; s < sensor_rows.size(); ++s) {
    ThrowUnless(sensor_rows[s] >= 0 && sensor_rows[s] + 3 <= dimension,
                "LeaveOneOutDistances: sensor rows outside the dimension");
    rows_[s] = sensor_rows[s];
  }
}

bool LeaveOneOutDistances::Efficient(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                     const Eigen::Ref<const Eigen::VectorXd>& r, std::span<double> d_loo,
                                     double* d_full) {
  SNAKE_DEMAND(s.rows() == dim_ && s.cols() == dim_ && r.size() == dim_ &&
               d_loo.size() == static_cast<size_t>(sensors_));
  llt_.compute(s);
  if (llt_.info() != Eigen::Success) return false;
  inverse_.setIdentity();
  llt_.solveInPlace(inverse_);
  u_.noalias() = inverse_ * r;
  const double d = r.dot(u_);
  if (d_full != nullptr) *d_full = d;
  for (int k = 0; k < sensors_; ++k) {
    const int row = rows_[static_cast<size_t>(k)];
    const Eigen::Matrix3d c = inverse_.block<3, 3>(row, row);
    const Eigen::Vector3d us = u_.segment<3>(row);
    d_loo[static_cast<size_t>(k)] = d - us.dot(c.llt().solve(us));
  }
  return true;
}

void LeaveOneOutDistances::Reduce(int sensor, const Eigen::Ref<const Eigen::MatrixXd>& full,
                                  const Eigen::Ref<const Eigen::VectorXd>& r) {
  // Y^-s M Y^-sT: the rows and columns of everything but the sensor's 3 (spec 4.10).
  const int row = rows_[static_cast<size_t>(sensor)];
  const int after = dim_ - row - 3;
  reduced_.topLeftCorner(row, row) = full.topLeftCorner(row, row);
  reduced_.topRightCorner(row, after) = full.topRightCorner(row, after);
  reduced_.bottomLeftCorner(after, row) = full.bottomLeftCorner(after, row);
  reduced_.bottomRightCorner(after, after) = full.bottomRightCorner(after, after);
  r_reduced_.head(row) = r.head(row);
  r_reduced_.tail(after) = r.tail(after);
}

bool LeaveOneOutDistances::BlockInverse(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                        const Eigen::Ref<const Eigen::VectorXd>& r, std::span<double> d_loo) {
  SNAKE_DEMAND(s.rows() == dim_ && r.size() == dim_ && d_loo.size() == static_cast<size_t>(sensors_));
  llt_.compute(s);
  if (llt_.info() != Eigen::Success) return false;
  inverse_.setIdentity();
  llt_.solveInPlace(inverse_);
  for (int k = 0; k < sensors_; ++k) {
    const int row = rows_[static_cast<size_t>(k)];
    const int after = dim_ - row - 3;
    Reduce(k, inverse_, r);  // A (the permuted S^-1 without the sensor's rows and columns)
    b_.topRows(row) = inverse_.block(0, row, row, 3);  // B
    b_.bottomRows(after) = inverse_.block(row + 3, row, after, 3);
    const Eigen::Matrix3d c_inv = inverse_.block<3, 3>(row, row).inverse();
    // [S^-s]^-1 = A - B C^-1 B^T (4.21)
    cb_.noalias() = c_inv * b_.transpose();
    reduced_.noalias() -= b_ * cb_;
    tmp_.noalias() = reduced_ * r_reduced_;
    d_loo[static_cast<size_t>(k)] = r_reduced_.dot(tmp_);
  }
  return true;
}

bool LeaveOneOutDistances::Naive(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                 const Eigen::Ref<const Eigen::VectorXd>& r, std::span<double> d_loo) {
  SNAKE_DEMAND(s.rows() == dim_ && r.size() == dim_ && d_loo.size() == static_cast<size_t>(sensors_));
  for (int k = 0; k < sensors_; ++k) {
    Reduce(k, s, r);
    llt_small_.compute(reduced_);
    if (llt_small_.info() != Eigen::Success) return false;
    tmp_ = r_reduced_;
    llt_small_.solveInPlace(tmp_);
    d_loo[static_cast<size_t>(k)] = r_reduced_.dot(tmp_);
  }
  return true;
}

}  // namespace snake::estimators
