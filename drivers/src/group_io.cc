#include "snake/drivers/group_io.h"

namespace snake::drivers {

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
