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

}  // namespace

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
