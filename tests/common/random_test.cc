#include "snake/common/random.h"

#include <cmath>

#include <gtest/gtest.h>

namespace snake {
namespace {

TEST(RngTest, SameSeedSameSequence) {
  Rng a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const uint64_t x = a.Next();
    EXPECT_EQ(x, b.Next());
    EXPECT_NE(x, c.Next());
  }
}

// Moments of 200000 draws, with tolerances of about 5 standard errors.
TEST(RngTest, UniformAndNormalMoments) {
  Rng r(7);
  constexpr int n = 200000;
  double su = 0, su2 = 0, sn = 0, sn2 = 0, sn4 = 0;
  for (int i = 0; i < n; ++i) {
    const double u = r.Uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    su += u;
    su2 += u * u;
    const double g = r.Normal();
    sn += g;
    sn2 += g * g;
    sn4 += g * g * g * g;
  }
  EXPECT_NEAR(su / n, 0.5, 5 * std::sqrt(1.0 / 12 / n));
  EXPECT_NEAR(su2 / n - (su / n) * (su / n), 1.0 / 12, 0.002);
  EXPECT_NEAR(sn / n, 0.0, 5 / std::sqrt(n));
  EXPECT_NEAR(sn2 / n, 1.0, 5 * std::sqrt(2.0 / n));
  EXPECT_NEAR(sn4 / n, 3.0, 5 * std::sqrt(96.0 / n));  // kurtosis of a normal
}

TEST(RngTest, BelowAndBernoulli) {
  Rng r(9);
  int hits = 0;
  int counts[5] = {};
  for (int i = 0; i < 100000; ++i) {
    hits += r.Bernoulli(0.2);
    ++counts[r.Below(5)];
  }
  EXPECT_NEAR(hits / 100000.0, 0.2, 0.007);
  for (int c : counts) EXPECT_NEAR(c / 100000.0, 0.2, 0.007);
}

}  // namespace
}  // namespace snake
