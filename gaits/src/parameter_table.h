#pragma once

// The field table of each parameter struct (name, unit, range, member): one place for the
// ranges, shared by validation, by-name access and the generator's parameter low-pass.
#include <array>
#include <cstddef>
#include <numbers>
#include <string_view>

#include "snake/gaits/gait_parameters.h"

namespace snake::gaits::internal {

template <class P>
struct Field {
  std::string_view name;
  std::string_view unit;
  double min;
  double max;
  double P::*member;
};

inline constexpr double kPi = std::numbers::pi;
// Joint amplitudes and offsets: the +-90 deg joint range (gait spec 1.1).
inline constexpr double kAngle = kPi / 2;
// Spatial frequency per module: more than half a cycle per module aliases (Nyquist).
inline constexpr double kNuModule_rad = kPi;
inline constexpr double kNuModule_cycles = 0.5;
// Pipe gaits per snake length: 4 cycles/SL is below the Nyquist limit (N - 1) / 2 of chains of 10
// or more joints; the thesis uses 1.75 inside pipes and ~0.2 outside.
inline constexpr double kNuSL_cycles = 4.0;
// Temporal frequency: 2 Hz. The SEA Snake's modules reach 33 RPM = 3.5 rad/s (App. B), which a
// 2 Hz gait exceeds above 0.28 rad amplitude; faster is not a gait but a fault.
inline constexpr double kOmega_rad_s = 4 * kPi;
inline constexpr double kOmega_cycles_s = 2.0;
// Curvature amplitudes per snake length: 40 rad/SL is a 2.5 rad joint angle at d_l = 1/16, past
// the joint range already, so more is a typo; the joint-angle clamp reports what gets through.
inline constexpr double kCurvature = 40.0;

template <class P>
struct Table;

template <>
struct Table<SerpenoidParameters> {
  using P = SerpenoidParameters;
  static constexpr std::string_view kStruct = "SerpenoidParameters";
  static constexpr std::array<Field<P>, 9> kFields{{
      {"lateral_offset_rad", "rad", -kAngle, kAngle, &P::lateral_offset_rad},
      {"lateral_amplitude_rad", "rad", 0.0, kAngle, &P::lateral_amplitude_rad},
      {"lateral_spatial_frequency_rad_per_module", "rad/module", -kNuModule_rad, kNuModule_rad,
       &P::lateral_spatial_frequency_rad_per_module},
      {"lateral_temporal_frequency_rad_s", "rad/s", -kOmega_rad_s, kOmega_rad_s,
       &P::lateral_temporal_frequency_rad_s},
      {"dorsal_offset_rad", "rad", -kAngle, kAngle, &P::dorsal_offset_rad},
      {"dorsal_amplitude_rad", "rad", 0.0, kAngle, &P::dorsal_amplitude_rad},
      {"dorsal_spatial_frequency_rad_per_module", "rad/module", -kNuModule_rad, kNuModule_rad,
       &P::dorsal_spatial_frequency_rad_per_module},
      {"dorsal_temporal_frequency_rad_s", "rad/s", -kOmega_rad_s, kOmega_rad_s, &P::dorsal_temporal_frequency_rad_s},
      {"phase_shift_rad", "rad", -2 * kPi, 2 * kPi, &P::phase_shift_rad},
  }};
};

template <>
struct Table<SlitheringParameters> {
  using P = SlitheringParameters;
  static constexpr std::string_view kStruct = "SlitheringParameters";
  static constexpr std::array<Field<P>, 4> kFields{{
      {"amplitude_rad", "rad", 0.0, kAngle, &P::amplitude_rad},
      {"spatial_frequency_rad_per_module", "rad/module", -kNuModule_rad, kNuModule_rad,
       &P::spatial_frequency_rad_per_module},
      {"temporal_frequency_rad_s", "rad/s", -kOmega_rad_s, kOmega_rad_s, &P::temporal_frequency_rad_s},
      {"steering_offset_rad", "rad", -kAngle, kAngle, &P::steering_offset_rad},
  }};
};

template <>
struct Table<SidewindingParameters> {
  using P = SidewindingParameters;
  static constexpr std::string_view kStruct = "SidewindingParameters";
  static constexpr std::array<Field<P>, 4> kFields{{
      {"lateral_amplitude_rad", "rad", 0.0, kAngle, &P::lateral_amplitude_rad},
      {"dorsal_amplitude_rad", "rad", 0.0, kAngle, &P::dorsal_amplitude_rad},
      {"spatial_frequency_rad_per_module", "rad/module", -kNuModule_rad, kNuModule_rad,
       &P::spatial_frequency_rad_per_module},
      {"temporal_frequency_rad_s", "rad/s", -kOmega_rad_s, kOmega_rad_s, &P::temporal_frequency_rad_s},
  }};
};

template <>
struct Table<RollingParameters> {
  using P = RollingParameters;
  static constexpr std::string_view kStruct = "RollingParameters";
  static constexpr std::array<Field<P>, 2> kFields{{
      {"amplitude_rad", "rad", 0.0, kAngle, &P::amplitude_rad},
      {"temporal_frequency_rad_s", "rad/s", -kOmega_rad_s, kOmega_rad_s, &P::temporal_frequency_rad_s},
  }};
};

template <>
struct Table<TurnInPlaceParameters> {
  using P = TurnInPlaceParameters;
  static constexpr std::string_view kStruct = "TurnInPlaceParameters";
  static constexpr std::array<Field<P>, 5> kFields{{
      {"lateral_amplitude_rad", "rad", 0.0, kAngle, &P::lateral_amplitude_rad},
      {"dorsal_amplitude_rad", "rad", 0.0, kAngle, &P::dorsal_amplitude_rad},
      {"lateral_spatial_frequency_rad_per_module", "rad/module", -kNuModule_rad, kNuModule_rad,
       &P::lateral_spatial_frequency_rad_per_module},
      // |ratio| <= 2 keeps the dorsal wave within the Nyquist bound for |nu_lat| <= pi/2.
      {"dorsal_to_lateral_spatial_ratio", "1", -2.0, 2.0, &P::dorsal_to_lateral_spatial_ratio},
      {"temporal_frequency_rad_s", "rad/s", -kOmega_rad_s, kOmega_rad_s, &P::temporal_frequency_rad_s},
  }};
};

template <>
struct Table<RollingHelixParameters> {
  using P = RollingHelixParameters;
  static constexpr std::string_view kStruct = "RollingHelixParameters";
  static constexpr std::array<Field<P>, 3> kFields{{
      {"amplitude_rad", "rad", 0.0, kAngle, &P::amplitude_rad},
      {"spatial_frequency_cycles_per_module", "cycles/module", -kNuModule_cycles, kNuModule_cycles,
       &P::spatial_frequency_cycles_per_module},
      {"temporal_frequency_cycles_s", "cycles/s", -kOmega_cycles_s, kOmega_cycles_s, &P::temporal_frequency_cycles_s},
  }};
};

template <>
struct Table<PoleClimbingParameters> {
  using P = PoleClimbingParameters;
  static constexpr std::string_view kStruct = "PoleClimbingParameters";
  static constexpr std::array<Field<P>, 3> kFields{{
      {"amplitude_rad", "rad", 0.0, kAngle, &P::amplitude_rad},
      {"spatial_frequency_cycles_per_module", "cycles/module", -kNuModule_cycles, kNuModule_cycles,
       &P::spatial_frequency_cycles_per_module},
      {"temporal_frequency_cycles_s", "cycles/s", -kOmega_cycles_s, kOmega_cycles_s, &P::temporal_frequency_cycles_s},
  }};
};

template <>
struct Table<PipeCrawlParameters> {
  using P = PipeCrawlParameters;
  static constexpr std::string_view kStruct = "PipeCrawlParameters";
  static constexpr std::array<Field<P>, 3> kFields{{
      {"amplitude_rad_per_SL", "rad/SL", 0.0, kCurvature, &P::amplitude_rad_per_SL},
      {"spatial_frequency_cycles_per_SL", "cycles/SL", -kNuSL_cycles, kNuSL_cycles, &P::spatial_frequency_cycles_per_SL},
      {"temporal_frequency_cycles_s", "cycles/s", -kOmega_cycles_s, kOmega_cycles_s, &P::temporal_frequency_cycles_s},
  }};
};

template <>
struct Table<PipeCrawlBendParameters> {
  using P = PipeCrawlBendParameters;
  static constexpr std::string_view kStruct = "PipeCrawlBendParameters";
  static constexpr std::array<Field<P>, 7> kFields{{
      {"amplitude_rad_per_SL", "rad/SL", 0.0, kCurvature, &P::amplitude_rad_per_SL},
      {"spatial_frequency_cycles_per_SL", "cycles/SL", -kNuSL_cycles, kNuSL_cycles, &P::spatial_frequency_cycles_per_SL},
      {"temporal_frequency_cycles_s", "cycles/s", -kOmega_cycles_s, kOmega_cycles_s, &P::temporal_frequency_cycles_s},
      {"bend_amplitude_rad_per_SL", "rad/SL", 0.0, kCurvature, &P::bend_amplitude_rad_per_SL},
      // phi follows the head's unwrapped roll (spec P3), so only garbage is out of range.
      {"bend_direction_rad", "rad", -1000.0, 1000.0, &P::bend_direction_rad},
      // mu travels from the head past the tail and is never clamped to [0, 1] (spec P4); Fig. 5.6
      // shows -0.5 ... 1.5.
      {"bend_location_SL", "SL", -2.0, 3.0, &P::bend_location_SL},
      // sigma > 0; 0.02 SL is about a third of a joint spacing at 16 joints, 1 SL the whole body.
      {"bend_width_SL", "SL", 0.02, 1.0, &P::bend_width_SL},
  }};
};

}  // namespace snake::gaits::internal
