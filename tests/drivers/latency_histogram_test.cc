#include "snake/drivers/latency_histogram.h"

#include <gtest/gtest.h>

#include "snake/testing/limit_malloc.h"

namespace snake::drivers {
namespace {

TEST(LatencyHistogramTest, QuantilesOfAUniformSetAreWithinTheBinWidth) {
  LatencyHistogram h;
  for (int us = 1; us <= 1000; ++us) h.Record(int64_t{us} * 1000);
  EXPECT_EQ(h.count(), 1000u);
  // Exact p50 is 500 us and p99 990 us; a bin is 2 % wide and the upper edge is reported.
  EXPECT_NEAR(static_cast<double>(h.QuantileNs(0.5)), 500e3, 0.021 * 500e3);
  EXPECT_GE(h.QuantileNs(0.5), 500000);
  EXPECT_NEAR(static_cast<double>(h.QuantileNs(0.99)), 990e3, 0.021 * 990e3);
  EXPECT_EQ(h.max_ns(), 1000000);
  EXPECT_EQ(h.min_ns(), 1000);
  EXPECT_EQ(h.QuantileNs(1.0), 1000000);
  EXPECT_DOUBLE_EQ(h.mean_ns(), 500.5e3);
}

TEST(LatencyHistogramTest, EmptyExtremeAndNegativeSamples) {
  LatencyHistogram h;
  EXPECT_EQ(h.QuantileNs(0.5), 0);
  EXPECT_EQ(h.min_ns(), 0);
  h.Record(-5);  // clock step: counted as zero, never as a huge unsigned value
  h.Record(int64_t{3600} * 1000000000);  // beyond the last bin (about 11 s)
  EXPECT_EQ(h.count(), 2u);
  EXPECT_LE(h.QuantileNs(0.25), 1000);  // bin 0 is everything below 1 us
  EXPECT_EQ(h.QuantileNs(1.0), h.max_ns());
  h.Reset();
  EXPECT_EQ(h.count(), 0u);
}

TEST(LatencyHistogramTest, RecordDoesNotAllocate) {
  LatencyHistogram h;
  snake::testing::LimitMalloc guard;
  for (int i = 0; i < 10000; ++i) h.Record(i * 997);
  EXPECT_EQ(guard.allocations(), 0);
}

}  // namespace
}  // namespace snake::drivers
