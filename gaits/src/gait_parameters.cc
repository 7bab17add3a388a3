#include "snake/gaits/gait_parameters.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#include "parameter_table.h"

namespace snake::gaits {
namespace {

using internal::Table;

template <class P>
constexpr auto MakeRanges() {
  std::array<ParameterRange, Table<P>::kFields.size()> out{};
  for (std::size_t i = 0; i < out.size(); ++i) {
    const auto& f = Table<P>::kFields[i];
    out[i] = ParameterRange{f.name, f.unit, f.min, f.max};
  }
  return out;
}

template <class P>
constexpr auto kRanges = MakeRanges<P>();

std::string Number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

[[noreturn]] void Reject(std::string_view type, const ParameterRange& f, double v) {
  const std::string where = std::string(type) + "::" + std::string(f.name) + " = " + Number(v);
  const std::string range = "[" + Number(f.min) + ", " + Number(f.max) + "] " + std::string(f.unit);
  if (!std::isfinite(v)) throw std::invalid_argument(where + " is not finite; valid range " + range);
  throw std::invalid_argument(where + " is outside the valid range " + range);
}

// Allocation-free unless a value is bad (SetGait() is called from the control side).
template <class P>
void ValidateOne(const P& p) {
  for (const auto& f : Table<P>::kFields) {
    const double v = p.*f.member;
    if (!std::isfinite(v) || v < f.min || v > f.max) Reject(Table<P>::kStruct, {f.name, f.unit, f.min, f.max}, v);
  }
}

constexpr std::string_view kBendFlag = "bending_mode_on";

}  // namespace

std::string_view ToString(GaitKind kind) {
  switch (kind) {
    case GaitKind::kSerpenoid: return "serpenoid";
    case GaitKind::kSlithering: return "slithering";
    case GaitKind::kSidewinding: return "sidewinding";
    case GaitKind::kRolling: return "rolling";
    case GaitKind::kTurnInPlace: return "turn_in_place";
    case GaitKind::kRollingHelix: return "rolling_helix";
    case GaitKind::kPoleClimbing: return "pole_climbing";
    case GaitKind::kPipeCrawl: return "pipe_crawl";
    case GaitKind::kPipeCrawlBend: return "pipe_crawl_bend";
  }
  return "unknown";
}

GaitKind KindOf(const GaitParameters& parameters) { return static_cast<GaitKind>(parameters.index()); }

GaitParameters DefaultParameters(GaitKind kind) {
  switch (kind) {
    case GaitKind::kSerpenoid: return SerpenoidParameters{};
    case GaitKind::kSlithering: return SlitheringParameters{};
    case GaitKind::kSidewinding: return SidewindingParameters{};
    case GaitKind::kRolling: return RollingParameters{};
    case GaitKind::kTurnInPlace: return TurnInPlaceParameters{};
    case GaitKind::kRollingHelix: return RollingHelixParameters{};
    case GaitKind::kPoleClimbing: return PoleClimbingParameters{};
    case GaitKind::kPipeCrawl: return PipeCrawlParameters{};
    case GaitKind::kPipeCrawlBend: return PipeCrawlBendParameters{};
  }
  throw std::invalid_argument("GaitKind " + std::to_string(static_cast<int>(kind)) + " is not a gait (0.." +
                              std::to_string(kGaitKindCount - 1) + ")");
}

std::span<const ParameterRange> Ranges(GaitKind kind) {
  return std::visit([](const auto& p) -> std::span<const ParameterRange> {
    return kRanges<std::decay_t<decltype(p)>>;
  }, DefaultParameters(kind));
}

void Validate(const GaitParameters& parameters) {
  std::visit([](const auto& p) { ValidateOne(p); }, parameters);
}

bool SetParameter(GaitParameters& parameters, std::string_view name, double value) {
  return std::visit([&](auto& p) {
    using P = std::decay_t<decltype(p)>;
    if constexpr (std::is_same_v<P, PipeCrawlBendParameters>) {
      if (name == kBendFlag) {
        p.bending_mode_on = value != 0.0;
        return true;
      }
    }
    for (const auto& f : Table<P>::kFields) {
      if (f.name == name) {
        p.*f.member = value;
        return true;
      }
    }
    return false;
  }, parameters);
}

std::optional<double> GetParameter(const GaitParameters& parameters, std::string_view name) {
  return std::visit([&](const auto& p) -> std::optional<double> {
    using P = std::decay_t<decltype(p)>;
    if constexpr (std::is_same_v<P, PipeCrawlBendParameters>) {
      if (name == kBendFlag) return p.bending_mode_on ? 1.0 : 0.0;
    }
    for (const auto& f : Table<P>::kFields) {
      if (f.name == name) return p.*f.member;
    }
    return std::nullopt;
  }, parameters);
}

}  // namespace snake::gaits
