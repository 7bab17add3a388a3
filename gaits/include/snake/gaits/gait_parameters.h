#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
#include <variant>

// The gaits of the library and their operator-facing parameters (spec
// ../shared/spec/thesis_gaits_compliance.md, "the gait spec", sections 2.1-2.7). Every field name
// carries its unit; every field has a valid range (Ranges()), and Validate() rejects a value
// outside it with std::invalid_argument naming the parameter, the value and the range.
//
// Readings of the thesis's ambiguities taken here (gait spec section 6):
//   1. nu is the spatial frequency (per module n or per snake length l), omega the temporal one:
//      the equations are right and the Ch. 2 prose has the names swapped.
//   2. The helix (3.2) gets the 2 pi of (5.2): xi = 2 pi (gamma + nu n), gamma in cycles and nu
//      in cycles/module (nu = 0.015 for poles), so helix and pipe frequencies are in cycles.
//   13. The bending mode's taper acts even when A_kappa = 0, so the modified pipe gait has an
//      explicit off state (PipeCrawlBendParameters::bending_mode_on).
// Defaults marked "thesis" come from the spec's quick reference (section 8); the others are not
// thesis values, only sensible starting points, and say so.
namespace snake::gaits {

enum class GaitKind : uint8_t {
  kSerpenoid = 0,     // eq. 2.1-2.2 with every parameter free
  kSlithering = 1,    // lateral undulation
  kSidewinding = 2,   // A.3.1: delta = pi/4
  kRolling = 3,       // A.3.2: nu = 0, delta = pi/2
  kTurnInPlace = 4,   // not in the thesis (see TurnInPlaceParameters)
  kRollingHelix = 5,  // eq. 3.1-3.3
  kPoleClimbing = 6,  // eq. 3.1-3.3 with large A, small nu (A.3.4, 3.1.1)
  kPipeCrawl = 7,     // eq. 5.1-5.3
  kPipeCrawlBend = 8, // eq. 5.4-5.5, bending mode with an explicit off state
};
inline constexpr int kGaitKindCount = 9;
std::string_view ToString(GaitKind kind);

/// Compound serpenoid curve, eq. 2.1-2.2 as written (module number n = 1 at the head; odd n
/// lateral by default):
///   lateral theta = lateral_offset + lateral_amplitude sin(omega_lat t + nu_lat n)
///   dorsal  theta = dorsal_offset + dorsal_amplitude sin(omega_dor t + nu_dor n + phase_shift)
/// omega t is accumulated as a phase (integral of omega dt), so changing omega never jumps it.
struct SerpenoidParameters {
  double lateral_offset_rad = 0.0;                          // [-pi/2, pi/2]
  double lateral_amplitude_rad = 0.0;                       // [0, pi/2]
  double lateral_spatial_frequency_rad_per_module = 0.0;    // [-pi, pi]
  double lateral_temporal_frequency_rad_s = 0.0;            // [-4 pi, 4 pi]
  double dorsal_offset_rad = 0.0;                           // [-pi/2, pi/2]
  double dorsal_amplitude_rad = 0.0;                        // [0, pi/2]
  double dorsal_spatial_frequency_rad_per_module = 0.0;     // [-pi, pi]
  double dorsal_temporal_frequency_rad_s = 0.0;             // [-4 pi, 4 pi]
  double phase_shift_rad = 0.0;                             // delta, [-2 pi, 2 pi]
};

/// Slithering (lateral undulation): a lateral travelling wave, dorsal joints straight.
/// lateral theta = steering_offset + amplitude sin(omega t + nu n). The offset curves the
/// whole body and so steers. Not parameterised in the thesis; defaults are not thesis values.
struct SlitheringParameters {
  double amplitude_rad = 0.6;                     // [0, pi/2]
  double spatial_frequency_rad_per_module = 0.5;  // [-pi, pi]
  double temporal_frequency_rad_s = 2.0;          // [-4 pi, 4 pi]; sign = direction
  double steering_offset_rad = 0.0;               // [-pi/2, pi/2]
};

/// Sidewinding (A.3.1): the serpenoid with phase shift delta = pi/4 (thesis; the only value it
/// gives), equal spatial and temporal frequencies, no offsets. Defaults: gait spec test G1's
/// amplitudes and frequencies (not thesis values).
struct SidewindingParameters {
  double lateral_amplitude_rad = 0.6;             // [0, pi/2]
  double dorsal_amplitude_rad = 0.3;              // [0, pi/2]
  double spatial_frequency_rad_per_module = 0.4;  // [-pi, pi]
  double temporal_frequency_rad_s = 2.0;          // [-4 pi, 4 pi]; sign = direction
};

/// Rolling (A.3.2): nu = 0 and delta = pi/2 (thesis): every lateral joint A sin(omega t), every
/// dorsal joint A cos(omega t); the arc rolls within its shape. Defaults: test G2.
struct RollingParameters {
  double amplitude_rad = 0.8;           // [0, pi/2]
  double temporal_frequency_rad_s = 1.0; // [-4 pi, 4 pi]; sign = rolling direction
};

/// Turn-in-place. The thesis shows it (Fig. 4.4) but gives no equation. Reading taken (external,
/// not the thesis): the serpenoid with delta = pi/2, equal temporal frequencies and the dorsal
/// spatial frequency a fraction of the lateral one (0.6; X. Xiao et al., "Locomotive reduction
/// for snake robots", ICRA 2015, as used in third-party CMU-style code). Defaults from there.
struct TurnInPlaceParameters {
  double lateral_amplitude_rad = 0.26;                               // [0, pi/2]
  double dorsal_amplitude_rad = 0.26;                                // [0, pi/2]
  double lateral_spatial_frequency_rad_per_module = 0.5235987755982988;  // pi/6, [-pi, pi]
  double dorsal_to_lateral_spatial_ratio = 0.6;                      // [-2, 2]
  double temporal_frequency_rad_s = 6.283185307179586;               // 2 pi, [-4 pi, 4 pi]; sign = turn direction
};

/// Rolling helix (eq. 3.1-3.3, reading 2): lateral A sin(xi), dorsal A sin(xi + pi/2),
/// xi = 2 pi (gamma + nu n), gamma = integral of f dt in cycles (unwrapped). HelixFromGeometry()
/// gives A and nu from a radius and pitch. Defaults are not thesis values.
struct RollingHelixParameters {
  double amplitude_rad = 0.8;                        // [0, pi/2]
  double spatial_frequency_cycles_per_module = 0.05; // [-0.5, 0.5]
  double temporal_frequency_cycles_s = 0.2;          // [-2, 2]; sign = rolling direction
};

/// Pole climbing: the same helix with large amplitude and small spatial frequency (A.3.4).
/// Defaults: nu = 0.015 (thesis, 5-10 cm poles), A = 1.2 rad (Fig. 3.5's range, test G3),
/// 0.2 cycles/s (the spec's closed-loop cases; not a thesis value).
struct PoleClimbingParameters {
  double amplitude_rad = 1.2;                         // [0, pi/2]
  double spatial_frequency_cycles_per_module = 0.015; // [-0.5, 0.5]
  double temporal_frequency_cycles_s = 0.2;           // [-2, 2]; sign = up or down
};

/// Pipe crawling, Ch. 5 normalised form (eq. 5.1-5.3): theta_l = d_l A sin(xi) lateral,
/// d_l A sin(xi + pi/2) dorsal, xi = 2 pi (gamma + nu l), gamma = omega t in cycles. l and d_l
/// per GaitGeneratorOptions (spec ambiguity 11). Defaults: Table 5.1 (A = 5.6 rad/SL is the
/// spec's G5, nu = 1.75 thesis); 0.3 cycles/s is the spec's E4 (not a thesis value).
struct PipeCrawlParameters {
  double amplitude_rad_per_SL = 5.6;            // [0, 40]
  double spatial_frequency_cycles_per_SL = 1.75; // [-4, 4]
  double temporal_frequency_cycles_s = 0.3;     // [-2, 2]; sign = direction
};

/// The modified pipe-crawling gait (eq. 5.4-5.5): the pipe helix tapered by
/// A_l = A (1 - phi(mu, 2 sigma, l)) plus a planar Gaussian bend d_l A_kappa phi(mu, sigma, l),
/// cos(phi) of it on lateral joints and -sin(phi) on dorsal ones. phi = 0 bends left, pi right.
/// With bending_mode_on false the gait is exactly eq. 5.1 (no taper; spec ambiguity 13).
struct PipeCrawlBendParameters {
  double amplitude_rad_per_SL = 5.6;             // [0, 40]
  double spatial_frequency_cycles_per_SL = 1.75; // [-4, 4]; thesis 1.75
  double temporal_frequency_cycles_s = 0.3;      // [-2, 2]
  bool bending_mode_on = false;                  // off before a junction (gait spec 2.7)
  double bend_amplitude_rad_per_SL = 8.0;        // [0, 40]; Fig. 5.7 shows 6-12
  double bend_direction_rad = 0.0;               // unwrapped, [-1000, 1000]
  double bend_location_SL = 0.0;                 // [-2, 3]; not clamped to the body (spec P4)
  double bend_width_SL = 0.1;                    // [0.02, 1]; thesis 0.1
};

/// One gait and its parameters; the alternative's index is its GaitKind.
using GaitParameters =
    std::variant<SerpenoidParameters, SlitheringParameters, SidewindingParameters, RollingParameters,
                 TurnInPlaceParameters, RollingHelixParameters, PoleClimbingParameters, PipeCrawlParameters,
                 PipeCrawlBendParameters>;

GaitKind KindOf(const GaitParameters& parameters);
/// The default parameters of a gait.
GaitParameters DefaultParameters(GaitKind kind);

/// A numeric parameter of a gait: its name (as in the struct), unit and closed valid range.
struct ParameterRange {
  std::string_view name;
  std::string_view unit;
  double min = 0.0;
  double max = 0.0;
};
/// The numeric parameters of a gait in declaration order (bending_mode_on is not numeric).
std::span<const ParameterRange> Ranges(GaitKind kind);

/// @throws std::invalid_argument "<Struct>::<name> = <value> <unit> is outside the valid range
/// [min, max]" (or "is not finite") for the first bad parameter.
void Validate(const GaitParameters& parameters);

/// Parameter access by name, for operator interfaces and tests; no range check (Validate()).
/// "bending_mode_on" reads as 0/1 and is set by value != 0. False / nullopt for an unknown name.
bool SetParameter(GaitParameters& parameters, std::string_view name, double value);
std::optional<double> GetParameter(const GaitParameters& parameters, std::string_view name);

}  // namespace snake::gaits
