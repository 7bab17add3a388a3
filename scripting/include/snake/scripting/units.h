#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

// Dimensions of the mission language's numbers (scripting/LANGUAGE.md, "Units"). Units are
// checked statically; at run time a number is a plain double in base units.
namespace snake::scripting {

enum BaseDimension : uint8_t {
  kTime = 0,      // s
  kAngle,         // rad (a cycle is 2 pi rad: LANGUAGE.md's reading)
  kLength,        // m
  kModule,        // one module of the chain
  kSnakeLength,   // SL, one snake length
  kTemperature,   // degC
  kTorque,        // Nm
  kCurrent,       // A
  kBaseDimensionCount,
};

/// Exponents of the base dimensions: rad/s is {kTime: -1, kAngle: 1}.
struct Dim {
  std::array<int8_t, kBaseDimensionCount> exponent{};

  static constexpr Dim None() { return {}; }
  static constexpr Dim Of(BaseDimension base, int8_t power = 1) {
    Dim d;
    d.exponent[base] = power;
    return d;
  }
  constexpr bool dimensionless() const {
    for (auto e : exponent)
      if (e != 0) return false;
    return true;
  }
  friend constexpr bool operator==(const Dim&, const Dim&) = default;
  friend constexpr Dim operator*(Dim a, const Dim& b) {
    for (std::size_t i = 0; i < a.exponent.size(); ++i)
      a.exponent[i] = static_cast<int8_t>(a.exponent[i] + b.exponent[i]);
    return a;
  }
  friend constexpr Dim operator/(Dim a, const Dim& b) {
    for (std::size_t i = 0; i < a.exponent.size(); ++i)
      a.exponent[i] = static_cast<int8_t>(a.exponent[i] - b.exponent[i]);
    return a;
  }
};

namespace dims {
inline constexpr Dim kNone = Dim::None();
inline constexpr Dim kTime = Dim::Of(BaseDimension::kTime);
inline constexpr Dim kAngle = Dim::Of(BaseDimension::kAngle);
inline constexpr Dim kLength = Dim::Of(BaseDimension::kLength);
inline constexpr Dim kModule = Dim::Of(BaseDimension::kModule);
inline constexpr Dim kSnakeLength = Dim::Of(BaseDimension::kSnakeLength);
inline constexpr Dim kTemperature = Dim::Of(BaseDimension::kTemperature);
inline constexpr Dim kTorque = Dim::Of(BaseDimension::kTorque);
inline constexpr Dim kCurrent = Dim::Of(BaseDimension::kCurrent);
inline constexpr Dim kAngularRate = kAngle / kTime;
}  // namespace dims

/// The largest power of a base unit a value may carry (exponents are int8_t: no wrap-around).
inline constexpr int kMaxPower = 16;
inline bool WithinPowers(const Dim& d) {
  for (auto e : d.exponent)
    if (e > kMaxPower || e < -kMaxPower) return false;
  return true;
}

/// "rad/s", "Nm*s/rad", "1/s"; "no unit" for a dimensionless value.
std::string ToString(const Dim& dim);

/// A unit expression resolved: value_in_base = value_as_written * scale.
struct Unit {
  double scale = 1.0;
  Dim dim;
};

/// Parses unit text as written after a number ("ms", "Nm/rad", "cyc/module"): names from the
/// table in LANGUAGE.md joined by '*' and '/', left to right. On failure returns nullopt and
/// sets *error to a one-line reason naming the bad part ("unknown unit 'sec' in '2sec'...").
std::optional<Unit> ParseUnit(std::string_view text, std::string* error);

/// A number as the language prints it everywhere: %.6g ("0.6", "1e+06").
std::string FormatNumber(double value);

/// Formats a base-unit value for logs: "0.6 rad", "2 s", "1.5" (dimensionless), "45 degC".
std::string FormatQuantity(double value, const Dim& dim);

}  // namespace snake::scripting
