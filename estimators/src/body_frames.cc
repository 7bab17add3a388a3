#include "snake/estimators/body_frames.h"

#include "snake/common/assert.h"

namespace snake::estimators {

std::string_view BodyFrameKindName(BodyFrameKind kind) {
  switch (kind) {
    case BodyFrameKind::kHeadFixed: return "head_fixed";
    case BodyFrameKind::kHeadOrientationCom: return "head_orientation_com";
    case BodyFrameKind::kVirtualChassis: return "virtual_chassis";
    case BodyFrameKind::kShapeMatching: return "shape_matching";
  }
  return "?";
}

std::optional<BodyFrameKind> BodyFrameKindFromName(std::string_view name) {
  for (BodyFrameKind k : {BodyFrameKind::kHeadFixed, BodyFrameKind::kHeadOrientationCom,
                          BodyFrameKind::kVirtualChassis, BodyFrameKind::kShapeMatching}) {
    if (name == BodyFrameKindName(k)) return k;
  }
  return std::nullopt;
}

BodyFrame::BodyFrame(const BodyFrameOptions& options)
    : options_(options), chassis_(options.chassis), shape_matching_(options.chassis) {
  ThrowUnless(BodyFrameKindName(options.kind) != "?", "BodyFrameOptions::kind is not a BodyFrameKind");
}

void BodyFrame::Reset() {
  chassis_.Reset();
  shape_matching_.Reset();
}

ChainStatus BodyFrame::Compute(std::span<const Eigen::Isometry3d> modules, BodyFrameEstimate* out) {
  SNAKE_DEMAND(out != nullptr);
  switch (options_.kind) {
    case BodyFrameKind::kVirtualChassis: return chassis_.Compute(modules, out);
    case BodyFrameKind::kShapeMatching: return shape_matching_.Compute(modules, out);
    case BodyFrameKind::kHeadFixed:
    case BodyFrameKind::kHeadOrientationCom: break;
  }
  if (modules.size() != static_cast<size_t>(options_.chassis.module_count)) return ChainStatus::kWrongSize;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& pose : modules) {
    if (!pose.matrix().allFinite()) return ChainStatus::kNonFinite;
    sum += pose.translation();
  }
  const Eigen::Isometry3d& head = modules[static_cast<size_t>(options_.chassis.head_index)];
  out->body_in_base.setIdentity();
  out->body_in_base.linear() = head.linear();
  out->body_in_base.translation() = options_.kind == BodyFrameKind::kHeadFixed
                                        ? head.translation()
                                        : Eigen::Vector3d(sum / static_cast<double>(modules.size()));
  out->singular_values_m.setZero();
  out->flags = 0;
  out->fallback_weight = 0;
  return ChainStatus::kOk;
}

}  // namespace snake::estimators
