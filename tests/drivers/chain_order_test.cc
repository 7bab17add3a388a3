#include "snake/drivers/chain_order.h"

#include <algorithm>
#include <random>

#include <gtest/gtest.h>

namespace snake::drivers {
namespace {

// A chain wired head to tail: module i's distal port to module i+1's proximal port.
std::vector<ModuleReport> Wired(const std::vector<uint32_t>& serials) {
  std::vector<ModuleReport> r(serials.size());
  for (size_t i = 0; i < serials.size(); ++i) {
    r[i].serial = serials[i];
    r[i].type = i == 0 ? 1 : (i + 1 == serials.size() ? 3 : 2);
    r[i].address = "m" + std::to_string(i);
    if (i > 0) r[i].proximal = NeighborReport{serials[i - 1], PortName::kDistal, false};
    if (i + 1 < serials.size()) r[i].distal = NeighborReport{serials[i + 1], PortName::kProximal, false};
  }
  return r;
}

std::vector<uint32_t> RandomSerials(int n, std::mt19937& rng) {
  std::vector<uint32_t> s;
  while (static_cast<int>(s.size()) < n) {
    const uint32_t v = static_cast<uint32_t>(rng());
    if (std::find(s.begin(), s.end(), v) == s.end()) s.push_back(v);
  }
  return s;
}

// T27: any wiring permutation, reported in any order, gives back the wiring order.
TEST(ChainOrderTest, RecoversTheWiringOrderT27) {
  std::mt19937 rng(27);
  for (int n : {1, 2, 16, 64}) {
    for (int trial = 0; trial < 5; ++trial) {
      const std::vector<uint32_t> wiring = RandomSerials(n, rng);
      std::vector<ModuleReport> reports = Wired(wiring);
      std::shuffle(reports.begin(), reports.end(), rng);  // discovery order is arbitrary
      const ChainOrder o = OrderChain(reports, n);
      ASSERT_TRUE(o.complete()) << o.Summary();
      EXPECT_EQ(o.order, wiring);
      EXPECT_TRUE(o.issues.empty()) << o.Summary();
    }
  }
}

// T28: a cut between modules 6 and 7 of 16 gives two segments [1..6] and [7..16].
TEST(ChainOrderTest, BrokenChainIsReportedAsSegmentsT28) {
  std::mt19937 rng(28);
  const auto s = RandomSerials(16, rng);
  auto r = Wired(s);
  r[5].distal.reset();
  r[6].proximal.reset();
  const ChainOrder o = OrderChain(r, 16);
  EXPECT_FALSE(o.complete());
  ASSERT_EQ(o.segments.size(), 2u);
  EXPECT_EQ(o.segments[0].size() + o.segments[1].size(), 16u);
  const auto& first = o.segments[0].front() == s[0] ? o.segments[0] : o.segments[1];
  const auto& second = o.segments[0].front() == s[0] ? o.segments[1] : o.segments[0];
  EXPECT_EQ(first, std::vector<uint32_t>(s.begin(), s.begin() + 6));
  EXPECT_EQ(second, std::vector<uint32_t>(s.begin() + 6, s.end()));
  EXPECT_TRUE(o.has(IssueKind::kBrokenChain));
  EXPECT_NE(o.Summary().find("2 segments"), std::string::npos) << o.Summary();
}

// T29: a reversed link is invalid; a one-sided report is a warning and is used.
TEST(ChainOrderTest, ReversedAndOneSidedLinksT29) {
  const std::vector<uint32_t> s = {10, 20, 30};
  auto r = Wired(s);
  r[1].proximal->remote_port = PortName::kProximal;  // arrives on 10's proximal: reversed
  const ChainOrder bad = OrderChain(r, 3);
  EXPECT_TRUE(bad.has(IssueKind::kReversedLink));
  EXPECT_FALSE(bad.complete());

  auto one = Wired(s);
  one[2].proximal.reset();  // 30 hears nothing on its proximal port; 20 still reports 30
  const ChainOrder o = OrderChain(one, 3);
  ASSERT_TRUE(o.complete()) << o.Summary();
  EXPECT_EQ(o.order, s);
  ASSERT_TRUE(o.has(IssueKind::kOneSided));
  EXPECT_FALSE(o.issues[0].error);
}

TEST(ChainOrderTest, MissingModuleIsNamed) {
  const std::vector<uint32_t> s = {1, 2, 3, 4, 5};
  auto r = Wired(s);
  r.erase(r.begin() + 2);  // module 3 did not answer; 2 and 4 still report it
  const ChainOrder o = OrderChain(r, 5);
  EXPECT_FALSE(o.complete());
  EXPECT_TRUE(o.has(IssueKind::kMissingModule));
  EXPECT_TRUE(o.has(IssueKind::kCountMismatch));
  EXPECT_NE(o.Summary().find("00000003"), std::string::npos) << o.Summary();
}

TEST(ChainOrderTest, DisagreeingReports) {
  const std::vector<uint32_t> s = {1, 2, 3};
  auto r = Wired(s);
  r[0].distal->serial = 3;  // 1 claims 3 on its distal port; 3 says 2 is on its proximal
  const ChainOrder o = OrderChain(r, 3);
  EXPECT_TRUE(o.has(IssueKind::kDisagreement));
  EXPECT_FALSE(o.complete());
}

TEST(ChainOrderTest, DuplicateSerials) {
  auto r = Wired({1, 2, 3});
  r[2].serial = 2;
  r[2].address = "127.0.0.99";
  const ChainOrder o = OrderChain(r, 3);
  EXPECT_TRUE(o.has(IssueKind::kDuplicateIdentity));
  EXPECT_NE(o.Summary().find("127.0.0.99"), std::string::npos);
  EXPECT_FALSE(o.complete());
}

TEST(ChainOrderTest, RingAndWrongEnds) {
  auto ring = Wired({1, 2, 3});
  ring[2].distal = NeighborReport{1, PortName::kProximal, false};
  ring[0].proximal = NeighborReport{3, PortName::kDistal, false};
  const ChainOrder o = OrderChain(ring, 3);
  EXPECT_TRUE(o.has(IssueKind::kCycle));
  EXPECT_FALSE(o.complete());

  auto wrong = Wired({1, 2, 3});
  wrong[1].type = 1;  // a second head in the middle
  EXPECT_TRUE(OrderChain(wrong, 3).has(IssueKind::kWrongEnd));
}

}  // namespace
}  // namespace snake::drivers
