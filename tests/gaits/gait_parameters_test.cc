// Gait parameters: every range of every gait rejects values just outside it with a message that
// names the struct, the parameter, the value and the range; boundaries and defaults are valid;
// by-name access; the thesis values among the defaults.
#include "snake/gaits/gait_parameters.h"

#include <cmath>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

namespace snake::gaits {
namespace {

std::string ValidationMessage(const GaitParameters& p) {
  try {
    Validate(p);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return {};
}

std::string StructName(GaitKind kind) {
  switch (kind) {
    case GaitKind::kSerpenoid: return "SerpenoidParameters";
    case GaitKind::kSlithering: return "SlitheringParameters";
    case GaitKind::kSidewinding: return "SidewindingParameters";
    case GaitKind::kRolling: return "RollingParameters";
    case GaitKind::kTurnInPlace: return "TurnInPlaceParameters";
    case GaitKind::kRollingHelix: return "RollingHelixParameters";
    case GaitKind::kPoleClimbing: return "PoleClimbingParameters";
    case GaitKind::kPipeCrawl: return "PipeCrawlParameters";
    case GaitKind::kPipeCrawlBend: return "PipeCrawlBendParameters";
  }
  return {};
}

TEST(GaitParametersTest, KindsAndNames) {
  std::set<std::string> names;
  for (int k = 0; k < kGaitKindCount; ++k) {
    const auto kind = static_cast<GaitKind>(k);
    EXPECT_EQ(KindOf(DefaultParameters(kind)), kind);
    names.insert(std::string(ToString(kind)));
    EXPECT_FALSE(Ranges(kind).empty());
  }
  EXPECT_EQ(names.size(), static_cast<std::size_t>(kGaitKindCount));
  EXPECT_THROW(DefaultParameters(static_cast<GaitKind>(kGaitKindCount)), std::invalid_argument);
}

TEST(GaitParametersTest, DefaultsAndBoundariesAreValid) {
  for (int k = 0; k < kGaitKindCount; ++k) {
    const auto kind = static_cast<GaitKind>(k);
    EXPECT_NO_THROW(Validate(DefaultParameters(kind))) << ToString(kind);
    for (const auto& range : Ranges(kind)) {
      for (double v : {range.min, range.max}) {
        auto p = DefaultParameters(kind);
        ASSERT_TRUE(SetParameter(p, range.name, v)) << range.name;
        EXPECT_NO_THROW(Validate(p)) << ToString(kind) << "::" << range.name << " = " << v;
      }
    }
  }
}

// Each parameter just outside each end of its range, and NaN / inf: the message names the
// struct, the parameter and its value, and gives the range.
TEST(GaitParametersTest, EveryOutOfRangeValueIsRejectedByName) {
  int checked = 0;
  for (int k = 0; k < kGaitKindCount; ++k) {
    const auto kind = static_cast<GaitKind>(k);
    for (const auto& range : Ranges(kind)) {
      const double eps_max = 1e-6 * std::max(1.0, std::abs(range.max));
      const double eps_min = 1e-6 * std::max(1.0, std::abs(range.min));
      for (double v : {range.max + eps_max, range.min - eps_min}) {
        auto p = DefaultParameters(kind);
        ASSERT_TRUE(SetParameter(p, range.name, v));
        const std::string msg = ValidationMessage(p);
        const std::string prefix = StructName(kind) + "::" + std::string(range.name) + " = ";
        EXPECT_NE(msg.find(prefix), std::string::npos) << msg;
        EXPECT_NE(msg.find("outside the valid range ["), std::string::npos) << msg;
        EXPECT_NE(msg.find(std::string(range.unit)), std::string::npos) << msg;
        ++checked;
      }
      for (double v : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
        auto p = DefaultParameters(kind);
        ASSERT_TRUE(SetParameter(p, range.name, v));
        const std::string msg = ValidationMessage(p);
        EXPECT_NE(msg.find(StructName(kind) + "::" + std::string(range.name)), std::string::npos) << msg;
        EXPECT_NE(msg.find("not finite"), std::string::npos) << msg;
      }
    }
  }
  EXPECT_EQ(checked, 2 * (9 + 4 + 4 + 2 + 5 + 3 + 3 + 3 + 7));
}

TEST(GaitParametersTest, MessageGivesValueAndRange) {
  SlitheringParameters p;
  p.amplitude_rad = 2.0;
  EXPECT_EQ(ValidationMessage(p),
            "SlitheringParameters::amplitude_rad = 2 is outside the valid range [0, 1.57079633] rad");
  PipeCrawlBendParameters b;
  b.bend_width_SL = 0.0;
  EXPECT_EQ(ValidationMessage(b), "PipeCrawlBendParameters::bend_width_SL = 0 is outside the valid range [0.02, 1] SL");
}

TEST(GaitParametersTest, ByNameAccess) {
  GaitParameters p = PipeCrawlBendParameters{};
  EXPECT_TRUE(SetParameter(p, "bend_location_SL", 0.7));
  EXPECT_EQ(GetParameter(p, "bend_location_SL"), 0.7);
  EXPECT_EQ(std::get<PipeCrawlBendParameters>(p).bend_location_SL, 0.7);
  EXPECT_EQ(GetParameter(p, "bending_mode_on"), 0.0);
  EXPECT_TRUE(SetParameter(p, "bending_mode_on", 1.0));
  EXPECT_TRUE(std::get<PipeCrawlBendParameters>(p).bending_mode_on);
  EXPECT_FALSE(SetParameter(p, "amplitude_rad", 1.0));  // pipe amplitudes are rad/SL
  EXPECT_FALSE(GetParameter(p, "nope").has_value());
  GaitParameters s = SlitheringParameters{};
  EXPECT_FALSE(SetParameter(s, "bending_mode_on", 1.0));
}

// Among the defaults, the thesis's values (spec section 8); the rest are documented as not thesis.
TEST(GaitParametersTest, ThesisDefaults) {
  EXPECT_EQ(PoleClimbingParameters{}.spatial_frequency_cycles_per_module, 0.015);  // 3.1.1
  EXPECT_EQ(PipeCrawlBendParameters{}.spatial_frequency_cycles_per_SL, 1.75);       // Table 5.1
  EXPECT_EQ(PipeCrawlBendParameters{}.bend_width_SL, 0.1);                          // Table 5.1
  EXPECT_FALSE(PipeCrawlBendParameters{}.bending_mode_on);  // no bend before a junction (2.7)
  EXPECT_EQ(PipeCrawlParameters{}.spatial_frequency_cycles_per_SL, 1.75);
}

// Spec P4: the bend location is not clamped to the body.
TEST(GaitParametersTest, BendLocationOutsideTheBodyIsValid) {
  PipeCrawlBendParameters p;
  p.bending_mode_on = true;
  for (double mu : {-0.3, 1.4, -0.5, 1.5}) {
    p.bend_location_SL = mu;
    EXPECT_NO_THROW(Validate(p)) << mu;
  }
}

}  // namespace
}  // namespace snake::gaits
