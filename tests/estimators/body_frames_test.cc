#include "snake/estimators/body_frames.h"

#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "reference_chain.h"
#include "snake/estimators/kinematics.h"
#include "snake/testing/limit_malloc.h"

namespace snake::estimators {
namespace {

using testing::ReferenceChain;

BodyFrameOptions Options(BodyFrameKind kind) {
  BodyFrameOptions o;
  o.kind = kind;
  o.chassis = testing::ReferenceOptions();
  return o;
}

constexpr BodyFrameKind kAll[] = {BodyFrameKind::kHeadFixed, BodyFrameKind::kHeadOrientationCom,
                                  BodyFrameKind::kVirtualChassis, BodyFrameKind::kShapeMatching};

TEST(BodyFrameTest, NamesRoundTrip) {
  for (BodyFrameKind k : kAll) EXPECT_EQ(BodyFrameKindFromName(BodyFrameKindName(k)), k);
  EXPECT_FALSE(BodyFrameKindFromName("vc").has_value());
}

// Table 4.6's four frames: the head's pose; the head's orientation at the COM; the two chassis.
TEST(BodyFrameTest, TheFourFramesOfTable46) {
  BodyFrame head(Options(BodyFrameKind::kHeadFixed)), head_com(Options(BodyFrameKind::kHeadOrientationCom)),
      vc(Options(BodyFrameKind::kVirtualChassis)), wahba(Options(BodyFrameKind::kShapeMatching));
  VirtualChassis vc_ref(testing::ReferenceOptions());
  ShapeMatchingChassis wahba_ref(testing::ReferenceOptions());
  for (int k = 0; k < 20; ++k) {
    auto bodies = ReferenceChain(testing::Sidewinding(), 0.05 * k);
    // Move the whole chain so the head is not at the base origin.
    for (auto& b : bodies) b = Eigen::Translation3d(0.3, -0.2, 0.1) * Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitX()) * b;
    Eigen::Vector3d com = Eigen::Vector3d::Zero();
    for (const auto& b : bodies) com += b.translation() / static_cast<double>(bodies.size());
    BodyFrameEstimate e, expected;
    ASSERT_EQ(head.Compute(bodies, &e), ChainStatus::kOk);
    EXPECT_TRUE(e.body_in_base.isApprox(bodies[0], 1e-12));
    ASSERT_EQ(head_com.Compute(bodies, &e), ChainStatus::kOk);
    EXPECT_TRUE(e.body_in_base.linear().isApprox(bodies[0].linear(), 1e-12));
    EXPECT_LT((e.body_in_base.translation() - com).norm(), 1e-12);
    ASSERT_EQ(vc.Compute(bodies, &e), ChainStatus::kOk);
    ASSERT_EQ(vc_ref.Compute(bodies, &expected), ChainStatus::kOk);
    EXPECT_TRUE(e.body_in_base.isApprox(expected.body_in_base, 1e-12));
    EXPECT_TRUE(e.singular_values_m.isApprox(expected.singular_values_m, 1e-12));
    ASSERT_EQ(wahba.Compute(bodies, &e), ChainStatus::kOk);
    ASSERT_EQ(wahba_ref.Compute(bodies, &expected), ChainStatus::kOk);
    EXPECT_TRUE(e.body_in_base.isApprox(expected.body_in_base, 1e-12));
    EXPECT_LT((e.body_in_base.translation() - com).norm(), 1e-12);
  }
}

// Reset() forgets the previous frame: after it a chassis uses the initial sign rules again.
TEST(BodyFrameTest, ResetRestartsTheChassis) {
  BodyFrame vc(Options(BodyFrameKind::kVirtualChassis));
  const auto bodies = ReferenceChain(testing::Sidewinding(), 0.0);
  BodyFrameEstimate first, second, after_reset;
  ASSERT_EQ(vc.Compute(bodies, &first), ChainStatus::kOk);
  EXPECT_NE(first.flags & kInitialSigns, 0);
  ASSERT_EQ(vc.Compute(bodies, &second), ChainStatus::kOk);
  EXPECT_EQ(second.flags & kInitialSigns, 0);
  vc.Reset();
  ASSERT_EQ(vc.Compute(bodies, &after_reset), ChainStatus::kOk);
  EXPECT_NE(after_reset.flags & kInitialSigns, 0);
  EXPECT_TRUE(after_reset.body_in_base.isApprox(first.body_in_base, 1e-12));
}

TEST(BodyFrameTest, ComputeDoesNotAllocate) {
  const auto bodies = ReferenceChain(testing::Helix(), 0.2);
  std::vector<BodyFrame> frames;
  for (BodyFrameKind k : kAll) frames.emplace_back(Options(k));
  BodyFrameEstimate e;
  int failures = 0;
  long allocations = -1;
  {
    snake::testing::LimitMalloc guard;
    for (int step = 0; step < 3; ++step) {
      for (auto& f : frames) failures += f.Compute(bodies, &e) != ChainStatus::kOk;
    }
    allocations = guard.allocations();
  }
  EXPECT_EQ(failures, 0);
  EXPECT_EQ(allocations, 0);
}

TEST(BodyFrameTest, BadInput) {
  BodyFrameOptions o = Options(BodyFrameKind::kHeadFixed);
  o.chassis.module_count = 1;
  EXPECT_THROW(BodyFrame{o}, std::invalid_argument);
  auto bodies = ReferenceChain(testing::Helix(), 0.2);
  bodies[3](0, 0) = std::numeric_limits<double>::quiet_NaN();
  for (BodyFrameKind k : kAll) {
    BodyFrame f(Options(k));
    BodyFrameEstimate e;
    EXPECT_EQ(f.Compute(bodies, &e), ChainStatus::kNonFinite) << BodyFrameKindName(k);
    EXPECT_EQ(f.Compute(std::span(bodies).first(5), &e), ChainStatus::kWrongSize) << BodyFrameKindName(k);
  }
}

}  // namespace
}  // namespace snake::estimators
