#pragma once

#include <cstddef>
#include <vector>

#include <gtest/gtest.h>

// The joint-angle vectors of the gait spec's numbered cases (thesis_gaits_compliance.md, G1-G6;
// 16 joints, joint n = 1 lateral), shared by the gait function's tests (tests/common) and the
// gait generator's (tests/gaits), so both check against one copy of the spec's numbers.
namespace snake::testing {

// G1: compound serpenoid (eq. 2.1-2.2), beta 0.1 / -0.05, A 0.6 / 0.3, nu 0.4, omega 2 rad/s,
// delta pi/4, at t = 0.5 s.
inline const std::vector<double> kG1Serpenoid = {0.691270,  0.108387,  0.585098,  -0.122419, 0.184672,  -0.309297,
                                                 -0.267115, -0.338889, -0.496215, -0.193245, -0.363659, 0.039290,
                                                 0.050146,  0.217663,  0.494192,  0.233675};
// G3: Ch. 3 helix (2 pi convention), A = 1.2, nu = 0.015 cycles/module, gamma = 0; and the first
// four joints at gamma = 0.25 cycles.
inline const std::vector<double> kG3Helix = {0.112930, 1.178745, 0.334789, 1.115732, 0.544789, 1.013194,
                                             0.735488, 0.874762, 0.900133, 0.705342, 1.032890, 0.510935,
                                             1.129057, 0.298428, 1.185226, 0.075349};
inline const std::vector<double> kG3HelixQuarterCycleFirst4 = {1.194674, -0.224858, 1.152352, -0.441749};
// G5: Ch. 5 base pipe crawling, A = 5.6 rad/SL, nu = 1.75 cycles/SL, gamma = 0.
inline const std::vector<double> kG5PipeCrawl = {0.000000,  0.260101,  0.348083, -0.205725, 0.072769,  -0.303109,
                                                 -0.332870, 0.142358,  -0.142358, 0.332870, 0.303109,  -0.072769,
                                                 0.205725,  -0.348083, -0.260101, 0.000000};
// G6: G5 with the bend (A_kappa 8 rad/SL, mu = 4/15 SL: lateral joint 5, sigma 0.1 SL), phi = 0
// (left) and pi (right); with phi = pi/2 joints n = 4 and 6 (0-based 3 and 5).
inline const std::vector<double> kG6BendLeft = {0.014283, 0.102342, 0.274916, -0.011117, 0.500000,  -0.016380,
                                                0.139228, 0.056013, -0.069550, 0.249868, 0.262255, -0.067986,
                                                0.199849, -0.344216, -0.259095, 0.000000};
inline const std::vector<double> kG6BendRight = {-0.014283, 0.102342, -0.136196, -0.011117, -0.500000, -0.016380,
                                                 -0.271885, 0.056013, -0.098116, 0.249868,  0.261920,  -0.067986,
                                                 0.199848,  -0.344216, -0.259095, 0.000000};
inline constexpr double kG6BendDorsalJoint3 = -0.411486;
inline constexpr double kG6BendDorsalJoint5 = -0.416749;

inline void ExpectAngles(const std::vector<double>& got, const std::vector<double>& want, double tol) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) EXPECT_NEAR(got[i], want[i], tol) << "joint n = " << i + 1;
}

}  // namespace snake::testing
