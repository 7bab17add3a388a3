// The per-parameter command law (gait spec 4.1; test cases C1, C4, C5).
#include "snake/gaits/parameter_control.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

namespace snake::gaits {
namespace {

TEST(ParameterControlTest, CompliantIsTheEstimatePlusRhoExactly) {
  // C1 with the thesis's offsets: A (0.1 rad), gamma (0.05 cycles), Table 5.1's (1.5, 2.0, 0.05).
  for (double rho : {0.1, 0.05, 1.5, 2.0, -0.1, 0.0}) {
    const ParameterControl c{ParameterMode::kCompliant, rho, 0};
    for (double estimate : {-3.0, 0.0, 1.1, 4.2}) {
      // Previous command and external value are ignored.
      EXPECT_EQ(CommandParameter(c, 99.0, estimate, -7.0, 0.05), estimate + rho);
    }
  }
}

TEST(ParameterControlTest, ManualIntegratesItsRateAndIgnoresTheEstimate) {
  // C1: gamma_cmd grows by exactly omega dt per tick.
  const ParameterControl c{ParameterMode::kManual, 0.5, 0.2};
  double cmd = 1.0;
  for (int k = 0; k < 100; ++k) {
    const double next = CommandParameter(c, cmd, 1000.0 * k, -1.0, 0.05);
    EXPECT_NEAR(next - cmd, 0.2 * 0.05, 1e-15);
    cmd = next;
  }
  EXPECT_NEAR(cmd, 1.0 + 100 * 0.01, 1e-12);
  // A fixed manual value (rate 0) never moves.
  EXPECT_EQ(CommandParameter(ParameterControl{}, 1.75, 0.3, 0.0, 0.05), 1.75);
}

TEST(ParameterControlTest, AutomaticTakesTheExternalValue) {
  const ParameterControl c{ParameterMode::kAutomatic, 0.3, 0.4};
  EXPECT_EQ(CommandParameter(c, 1.0, 2.0, -2.5, 0.05), -2.5);
}

TEST(ParameterControlTest, IdealActuatorsMakeCompliancePureIntegration) {
  // C4: if the next estimate equals the last command exactly, gamma advances by rho per tick:
  // 0.05 cycles at 20 Hz is 1 cycle/s.
  const ParameterControl c{ParameterMode::kCompliant, 0.05, 0};
  double cmd = 0, estimate = 0;
  for (int k = 0; k < 20; ++k) {
    cmd = CommandParameter(c, cmd, estimate, 0, 0.05);
    estimate = cmd;
  }
  EXPECT_NEAR(cmd, 1.0, 1e-12);
}

TEST(ParameterControlTest, ValidateNamesTheParameterAndTheField) {
  EXPECT_NO_THROW(Validate(ParameterControl{ParameterMode::kCompliant, -0.1, 0}, "amplitude"));
  try {
    Validate(ParameterControl{ParameterMode::kCompliant, std::numeric_limits<double>::quiet_NaN(), 0}, "amplitude");
    FAIL() << "a NaN rho was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("amplitude.rho"), std::string::npos) << e.what();
  }
  try {
    Validate(ParameterControl{ParameterMode::kManual, 0, std::numeric_limits<double>::infinity()}, "gamma");
    FAIL() << "an infinite rate was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("gamma.manual_rate_per_s"), std::string::npos) << e.what();
  }
  try {
    Validate(ParameterControl{static_cast<ParameterMode>(7), 0, 0}, "mu");
    FAIL() << "an unknown mode was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("mu.mode = 7"), std::string::npos) << e.what();
  }
  EXPECT_EQ(ToString(ParameterMode::kAutomatic), "automatic");
}

}  // namespace
}  // namespace snake::gaits
