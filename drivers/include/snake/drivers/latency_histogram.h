#pragma once

#include <array>
#include <cstdint>

// A fixed-size log-binned histogram of durations (1 us to about 10 s, bins 2 % wide), for
// per-module round-trip and period-error statistics: p50/p99/max without allocation or
// storing samples. Real-time safe.
namespace snake::drivers {

class LatencyHistogram {
 public:
  void Record(int64_t ns);
  void Reset() { *this = LatencyHistogram{}; }
  uint64_t count() const { return count_; }
  /// The q-quantile (0..1) in nanoseconds: the upper edge of its bin (within 2 %); 0 if empty.
  int64_t QuantileNs(double q) const;
  int64_t max_ns() const { return max_ns_; }
  int64_t min_ns() const { return count_ ? min_ns_ : 0; }
  double mean_ns() const { return count_ ? static_cast<double>(sum_ns_) / static_cast<double>(count_) : 0; }

  static constexpr int kBins = 820;

 private:
  std::array<uint32_t, kBins> bins_{};
  uint64_t count_ = 0;
  int64_t max_ns_ = 0;
  int64_t min_ns_ = INT64_MAX;
  int64_t sum_ns_ = 0;
};

}  // namespace snake::drivers
