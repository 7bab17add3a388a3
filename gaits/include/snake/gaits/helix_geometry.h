#pragma once

#include "snake/common/gait_function.h"

// Conversions between the helix gait's parameters (eq. 3.1-3.3: amplitude A in rad, spatial
// frequency nu in cycles/module) and the helix an operator thinks in (radius and pitch), for a
// given link length L (the joint spacing, one module).
//
// Derivation (gait spec 1.2, bellows view; small-angle, derived not thesis): lateral joints
// A sin(xi) and dorsal joints A cos(xi), xi = 2 pi (gamma + nu n), make a curvature vector of
// constant length in a twist-free frame that turns by 2 pi nu per module. Each 1-DOF joint bends
// only its plane, and joints of one plane are two modules apart, so
//   curvature kappa = A / (2 L),  torsion tau = 2 pi nu / L,
// and the backbone is a helix with
//   radius r = kappa / (kappa^2 + tau^2),  pitch P = 2 pi tau / (kappa^2 + tau^2).
// Inversely, with b = P / (2 pi): kappa = r / (r^2 + b^2), tau = b / (r^2 + b^2).
// Checks: nu = 0 gives the rolling arc r = 2 L / A (spec G9's forward kinematics: 19.99 for
// A = 0.1, L = 1); A = 1.2, nu = 0.015 gives P = 1.6 L (spec 2.4). The approximation holds while
// A stays well below 1 rad (G9: 1% at A = 0.4); tests check it against forward kinematics.
// The pitch is signed: its sign is nu's, i.e. the helix's handedness, whose physical sense the
// thesis does not fix (spec ambiguity 12).
namespace snake::gaits {

struct HelixGeometry {
  double radius_m = 0.0;  // distance of the backbone from the helix axis
  double pitch_m = 0.0;   // rise per turn along the axis, signed as nu; +inf for the straight chain
};

struct HelixShape {
  double amplitude_rad = 0.0;
  double spatial_frequency_cycles_per_module = 0.0;
};

/// @throws std::invalid_argument naming the parameter (amplitude_rad outside [0, pi/2],
/// spatial_frequency_cycles_per_module outside [-0.5, 0.5], link_length_m not > 0, non-finite).
/// A = nu = 0 (straight) gives radius 0 and pitch +inf.
HelixGeometry GeometryFromHelix(const HelixShape& shape, double link_length_m);

/// @throws std::invalid_argument naming the parameter (radius_m < 0, non-finite values,
/// link_length_m not > 0, radius and pitch both 0, or a result outside the helix gait's ranges).
HelixShape HelixFromGeometry(const HelixGeometry& geometry, double link_length_m);

/// The Ch. 5 pipe form of the helix: A in rad/SL and nu in cycles/SL (eq. 5.1-5.2).
struct PipeHelixShape {
  double amplitude_rad_per_SL = 0.0;
  double spatial_frequency_cycles_per_SL = 0.0;
};

/// How the pipe gaits place their joints (GaitGeneratorOptions' fields of the same names).
struct PipeJoints {
  int joint_count = 16;
  common::PipeDiscretization discretization = common::PipeDiscretization::kEndpoints;
  double joint_length_SL = 0.0;  // <= 0: 1 / N
};

/// Ch. 3 per-module form <-> Ch. 5 pipe form for uniform joints (gait spec 2.5, derived):
/// A_5 = A_3 / d_l and nu_5 = nu_3 / (l spacing), i.e. nu_5 = nu_3 (N - 1) for kEndpoints and
/// nu_3 N for kMidpoints; the two then give the same joint angles with the phase offset
/// PipePhaseOffset_cycles() (gamma_5 = gamma_3 + offset: nu_3 for kEndpoints, nu_3 / 2 for
/// kMidpoints). With the radius and pitch conversions above, an operator's pipe radius and pitch become
/// pipe-gait parameters. @throws std::invalid_argument naming a bad joint_count (2 ... 64) or a
/// non-finite value.
PipeHelixShape PipeFromHelix(const HelixShape& shape, const PipeJoints& joints);
HelixShape HelixFromPipe(const PipeHelixShape& shape, const PipeJoints& joints);
double PipePhaseOffset_cycles(const HelixShape& shape, const PipeJoints& joints);

}  // namespace snake::gaits
