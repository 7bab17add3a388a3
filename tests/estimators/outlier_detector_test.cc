#include "snake/estimators/outlier_detector.h"

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "snake/testing/limit_malloc.h"

// Spec 7.5 OD-1, OD-2 and OD-4 (OD-3, the sign-flipped IMUs, is in pose_filter_test.cc).
namespace snake::estimators {
namespace {

Eigen::MatrixXd RandomSpd(int n, std::mt19937* rng) {
  std::normal_distribution<double> g(0, 1);
  Eigen::MatrixXd a(n, n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) a(i, j) = g(*rng);
  }
  return a * a.transpose() / n + 0.1 * Eigen::MatrixXd::Identity(n, n);
}

// The pose filter's layout for m = 16: 16 encoders, then 16 accelerometers and 16 gyros.
std::vector<int> ImuRows(int m) {
  std::vector<int> rows;
  for (int s = 0; s < 2 * m; ++s) rows.push_back(m + 3 * s);
  return rows;
}

TEST(OutlierDetectorTest, Od1FastDistancesEqualBruteForce) {
  std::mt19937 rng(1);
  std::normal_distribution<double> g(0, 1);
  const int m = 16, dim = 7 * m;
  const std::vector<int> rows = ImuRows(m);
  LeaveOneOutDistances dut(dim, rows);
  for (int trial = 0; trial < 3; ++trial) {
    const Eigen::MatrixXd s = RandomSpd(dim, &rng);
    Eigen::VectorXd r(dim);
    for (int i = 0; i < dim; ++i) r(i) = g(rng);
    std::vector<double> fast(rows.size()), block(rows.size()), naive(rows.size());
    double d = 0;
    ASSERT_TRUE(dut.Efficient(s, r, fast, &d));
    ASSERT_TRUE(dut.BlockInverse(s, r, block));
    ASSERT_TRUE(dut.Naive(s, r, naive));
    EXPECT_NEAR(d, r.dot(s.llt().solve(r)), 1e-10 * d);
    for (size_t k = 0; k < rows.size(); ++k) {
      EXPECT_NEAR(fast[k], naive[k], 1e-10 * std::abs(naive[k])) << k;
      EXPECT_NEAR(block[k], naive[k], 1e-10 * std::abs(naive[k])) << k;
      EXPECT_LE(fast[k], d * (1 + 1e-12));  // d^-s <= d always
    }
  }
  // Not positive definite: reported, not thrown.
  std::vector<double> out(rows.size());
  EXPECT_FALSE(dut.Efficient(-Eigen::MatrixXd::Identity(dim, dim), Eigen::VectorXd::Ones(dim), out));
}

struct Rates {
  double detection = 0;        // flagged corrupted / corrupted
  double false_positive = 0;   // flagged clean / clean
};

// OD-2's Monte Carlo: S = I, r ~ N(0, I), `sensors` 3-axis sensors in one group, the first `k`
// corrupted by +10 on each axis. With S = I, d^-s = d - |r_s|^2 exactly (checked against the
// general code in the first runs).
Rates MonteCarlo(const OutlierOptions& options, int sensors, int corrupted, int runs, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, 1);
  const OutlierClassifier dut(options);
  const int dim = 3 * sensors;
  std::vector<int> rows;
  for (int s = 0; s < sensors; ++s) rows.push_back(3 * s);
  LeaveOneOutDistances general(dim, rows);
  const Eigen::MatrixXd identity = Eigen::MatrixXd::Identity(dim, dim);
  std::vector<double> d_loo(static_cast<size_t>(sensors)), check(static_cast<size_t>(sensors));
  std::vector<uint8_t> group(static_cast<size_t>(sensors), 0), valid(static_cast<size_t>(sensors), 1),
      flags(static_cast<size_t>(sensors));
  long hits = 0, false_pos = 0;
  Eigen::VectorXd r(dim);
  for (int run = 0; run < runs; ++run) {
    for (int i = 0; i < dim; ++i) r(i) = g(rng) + (i < 3 * corrupted ? 10.0 : 0.0);
    const double d = r.squaredNorm();
    for (int s = 0; s < sensors; ++s) d_loo[static_cast<size_t>(s)] = d - r.segment<3>(3 * s).squaredNorm();
    if (run < 3) {
      EXPECT_TRUE(general.Efficient(identity, r, check));
      for (int s = 0; s < sensors; ++s) {
        EXPECT_NEAR(check[static_cast<size_t>(s)], d_loo[static_cast<size_t>(s)], 1e-9 * d);
      }
    }
    dut.Classify(d_loo, group, valid, flags);
    for (int s = 0; s < sensors; ++s) {
      if (flags[static_cast<size_t>(s)] == 0) continue;
      if (s < corrupted) {
        ++hits;
      } else {
        ++false_pos;
      }
    }
  }
  Rates out;
  if (corrupted > 0) out.detection = static_cast<double>(hits) / (static_cast<double>(runs) * corrupted);
  out.false_positive = static_cast<double>(false_pos) / (static_cast<double>(runs) * (sensors - corrupted));
  return out;
}

// Spec tolerance: +-0.02 absolute, or +-20 % relative when that is smaller.
double Tolerance(double expected) { return std::min(0.02, 0.2 * expected); }

OutlierOptions SingleGroup(double xi) {
  OutlierOptions o;
  o.grouping = OutlierGrouping::kSingleGroup;
  o.threshold = xi;
  return o;
}

TEST(OutlierDetectorTest, Od2DetectionAgainstTheNumberCorrupted) {
  const OutlierOptions o = SingleGroup(10);
  struct Row {
    int k;
    double detection, false_positive;
  };
  // Spec 7.5 OD-2 (1000 runs there; 4000 here for a tighter estimate).
  for (const Row& row : {Row{0, -1, 0.128}, Row{1, 1.00, 0.098}, Row{2, 1.00, 0.066}, Row{4, 1.00, 0.0},
                         Row{6, 0.035, 0.0}}) {
    const Rates r = MonteCarlo(o, 16, row.k, 4000, 100 + static_cast<uint32_t>(row.k));
    if (row.detection >= 0) {
      EXPECT_NEAR(r.detection, row.detection, 0.02) << "k = " << row.k;
    }
    // "~0.000" and "0" rows: at most 0.002.
    const double tol = row.false_positive > 0 ? Tolerance(row.false_positive) : 0.002;
    EXPECT_NEAR(r.false_positive, row.false_positive, tol) << "k = " << row.k;
  }
}

TEST(OutlierDetectorTest, Od2CleanFalseFlagRates) {
  struct Row {
    double xi, group16, group32;
  };
  // The spec's group-of-32 column keeps the thesis's 4 discarded (with round(32/4) = 8 the rates
  // are those of the group of 16: 0.139 / 0.060 / 0.023 measured).
  for (const Row& row : {Row{10, 0.13, 0.066}, Row{25, 0.055, 0.020}, Row{50, 0.022, 0.0056}}) {
    const Rates a = MonteCarlo(SingleGroup(row.xi), 16, 0, 8000, 7);
    OutlierOptions o32 = SingleGroup(row.xi);
    o32.discard = 4;
    const Rates b = MonteCarlo(o32, 32, 0, 8000, 8);
    EXPECT_NEAR(a.false_positive, row.group16, Tolerance(row.group16)) << "xi = " << row.xi;
    EXPECT_NEAR(b.false_positive, row.group32, Tolerance(row.group32)) << "xi = " << row.xi;
  }
  // The sqrt(w) reading (A9 option), group of 16: sqrt(w) > 3 / 5 / 10.
  for (const auto& [xi, expected] : {std::pair{3.0, 0.138}, std::pair{5.0, 0.056}, std::pair{10.0, 0.0066}}) {
    OutlierOptions o = SingleGroup(xi);
    o.threshold_on = OutlierThresholdOn::kSqrtW;
    const Rates a = MonteCarlo(o, 16, 0, 8000, 9);
    EXPECT_NEAR(a.false_positive, expected, Tolerance(expected)) << "sqrt(w) > " << xi;
  }
}

TEST(OutlierDetectorTest, Od4MissingSensorsAreNeitherFlaggedNorCounted) {
  const OutlierClassifier dut(SingleGroup(10));
  std::mt19937 rng(4);
  std::normal_distribution<double> g(0, 1);
  std::vector<double> d(17);
  for (double& v : d) v = 45 + 3 * g(rng);
  d[16] = 1e6;  // a missing sensor's distance (inflated R): must not move mu or sigma
  d[3] = 5;     // a real outlier (d^-s far below the others)
  std::vector<uint8_t> group(17, 0), valid(17, 1), flags(17), flags_ref(16);
  valid[16] = 0;
  std::vector<double> w(17, -1.0), w_ref(16, -1.0);
  dut.Classify(d, group, valid, flags, w);
  const std::vector<double> d16(d.begin(), d.begin() + 16);
  dut.Classify(d16, std::vector<uint8_t>(16, 0), std::vector<uint8_t>(16, 1), flags_ref, w_ref);
  EXPECT_EQ(flags[16], 0);
  EXPECT_EQ(w[16], -1.0);  // not scored
  EXPECT_EQ(flags[3], 1);
  for (size_t s = 0; s < 16; ++s) {
    EXPECT_EQ(flags[s], flags_ref[s]);
    EXPECT_DOUBLE_EQ(w[s], w_ref[s]);
  }
}

TEST(OutlierDetectorTest, PerTypeGroupsOneSidedAndSmallGroups) {
  OutlierOptions o;  // per sensor type (A8), xi = 50
  EXPECT_EQ(o.threshold, 50);
  const OutlierClassifier dut(o);
  std::vector<double> d(32, 100.0);
  for (size_t s = 0; s < 32; ++s) d[s] += static_cast<double>(s % 5);
  d[2] = 10;    // accelerometer outlier (low d^-s)
  d[20] = 400;  // a gyro with a *larger* d^-s
  std::vector<uint8_t> group(32, 0), valid(32, 1), flags(32);
  for (size_t s = 16; s < 32; ++s) group[s] = 1;
  EXPECT_EQ(dut.Classify(d, group, valid, flags), 1);
  EXPECT_EQ(flags[2], 1);
  // A high d^-s stays among the 12 presumed inliers, so its w is at most (12 - 1)^2 / 12 ~ 10:
  // only a threshold below that can flag it, and then only two-sided (A10).
  o.threshold = 5;
  EXPECT_EQ(OutlierClassifier(o).Classify(d, group, valid, flags), 2);
  EXPECT_EQ(flags[20], 1);
  o.one_sided = true;
  EXPECT_EQ(OutlierClassifier(o).Classify(d, group, valid, flags), 1);
  EXPECT_EQ(flags[2], 1);
  o = {};
  // Fewer valid sensors than discard + 2: nothing flagged.
  std::vector<uint8_t> few(32, 0);
  few[2] = few[5] = 1;
  EXPECT_EQ(dut.Classify(d, group, few, flags), 0);
}

TEST(OutlierDetectorTest, DoesNotAllocateAndRejectsBadOptions) {
  std::mt19937 rng(6);
  const int dim = 112;
  const std::vector<int> rows = ImuRows(16);
  LeaveOneOutDistances dist(dim, rows);
  const Eigen::MatrixXd s = RandomSpd(dim, &rng);
  const Eigen::VectorXd r = Eigen::VectorXd::Ones(dim);
  std::vector<double> out(rows.size()), w(rows.size());
  std::vector<uint8_t> group(rows.size(), 0), valid(rows.size(), 1), flags(rows.size());
  const OutlierClassifier dut;
  {
    snake::testing::LimitMalloc guard;
    EXPECT_TRUE(dist.Efficient(s, r, out));
    EXPECT_TRUE(dist.Naive(s, r, out));
    EXPECT_TRUE(dist.BlockInverse(s, r, out));
    dut.Classify(out, group, valid, flags, w);
    EXPECT_EQ(guard.allocations(), 0);
  }
  OutlierOptions o;
  o.threshold = 0;
  EXPECT_THROW(OutlierClassifier{o}, std::invalid_argument);
  o = {};
  o.discard = -2;
  EXPECT_THROW(OutlierClassifier{o}, std::invalid_argument);
}

}  // namespace
}  // namespace snake::estimators
