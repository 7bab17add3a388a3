#include "snake/drivers/latency_histogram.h"

#include <algorithm>
#include <cmath>

namespace snake::drivers {
namespace {

constexpr double kRatio = 1.02;
const double kLogRatio = std::log(kRatio);

// Bin 0 holds everything below 1 us; bin k >= 1 holds [1us * r^(k-1), 1us * r^k).
int BinOf(int64_t ns) {
  if (ns < 1000) return 0;
  const int k = 1 + static_cast<int>(std::log(static_cast<double>(ns) / 1000.0) / kLogRatio);
  return std::min(k, LatencyHistogram::kBins - 1);
}

int64_t UpperEdgeNs(int bin) { return static_cast<int64_t>(1000.0 * std::pow(kRatio, bin)); }

}  // namespace

void LatencyHistogram::Record(int64_t ns) {
  if (ns < 0) ns = 0;
  ++bins_[static_cast<size_t>(BinOf(ns))];
  ++count_;
  max_ns_ = std::max(max_ns_, ns);
  min_ns_ = std::min(min_ns_, ns);
  sum_ns_ += ns;
}

int64_t LatencyHistogram::QuantileNs(double q) const {
  if (count_ == 0) return 0;
  const auto target = static_cast<uint64_t>(std::ceil(std::clamp(q, 0.0, 1.0) * static_cast<double>(count_)));
  uint64_t seen = 0;
  for (int b = 0; b < kBins; ++b) {
    seen += bins_[static_cast<size_t>(b)];
    if (seen >= std::max<uint64_t>(target, 1)) {
      return b == kBins - 1 ? max_ns_ : std::min(UpperEdgeNs(b), max_ns_);  // the last bin is open-ended
    }
  }
  return max_ns_;
}

}  // namespace snake::drivers
