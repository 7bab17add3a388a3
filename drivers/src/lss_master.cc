#include "snake/drivers/lss_master.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace snake::drivers {

namespace lss = protocol::lss;
using protocol::CanFrame;

const char* ToString(LssMaster::Status status) {
  switch (status) {
    case LssMaster::Status::kOk: return "ok";
    case LssMaster::Status::kTimeout: return "no answer";
    case LssMaster::Status::kRefused: return "refused";
    case LssMaster::Status::kSendFailed: return "send failed";
  }
  return "?";
}

LssMaster::LssMaster(CanopenMaster& master, const Options& options) : master_(master), options_(options) {
  if (!(options_.response_timeout_s > 0)) {
    throw std::invalid_argument("LssMaster::Options::response_timeout_s: must be positive");
  }
  if (!(options_.fastscan_window_s > 0)) {
    throw std::invalid_argument("LssMaster::Options::fastscan_window_s: must be positive");
  }
}

bool LssMaster::Send(const CanFrame& f) {
  ++requests_;
  return master_.bus().TrySend(f);
}

bool LssMaster::SwitchGlobal(lss::Mode mode) { return Send(lss::SwitchGlobal(mode)); }

LssMaster::Reply LssMaster::Confirmed(const CanFrame& request, lss::Cs answer, lss::Message* response) {
  Reply r;
  if (!Send(request)) {
    r.status = Status::kSendFailed;
    return r;
  }
  TimeSource& time = master_.time();
  const int64_t deadline = time.NowNs() + static_cast<int64_t>(std::llround(options_.response_timeout_s * 1e9));
  lss::Message m;
  const bool answered = master_.PumpUntil(deadline, [&](const CanRxFrame& rx) {
    return lss::DecodeResponse(rx.frame, &m) == protocol::DecodeStatus::kOk && m.cs == answer;
  });
  if (!answered) return r;  // kTimeout
  if (response != nullptr) *response = m;
  r.error = m.byte1;
  r.specific_error = m.byte2;
  // Configure and store answer with an error code in byte 1; the others carry data there.
  const bool has_error_code = answer == lss::Cs::kConfigureNodeId || answer == lss::Cs::kStoreConfiguration ||
                              answer == lss::Cs::kConfigureBitTiming;
  r.status = has_error_code && m.byte1 != 0 ? Status::kRefused : Status::kOk;
  return r;
}

LssMaster::FastscanResult LssMaster::Fastscan(bool use_known) {
  lss::FastscanMaster::Options fo;
  fo.response_timeout_s = options_.fastscan_window_s;
  if (use_known) fo.known = options_.known;
  lss::FastscanMaster scan(fo);
  TimeSource& time = master_.time();
  FastscanResult result;
  CanFrame out;
  lss::FastscanMaster::Step step = scan.Start(time.NowS(), &out);
  const int64_t window_ns = static_cast<int64_t>(std::llround(options_.fastscan_window_s * 1e9));
  while (step.result == lss::FastscanMaster::Result::kRunning) {
    if (step.send) {
      if (!Send(out)) {
        result.send_failed = true;
        result.result = lss::FastscanMaster::Result::kMismatch;
        result.requests = scan.requests_sent();
        return result;
      }
    }
    // The whole window, feeding every LSS answer; the state machine decides when it is over.
    master_.PumpUntil(time.NowNs() + window_ns, [&](const CanRxFrame& rx) {
      if (rx.frame.id() == protocol::canopen::kLssSlaveToMasterId) scan.OnFrame(rx.frame, time.NowS(), &out);
      return false;
    });
    step = scan.Poll(time.NowS(), &out);
    // Rounding can leave the window a hair short of the machine's deadline: wait it out.
    while (step.result == lss::FastscanMaster::Result::kRunning && !step.send) {
      master_.PumpUntil(time.NowNs() + std::max<int64_t>(1000, window_ns / 100));
      step = scan.Poll(time.NowS(), &out);
    }
  }
  result.result = step.result;
  result.identity = scan.identity();
  result.requests = scan.requests_sent();
  return result;
}

LssMaster::Reply LssMaster::SwitchSelective(const lss::Identity& identity) {
  const std::array<CanFrame, 4> frames = lss::SwitchSelective(identity);
  for (int i = 0; i < 3; ++i) {
    if (!Send(frames[static_cast<size_t>(i)])) return Reply{Status::kSendFailed, 0, 0};
  }
  return Confirmed(frames[3], lss::Cs::kSwitchSelectiveResponse, nullptr);
}

LssMaster::Reply LssMaster::ConfigureNodeId(uint8_t node_id) {
  return Confirmed(lss::ConfigureNodeId(node_id), lss::Cs::kConfigureNodeId, nullptr);
}

LssMaster::Reply LssMaster::StoreConfiguration() {
  return Confirmed(lss::StoreConfiguration(), lss::Cs::kStoreConfiguration, nullptr);
}

LssMaster::Reply LssMaster::InquireIdentity(lss::Identity* identity) {
  const lss::Cs which[4] = {lss::Cs::kInquireVendor, lss::Cs::kInquireProduct, lss::Cs::kInquireRevision,
                            lss::Cs::kInquireSerial};
  lss::Identity id;
  for (int i = 0; i < 4; ++i) {
    lss::Message m;
    const Reply r = Confirmed(lss::Inquire(which[i]), which[i], &m);
    if (!r.ok()) return r;
    id.set_word(i, m.value);
  }
  *identity = id;
  return Reply{Status::kOk, 0, 0};
}

LssMaster::Reply LssMaster::InquireNodeId(uint8_t* node_id) {
  lss::Message m;
  const Reply r = Confirmed(lss::Inquire(lss::Cs::kInquireNodeId), lss::Cs::kInquireNodeId, &m);
  if (r.ok()) *node_id = static_cast<uint8_t>(m.value);
  return r;
}

}  // namespace snake::drivers
