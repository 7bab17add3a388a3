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

// Segment mode (one snake on several chains): a 16-module snake wired head to tail, its
// modules 0..6 on one chain and 7..15 on another. Each chain hears the other's end module on
// its boundary port, and that neighbour did not answer its discovery.
struct SplitSnake {
  std::vector<uint32_t> serials;
  std::vector<ModuleReport> front, rear;
};

SplitSnake Split(uint32_t seed, size_t at = 7) {
  std::mt19937 rng(seed);
  SplitSnake s;
  s.serials = RandomSerials(16, rng);
  const auto all = Wired(s.serials);
  s.front.assign(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(at));
  s.rear.assign(all.begin() + static_cast<std::ptrdiff_t>(at), all.end());
  std::shuffle(s.front.begin(), s.front.end(), rng);
  std::shuffle(s.rear.begin(), s.rear.end(), rng);
  return s;
}

TEST(ChainOrderTest, SegmentModeAcceptsNeighboursBeyondTheEndsOnly) {
  const SplitSnake s = Split(41);
  // Without segment mode, the boundary neighbour is a missing module: no order.
  const ChainOrder whole = OrderChain(s.front, 7);
  EXPECT_FALSE(whole.complete());
  EXPECT_TRUE(whole.has(IssueKind::kMissingModule));

  const ChainOrder front = OrderChain(s.front, 7, true);
  ASSERT_TRUE(front.complete()) << front.Summary();
  EXPECT_EQ(front.order, std::vector<uint32_t>(s.serials.begin(), s.serials.begin() + 7));
  EXPECT_FALSE(front.beyond_head.has_value());
  ASSERT_TRUE(front.beyond_tail.has_value());
  EXPECT_EQ(*front.beyond_tail, s.serials[7]);
  ASSERT_EQ(front.issues.size(), 1u);
  EXPECT_FALSE(front.issues[0].error);
  EXPECT_NE(front.issues[0].message.find("beyond this chain's tail end"), std::string::npos) << front.Summary();

  const ChainOrder rear = OrderChain(s.rear, 9, true);
  ASSERT_TRUE(rear.complete()) << rear.Summary();
  EXPECT_EQ(rear.order, std::vector<uint32_t>(s.serials.begin() + 7, s.serials.end()));
  ASSERT_TRUE(rear.beyond_head.has_value());
  EXPECT_EQ(*rear.beyond_head, s.serials[6]);
  EXPECT_FALSE(rear.beyond_tail.has_value());
}

TEST(ChainOrderTest, SegmentModeStillRefusesAMissingModuleInside) {
  SplitSnake s = Split(42);
  // Module 3 of the front chain does not answer: its neighbours report it from inside the
  // segment, which leaves two pieces and a missing module that is not beyond an end.
  std::erase_if(s.front, [&](const ModuleReport& m) { return m.serial == s.serials[3]; });
  const ChainOrder o = OrderChain(s.front, 6, true);
  EXPECT_FALSE(o.complete());
  EXPECT_TRUE(o.has(IssueKind::kMissingModule));
  const bool inside_error = std::any_of(o.issues.begin(), o.issues.end(), [](const OrderIssue& i) {
    return i.kind == IssueKind::kMissingModule && i.error;
  });
  EXPECT_TRUE(inside_error) << o.Summary();
}

SegmentEnds EndsOf(const std::string& name, const ChainOrder& o) {
  return SegmentEnds{name, o.order.front(), o.order.back(), o.beyond_head, o.beyond_tail};
}

TEST(ChainOrderTest, SegmentJoinsChecksTheBoundaries) {
  const SplitSnake s = Split(43);
  const ChainOrder front = OrderChain(s.front, 7, true);
  const ChainOrder rear = OrderChain(s.rear, 9, true);
  ASSERT_TRUE(front.complete() && rear.complete());
  EXPECT_EQ(SegmentJoins({EndsOf("front", front), EndsOf("rear", rear)}), "");

  // Configured the wrong way round: the head end is on the second chain.
  const std::string swapped = SegmentJoins({EndsOf("rear", rear), EndsOf("front", front)});
  EXPECT_NE(swapped.find("chain 'rear' is first"), std::string::npos) << swapped;
  EXPECT_NE(swapped.find("chain 'front' is last"), std::string::npos) << swapped;
  EXPECT_NE(swapped.find("not confirmed"), std::string::npos) << swapped;  // the snake's real ends meet there

  // One side silent on its boundary port: accepted on the other side's word.
  SegmentEnds r = EndsOf("rear", rear);
  r.beyond_head.reset();
  EXPECT_EQ(SegmentJoins({EndsOf("front", front), r}), "");
  // Both silent: the order is not confirmed.
  SegmentEnds f = EndsOf("front", front);
  f.beyond_tail.reset();
  const std::string silent = SegmentJoins({f, r});
  EXPECT_NE(silent.find("not confirmed"), std::string::npos) << silent;
  // A boundary that names a third module.
  f = EndsOf("front", front);
  f.beyond_tail = 0x12345678u;
  const std::string wrong = SegmentJoins({f, EndsOf("rear", rear)});
  EXPECT_NE(wrong.find("reports 12345678 after it"), std::string::npos) << wrong;
  // A whole snake on one chain joins trivially.
  EXPECT_EQ(SegmentJoins({EndsOf("all", OrderChain(Wired(s.serials), 16, true))}), "");
}

}  // namespace
}  // namespace snake::drivers
