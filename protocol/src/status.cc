#include "snake/protocol/status.h"

namespace snake::protocol {

std::string_view DecodeStatusName(DecodeStatus s) {
  switch (s) {
    case DecodeStatus::kOk: return "ok";
    case DecodeStatus::kWrongId: return "wrong identifier";
    case DecodeStatus::kBadLength: return "bad length";
    case DecodeStatus::kOutOfRange: return "value out of range";
    case DecodeStatus::kUnsupported: return "unsupported";
    case DecodeStatus::kMalformed: return "malformed";
  }
  return "unknown";
}

}  // namespace snake::protocol
