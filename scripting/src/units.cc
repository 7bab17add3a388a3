#include "snake/scripting/units.h"

#include <cstdio>
#include <numbers>

namespace snake::scripting {
namespace {

struct UnitName {
  std::string_view name;
  double scale;
  Dim dim;
};

constexpr double kPi = std::numbers::pi;
constexpr UnitName kUnits[] = {
    {"s", 1.0, dims::kTime},
    {"ms", 1e-3, dims::kTime},
    {"us", 1e-6, dims::kTime},
    {"min", 60.0, dims::kTime},
    {"rad", 1.0, dims::kAngle},
    {"deg", kPi / 180.0, dims::kAngle},
    {"cyc", 2.0 * kPi, dims::kAngle},
    // Cycles per second of a gait (LANGUAGE.md: angles and cycles share a dimension).
    {"Hz", 2.0 * kPi, dims::kAngularRate},
    {"m", 1.0, dims::kLength},
    {"cm", 1e-2, dims::kLength},
    {"mm", 1e-3, dims::kLength},
    {"module", 1.0, dims::kModule},
    {"SL", 1.0, dims::kSnakeLength},
    {"degC", 1.0, dims::kTemperature},
    {"Nm", 1.0, dims::kTorque},
    {"A", 1.0, dims::kCurrent},
};

constexpr std::string_view kBaseNames[kBaseDimensionCount] = {"s", "rad", "m", "module", "SL", "degC", "Nm", "A"};

void AppendPower(std::string& out, std::string_view name, int power) {
  out.append(name);
  if (power > 1) {
    out.push_back('^');
    out.append(std::to_string(power));
  }
}

}  // namespace

std::string ToString(const Dim& dim) {
  if (dim.dimensionless()) return "no unit";
  std::string numerator;
  std::string denominator;
  int denominator_terms = 0;
  // Torque first, then the rest in table order, so gains read "Nm/rad" and "Nm*s/rad".
  constexpr int kOrder[kBaseDimensionCount] = {kTorque, kCurrent, kTemperature, kAngle, kLength, kSnakeLength, kModule, kTime};
  for (int base : kOrder) {
    const int e = dim.exponent[static_cast<std::size_t>(base)];
    // Appending (not `a + b` temporaries) also sidesteps GCC 12's false -Wrestrict at -O3.
    if (e > 0) {
      if (!numerator.empty()) numerator.push_back('*');
      AppendPower(numerator, kBaseNames[base], e);
    }
    if (e < 0) {
      if (!denominator.empty()) denominator.push_back('*');
      AppendPower(denominator, kBaseNames[base], -e);
      ++denominator_terms;
    }
  }
  if (numerator.empty()) numerator.push_back('1');
  if (denominator.empty()) return numerator;
  numerator.push_back('/');
  if (denominator_terms > 1) numerator.push_back('(');
  numerator.append(denominator);
  if (denominator_terms > 1) numerator.push_back(')');
  return numerator;
}

std::optional<Unit> ParseUnit(std::string_view text, std::string* error) {
  Unit out;
  if (text.empty()) return out;
  std::size_t pos = 0;
  bool divide = false;
  while (true) {
    std::size_t end = pos;
    while (end < text.size() && text[end] != '*' && text[end] != '/') ++end;
    const std::string_view name = text.substr(pos, end - pos);
    const UnitName* found = nullptr;
    for (const auto& u : kUnits)
      if (u.name == name) found = &u;
    if (found == nullptr) {
      if (error != nullptr) {
        *error = "unknown unit '" + std::string(name) + "'";
        if (name != text) *error += " in '" + std::string(text) + "'";
        *error += "; units are s ms us min rad deg cyc Hz m cm mm module SL degC Nm A";
      }
      return std::nullopt;
    }
    if (divide) {
      out.scale /= found->scale;
      out.dim = out.dim / found->dim;
    } else {
      out.scale *= found->scale;
      out.dim = out.dim * found->dim;
    }
    for (auto e : out.dim.exponent) {
      if (e > kMaxPower || e < -kMaxPower) {
        if (error != nullptr) *error = "unit '" + std::string(text) + "' has a power beyond " + std::to_string(kMaxPower);
        return std::nullopt;
      }
    }
    if (end == text.size()) return out;
    divide = text[end] == '/';
    pos = end + 1;
  }
}

std::string FormatNumber(double value) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.6g", value);
  return buf;
}

std::string FormatQuantity(double value, const Dim& dim) {
  std::string out = FormatNumber(value);
  if (!dim.dimensionless()) {
    out.push_back(' ');
    out.append(ToString(dim));
  }
  return out;
}

}  // namespace snake::scripting
