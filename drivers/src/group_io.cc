#include "snake/drivers/group_io.h"

#include <cmath>

namespace snake::drivers {

bool GainsRequest::any() const {
  return !std::isnan(position_kp_Nm_rad) || !std::isnan(position_kd_Nms_rad) || !std::isnan(velocity_kp_Nms_rad);
}

bool GainsRequest::valid() const {
  const auto ok = [](float v) { return std::isnan(v) || (std::isfinite(v) && v >= 0); };
  return any() && ok(position_kp_Nm_rad) && ok(position_kd_Nms_rad) && ok(velocity_kp_Nms_rad);
}

void GainsRequest::Merge(const GainsRequest& other) {
  if (!std::isnan(other.position_kp_Nm_rad)) position_kp_Nm_rad = other.position_kp_Nm_rad;
  if (!std::isnan(other.position_kd_Nms_rad)) position_kd_Nms_rad = other.position_kd_Nms_rad;
  if (!std::isnan(other.velocity_kp_Nms_rad)) velocity_kp_Nms_rad = other.velocity_kp_Nms_rad;
}

const char* ToString(CycleStatus s) {
  switch (s) {
    case CycleStatus::kOk: return "ok";
    case CycleStatus::kPartial: return "partial";
    case CycleStatus::kNoFeedback: return "no_feedback";
    case CycleStatus::kNotConfigured: return "not_configured";
    case CycleStatus::kSendFailed: return "send_failed";
  }
  return "?";
}

}  // namespace snake::drivers
