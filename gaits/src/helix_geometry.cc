#include "snake/gaits/helix_geometry.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

namespace snake::gaits {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

[[noreturn]] void Bad(const char* name, double value, const char* valid) {
  char buf[200];
  std::snprintf(buf, sizeof buf, "%s = %.9g is invalid: valid range %s", name, value, valid);
  throw std::invalid_argument(buf);
}

void CheckLink(double link_length_m) {
  if (!std::isfinite(link_length_m) || link_length_m <= 0) Bad("link_length_m", link_length_m, "(0, inf) m");
}

// d_l and the spacing of l between neighbouring joints, as the gait function sets them.
struct PipeSpacing {
  double joint_length_SL;
  double l_step_SL;
};

PipeSpacing Spacing(const PipeJoints& j) {
  if (j.joint_count < 2 || j.joint_count > common::kMaxGaitJoints) {
    Bad("PipeJoints::joint_count", j.joint_count, "[2, 64]");
  }
  if (!std::isfinite(j.joint_length_SL)) Bad("PipeJoints::joint_length_SL", j.joint_length_SL, "finite (<= 0: 1/N)");
  const double n = static_cast<double>(j.joint_count);
  const double d = j.joint_length_SL > 0 ? j.joint_length_SL : 1.0 / n;
  const double step = j.discretization == common::PipeDiscretization::kEndpoints ? 1.0 / (n - 1.0) : 1.0 / n;
  return {d, step};
}

void CheckFinite(const char* name, double v) {
  if (!std::isfinite(v)) Bad(name, v, "finite");
}

}  // namespace

PipeHelixShape PipeFromHelix(const HelixShape& shape, const PipeJoints& joints) {
  const PipeSpacing s = Spacing(joints);
  CheckFinite("amplitude_rad", shape.amplitude_rad);
  CheckFinite("spatial_frequency_cycles_per_module", shape.spatial_frequency_cycles_per_module);
  return {shape.amplitude_rad / s.joint_length_SL, shape.spatial_frequency_cycles_per_module / s.l_step_SL};
}

HelixShape HelixFromPipe(const PipeHelixShape& shape, const PipeJoints& joints) {
  const PipeSpacing s = Spacing(joints);
  CheckFinite("amplitude_rad_per_SL", shape.amplitude_rad_per_SL);
  CheckFinite("spatial_frequency_cycles_per_SL", shape.spatial_frequency_cycles_per_SL);
  return {shape.amplitude_rad_per_SL * s.joint_length_SL, shape.spatial_frequency_cycles_per_SL * s.l_step_SL};
}

double PipePhaseOffset_cycles(const HelixShape& shape, const PipeJoints& joints) {
  Spacing(joints);
  CheckFinite("spatial_frequency_cycles_per_module", shape.spatial_frequency_cycles_per_module);
  // Module n = i + 1 against l_i: xi_3 = 2 pi (gamma_3 + nu_3 (i + 1)) equals
  // xi_5 = 2 pi (gamma_5 + nu_5 l_i) when gamma_5 = gamma_3 + nu_3 (1 - l_0 / l_step).
  const double nu = shape.spatial_frequency_cycles_per_module;
  return joints.discretization == common::PipeDiscretization::kEndpoints ? nu : nu / 2.0;
}

HelixGeometry GeometryFromHelix(const HelixShape& shape, double link_length_m) {
  CheckLink(link_length_m);
  const double a = shape.amplitude_rad;
  const double nu = shape.spatial_frequency_cycles_per_module;
  if (!std::isfinite(a) || a < 0 || a > std::numbers::pi / 2) Bad("amplitude_rad", a, "[0, pi/2] rad");
  if (!std::isfinite(nu) || std::abs(nu) > 0.5) {
    Bad("spatial_frequency_cycles_per_module", nu, "[-0.5, 0.5] cycles/module");
  }
  const double kappa = a / (2.0 * link_length_m);
  const double tau = kTwoPi * nu / link_length_m;
  const double k2 = kappa * kappa + tau * tau;
  if (k2 == 0) return {0.0, std::numeric_limits<double>::infinity()};
  return {kappa / k2, kTwoPi * tau / k2};
}

HelixShape HelixFromGeometry(const HelixGeometry& geometry, double link_length_m) {
  CheckLink(link_length_m);
  const double r = geometry.radius_m;
  const double pitch = geometry.pitch_m;
  if (!std::isfinite(r) || r < 0) Bad("radius_m", r, "[0, inf) m");
  if (std::isnan(pitch)) Bad("pitch_m", pitch, "any real or +-inf m");
  // An infinite pitch is the planar arc of radius r (the rolling gait's shape).
  const double b = std::isinf(pitch) ? 0.0 : pitch / kTwoPi;
  const double d2 = r * r + b * b;
  if (d2 == 0) Bad("radius_m", r, "(0, inf) m when pitch_m is 0");
  const double kappa = std::isinf(pitch) ? 1.0 / r : r / d2;
  const double tau = std::isinf(pitch) ? 0.0 : b / d2;
  if (std::isinf(kappa)) Bad("radius_m", r, "(0, inf) m when pitch_m is infinite");
  HelixShape out{2.0 * link_length_m * kappa, tau * link_length_m / kTwoPi};
  if (out.amplitude_rad > std::numbers::pi / 2) {
    char valid[160];
    std::snprintf(valid, sizeof valid, "radius and pitch giving amplitude_rad <= pi/2 (got %.6g rad) for link_length_m %.6g",
                  out.amplitude_rad, link_length_m);
    Bad("radius_m", r, valid);
  }
  // The tolerance keeps the range's own end (|nu| = 0.5) through a round trip.
  if (std::abs(out.spatial_frequency_cycles_per_module) > 0.5 + 1e-12) {
    Bad("pitch_m", pitch, "giving |spatial_frequency_cycles_per_module| <= 0.5 (more aliases between modules)");
  }
  return out;
}

}  // namespace snake::gaits
