#include "snake/vcan_sim/link_impairment.h"

#include <algorithm>
#include <vector>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

TEST(LinkImpairmentTest, CleanLinkDeliversOnceImmediately) {
  ImpairedLink link({}, 1);
  double t[2];
  ASSERT_EQ(link.Schedule(5.0, t), 1);
  EXPECT_EQ(t[0], 5.0);
}

TEST(LinkImpairmentTest, LossDuplicationDelayAndJitter) {
  LinkImpairment p;
  p.loss = 0.2;
  p.duplicate = 0.1;
  p.delay_s = 0.003;
  p.jitter_s = 0.002;
  ImpairedLink link(p, 7);
  int delivered = 0, packets = 0;
  double min_d = 1, max_d = 0;
  for (int i = 0; i < 20000; ++i) {
    double t[2];
    const int n = link.Schedule(1.0, t);
    packets += n > 0;
    delivered += n;
    for (int k = 0; k < n; ++k) {
      min_d = std::min(min_d, t[k] - 1.0);
      max_d = std::max(max_d, t[k] - 1.0);
    }
  }
  EXPECT_NEAR(packets / 20000.0, 0.8, 0.01);
  EXPECT_NEAR((delivered - packets) / static_cast<double>(packets), 0.1, 0.01);
  EXPECT_GE(min_d, 0.003);
  EXPECT_LT(max_d, 0.005);
  EXPECT_EQ(link.lost() + static_cast<uint64_t>(packets), 20000u);
}

// Reordering: a held-back packet arrives after packets sent later.
TEST(LinkImpairmentTest, ReorderingOvertakes) {
  LinkImpairment p;
  p.reorder = 0.3;
  p.reorder_hold_s = 0.005;
  ImpairedLink link(p, 9);
  std::vector<std::pair<double, int>> arrivals;
  for (int i = 0; i < 1000; ++i) {
    double t[2];
    const int n = link.Schedule(i * 1e-3, t);
    for (int k = 0; k < n; ++k) arrivals.emplace_back(t[k], i);
  }
  std::sort(arrivals.begin(), arrivals.end());
  int inversions = 0;
  for (size_t i = 1; i < arrivals.size(); ++i) inversions += arrivals[i].second < arrivals[i - 1].second;
  EXPECT_GT(inversions, 100);
  EXPECT_NEAR(static_cast<double>(link.reordered()) / 1000.0, 0.3, 0.05);
}

TEST(LinkImpairmentTest, SeedsReplay) {
  LinkImpairment p;
  p.loss = 0.5;
  ImpairedLink a(p, 3), b(p, 3);
  for (int i = 0; i < 100; ++i) {
    double ta[2], tb[2];
    EXPECT_EQ(a.Schedule(0, ta), b.Schedule(0, tb));
  }
}

}  // namespace
}  // namespace snake::vcan_sim
