#include "snake/protocol/can_decode.h"

#include <cstdio>

#include "snake/common/hex.h"
#include "snake/protocol/fault_codes.h"
#include "snake/protocol/lss.h"
#include "snake/protocol/pdo.h"
#include "snake/protocol/sdo.h"

namespace snake::protocol {
namespace {

using namespace canopen;

// One walk for both entry points: `text` is null for CheckCanFrame (no formatting, no
// allocation), otherwise it receives the description after the service name.
DecodeStatus Decode(const CanFrame& f, const CobIdInfo& info, std::string* text) {
  char buf[256];
  const auto say = [&](const std::string& s) {
    if (text != nullptr) *text += s;
  };
  if (f.extended() || f.remote() || f.error()) {
    say(f.error() ? "error frame" : f.extended() ? "extended identifier" : "remote frame");
    return DecodeStatus::kUnsupported;
  }
  switch (info.service) {
    case Service::kNmt: {
      NmtCommand c;
      uint8_t node = 0;
      const auto st = DecodeNmt(f, &c, &node);
      if (st == DecodeStatus::kOk && text != nullptr) {
        say(std::string(NmtCommandName(c)) + (node ? " node " + std::to_string(node) : " all nodes"));
      }
      return st;
    }
    case Service::kHeartbeat: {
      uint8_t node = 0;
      NmtState s;
      const auto st = DecodeHeartbeat(f, &node, &s);
      if (st == DecodeStatus::kOk && text != nullptr) say(std::string(NmtStateName(s)));
      return st;
    }
    case Service::kSync: {
      std::optional<uint8_t> counter;
      const auto st = DecodeSync(f, &counter);
      if (st == DecodeStatus::kOk && text != nullptr) {
        say(counter ? "counter " + std::to_string(*counter) : "no counter");
      }
      return st;
    }
    case Service::kEmcy: {
      uint8_t node = 0;
      Emcy e;
      const auto st = DecodeEmcy(f, &node, &e);
      if (st == DecodeStatus::kOk && text != nullptr) {
        std::snprintf(buf, sizeof buf, "error code 0x%04x, register 0x%02x -> fault %s", e.error_code,
                      e.error_register, std::string(FaultName(FaultFromEmcy(e))).c_str());
        say(buf);
      }
      return st;
    }
    case Service::kRpdo: {
      uint8_t node = 0;
      pdo::CyclicCommand c;
      // The profile maps RPDO1 only (protocol/CAN.md).
      const auto st = info.pdo_number == 1 ? pdo::DecodeCommand(f, &node, &c) : DecodeStatus::kUnsupported;
      if (st == DecodeStatus::kOk && text != nullptr) {
        std::snprintf(buf, sizeof buf, "command position %g rad, velocity %g rad/s, torque %g N*m, seq %u",
                      static_cast<double>(c.position_rad), static_cast<double>(c.velocity_rad_s),
                      static_cast<double>(c.torque_Nm), c.sequence);
        say(buf);
      }
      return st;
    }
    case Service::kTpdo: {
      uint8_t node = 0;
      DecodeStatus st = DecodeStatus::kUnsupported;
      buf[0] = '\0';
      if (info.pdo_number == 1) {
        pdo::MotionFeedback m;
        st = pdo::DecodeMotion(f, &node, &m);
        std::snprintf(buf, sizeof buf, "motion position %g rad, velocity %g rad/s, torque %g N*m, ack %u, status 0x%02x",
                      static_cast<double>(m.position_rad), static_cast<double>(m.velocity_rad_s),
                      static_cast<double>(m.torque_Nm), m.ack_sequence, m.status);
      } else if (info.pdo_number == 2) {
        pdo::ImuFeedback m;
        st = pdo::DecodeImu(f, &node, &m);
        std::snprintf(buf, sizeof buf, "imu accel (%g, %g, %g) m/s^2, gyro (%g, %g, %g) rad/s%s",
                      static_cast<double>(m.accel_m_s2[0]), static_cast<double>(m.accel_m_s2[1]),
                      static_cast<double>(m.accel_m_s2[2]), static_cast<double>(m.gyro_rad_s[0]),
                      static_cast<double>(m.gyro_rad_s[1]), static_cast<double>(m.gyro_rad_s[2]),
                      m.saturated ? ", saturated" : "");
      } else if (info.pdo_number == 3) {
        pdo::PowerFeedback m;
        st = pdo::DecodePower(f, &node, &m);
        std::snprintf(buf, sizeof buf, "power current %g A, bus %g V, winding %g C, board %g C",
                      static_cast<double>(m.motor_current_A), static_cast<double>(m.bus_voltage_V),
                      static_cast<double>(m.winding_temperature_C), static_cast<double>(m.board_temperature_C));
      } else {
        pdo::SpringFeedback m;
        st = pdo::DecodeSpring(f, &node, &m);
        std::snprintf(buf, sizeof buf, "spring deflection %g rad, motor position %g rad, faults 0x%04x, limits 0x%04x",
                      static_cast<double>(m.deflection_rad), static_cast<double>(m.motor_position_rad),
                      m.fault_mask, m.limit_mask);
      }
      if (st == DecodeStatus::kOk) say(buf);
      return st;
    }
    case Service::kSdoRx:
    case Service::kSdoTx: {
      uint8_t node = 0;
      sdo::Message m;
      const auto dir =
          info.service == Service::kSdoRx ? sdo::Direction::kClientToServer : sdo::Direction::kServerToClient;
      const auto st = sdo::Decode(dir, f, &node, &m);
      if (st != DecodeStatus::kOk || text == nullptr) return st;
      static constexpr const char* kNames[] = {"download-initiate", "download-segment", "upload-initiate",
                                               "upload-segment", "abort"};
      say(kNames[static_cast<int>(m.command)]);
      if (m.command == sdo::Command::kAbort) {
        std::snprintf(buf, sizeof buf, " 0x%04x:%u code 0x%08x (%s)", m.index, m.subindex, m.abort_code,
                      std::string(sdo::AbortName(static_cast<sdo::Abort>(m.abort_code))).c_str());
      } else if (m.command == sdo::Command::kDownloadInitiate || m.command == sdo::Command::kUploadInitiate) {
        std::snprintf(buf, sizeof buf, " 0x%04x:%u%s%s", m.index, m.subindex, m.expedited ? " expedited " : "",
                      m.expedited ? ToHex({m.data.data(), m.data_len}).c_str() : "");
      } else {
        std::snprintf(buf, sizeof buf, " toggle %d%s %s", m.toggle ? 1 : 0, m.last ? " last" : "",
                      ToHex({m.data.data(), m.data_len}).c_str());
      }
      say(buf);
      return st;
    }
    case Service::kLssMaster:
    case Service::kLssSlave: {
      lss::Message m;
      const auto st =
          info.service == Service::kLssMaster ? lss::DecodeRequest(f, &m) : lss::DecodeResponse(f, &m);
      if (st == DecodeStatus::kOk && text != nullptr) {
        std::snprintf(buf, sizeof buf, "%s value 0x%08x byte1 %u", std::string(lss::CsName(m.cs)).c_str(), m.value,
                      m.byte1);
        say(buf);
      }
      return st;
    }
    default:
      say("not a frame of the profile");
      return DecodeStatus::kUnsupported;
  }
}

}  // namespace

CanFrameCheck CheckCanFrame(const CanFrame& frame) {
  CanFrameCheck c;
  c.cob = ClassifyCobId(frame.id());
  c.status = Decode(frame, c.cob, nullptr);
  return c;
}

std::string DescribeCanFrame(const CanFrame& frame) {
  const CobIdInfo info = ClassifyCobId(frame.id());
  std::string out(ServiceName(info.service));
  if (info.node_id) out += " node " + std::to_string(info.node_id);
  out += ": ";
  const DecodeStatus st = Decode(frame, info, &out);
  if (st != DecodeStatus::kOk && st != DecodeStatus::kUnsupported) out += DecodeStatusName(st);
  if (st == DecodeStatus::kUnsupported && out.back() == ' ') out += "unsupported";
  return out;
}

}  // namespace snake::protocol
