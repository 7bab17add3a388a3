#include "snake/drivers/canopen_master.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace snake::drivers {

namespace canopen = protocol::canopen;
namespace sdo = protocol::sdo;
using protocol::CanFrame;

namespace {

int64_t ToNs(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

void Require(bool ok, const char* option, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("CanopenMaster::Options::") + option + ": " + what);
}

}  // namespace

const char* ToString(CanEvent::Kind kind) {
  switch (kind) {
    case CanEvent::Kind::kBootUp: return "boot_up";
    case CanEvent::Kind::kHeartbeatLost: return "heartbeat_lost";
    case CanEvent::Kind::kHeartbeatResumed: return "heartbeat_resumed";
    case CanEvent::Kind::kNmtState: return "nmt_state";
    case CanEvent::Kind::kEmcy: return "emcy";
    case CanEvent::Kind::kBusState: return "bus_state";
  }
  return "?";
}

std::string Describe(const CanEvent& e) {
  char b[160];
  switch (e.kind) {
    case CanEvent::Kind::kBootUp:
      std::snprintf(b, sizeof b, "node %u: boot-up", e.node_id);
      break;
    case CanEvent::Kind::kHeartbeatLost:
      std::snprintf(b, sizeof b, "node %u: heartbeat lost (module lost)", e.node_id);
      break;
    case CanEvent::Kind::kHeartbeatResumed:
      std::snprintf(b, sizeof b, "node %u: heartbeat resumed (%s)", e.node_id,
                    std::string(canopen::NmtStateName(e.nmt_state)).c_str());
      break;
    case CanEvent::Kind::kNmtState:
      std::snprintf(b, sizeof b, "node %u: NMT state %s", e.node_id,
                    std::string(canopen::NmtStateName(e.nmt_state)).c_str());
      break;
    case CanEvent::Kind::kEmcy:
      if (e.emcy_code == 0) {
        std::snprintf(b, sizeof b, "node %u: EMCY error reset (no fault active)", e.node_id);
      } else {
        std::snprintf(b, sizeof b, "node %u: EMCY %04x %s (register %02x, fault mask %08x)", e.node_id, e.emcy_code,
                      std::string(protocol::FaultName(e.fault)).c_str(), e.error_register, e.fault_mask);
      }
      break;
    case CanEvent::Kind::kBusState:
      std::snprintf(b, sizeof b, "bus: %s -> %s", ToString(e.previous_bus_state), ToString(e.bus_state));
      break;
  }
  return b;
}

std::string SdoResult::Describe(uint8_t node_id, uint16_t index, uint8_t subindex) const {
  char b[160];
  if (ok()) {
    std::snprintf(b, sizeof b, "node %u 0x%04x:%u: ok", node_id, index, subindex);
  } else if (send_failed) {
    std::snprintf(b, sizeof b, "node %u 0x%04x:%u: the bus refused the request (queue full or bus-off)", node_id,
                  index, subindex);
  } else {
    std::snprintf(b, sizeof b, "node %u 0x%04x:%u: abort %08x (%s%s)%s", node_id, index, subindex,
                  static_cast<uint32_t>(abort), std::string(sdo::AbortName(abort)).c_str(),
                  aborted_by_server ? ", from the module" : "",
                  error_frames > 0 ? ", with error frames on the bus" : "");
  }
  return b;
}

CanopenMaster::CanopenMaster(CanBus& bus, TimeSource& time, const Options& options)
    : bus_(bus),
      time_(time),
      options_(options),
      sdo_(sdo::Client::Options{options.sdo_timeout_s}),
      sdo_timeout_s_(options.sdo_timeout_s) {
  Require(options_.sdo_timeout_s > 0, "sdo_timeout_s", "must be positive");
  Require(options_.poll_step_s > 0, "poll_step_s", "must be positive");
  Require(options_.heartbeat_timeout_s > 0, "heartbeat_timeout_s", "must be positive");
  Require(options_.event_capacity > 0, "event_capacity", "must be at least 1");
  Require(options_.rx_batch > 0, "rx_batch", "must be at least 1");
  heartbeat_timeout_ns_ = ToNs(options_.heartbeat_timeout_s);
  poll_step_ns_ = std::max<int64_t>(1, ToNs(options_.poll_step_s));
  events_.resize(options_.event_capacity);
  rx_.resize(options_.rx_batch);
}

void CanopenMaster::set_sdo_timeout(double timeout_s) {
  if (!(timeout_s > 0)) throw std::invalid_argument("CanopenMaster::set_sdo_timeout: the timeout must be positive");
  if (timeout_s == sdo_timeout_s_) return;
  sdo_ = sdo::Client(sdo::Client::Options{timeout_s});  // idle between transfers on this thread
  sdo_timeout_s_ = timeout_s;
}

bool CanopenMaster::SendNmt(canopen::NmtCommand command, uint8_t node_id) {
  return bus_.TrySend(canopen::EncodeNmt(command, node_id));
}

void CanopenMaster::Monitor(uint8_t node_id) {
  if (node_id < canopen::kMinNodeId || node_id > canopen::kMaxNodeId) return;
  CanNodeStatus& n = nodes_[node_id];
  if (!n.monitored) {
    n.monitored = true;
    n.lost = false;
    // The consumer time runs from now, not from a heartbeat long ago.
    n.last_heartbeat_ns = std::max(n.last_heartbeat_ns, time_.NowNs());
  }
}

void CanopenMaster::StopMonitoring(uint8_t node_id) {
  nodes_[node_id & 0x7f].monitored = false;
  nodes_[node_id & 0x7f].lost = false;
}

void CanopenMaster::MonitorOnly(std::span<const uint8_t> node_ids) {
  for (size_t id = 1; id < nodes_.size(); ++id) {
    const bool wanted = std::find(node_ids.begin(), node_ids.end(), static_cast<uint8_t>(id)) != node_ids.end();
    if (wanted) {
      Monitor(static_cast<uint8_t>(id));
    } else {
      StopMonitoring(static_cast<uint8_t>(id));
    }
  }
}

void CanopenMaster::Push(const CanEvent& e) {
  const size_t cap = events_.size();
  if (event_count_ == cap) {
    // Overwrite the oldest: the newest events say what the bus is like now.
    event_head_ = (event_head_ + 1) % cap;
    --event_count_;
    ++events_dropped_;
  }
  events_[(event_head_ + event_count_) % cap] = e;
  ++event_count_;
}

size_t CanopenMaster::TakeEvents(std::span<CanEvent> out) {
  size_t n = 0;
  while (n < out.size() && event_count_ > 0) {
    out[n++] = events_[event_head_];
    event_head_ = (event_head_ + 1) % events_.size();
    --event_count_;
  }
  return n;
}

void CanopenMaster::SetBusState(CanBusState s, int64_t now_ns) {
  if (s == bus_state_) return;
  CanEvent e;
  e.kind = CanEvent::Kind::kBusState;
  e.time_ns = now_ns;
  e.previous_bus_state = bus_state_;
  e.bus_state = s;
  bus_state_ = s;
  Push(e);
}

void CanopenMaster::OnHeartbeat(uint8_t node_id, canopen::NmtState state, int64_t now_ns) {
  CanNodeStatus& n = nodes_[node_id];
  CanEvent e;
  e.node_id = node_id;
  e.time_ns = now_ns;
  e.nmt_state = state;
  if (state == canopen::NmtState::kBootUp) {
    ++n.boot_ups;
    n.fault_mask = 0;  // a restarted module reports its faults afresh
    e.kind = CanEvent::Kind::kBootUp;
    Push(e);
  } else if (n.lost) {
    e.kind = CanEvent::Kind::kHeartbeatResumed;
    Push(e);
  } else if (n.seen && state != n.nmt_state && n.nmt_state != canopen::NmtState::kBootUp) {
    // The first state after a boot-up is expected (pre-operational); later changes are news.
    e.kind = CanEvent::Kind::kNmtState;
    Push(e);
  }
  n.lost = false;
  n.seen = true;
  n.nmt_state = state;
  n.last_heartbeat_ns = now_ns;
  ++n.heartbeats;
}

bool CanopenMaster::HandleFrame(const CanRxFrame& rx) {
  const CanFrame& f = rx.frame;
  const int64_t now_ns = time_.NowNs();
  if (f.error()) {
    // Linux error-frame classes (<linux/can/error.h>); SimCanBus sends the same ones.
    ++error_frames_;
    if (error_state_.OnFrame(f)) SetBusState(error_state_.state(), now_ns);
    return true;
  }
  if (f.extended() || f.remote()) {
    ++unhandled_frames_;
    return false;
  }
  const canopen::CobIdInfo info = canopen::ClassifyCobId(f.id());
  switch (info.service) {
    case canopen::Service::kHeartbeat: {
      uint8_t node = 0;
      canopen::NmtState state{};
      if (canopen::DecodeHeartbeat(f, &node, &state) != protocol::DecodeStatus::kOk) {
        ++unhandled_frames_;
        return true;
      }
      OnHeartbeat(node, state, now_ns);
      return true;
    }
    case canopen::Service::kEmcy: {
      uint8_t node = 0;
      canopen::Emcy emcy;
      if (canopen::DecodeEmcy(f, &node, &emcy) != protocol::DecodeStatus::kOk) {
        ++unhandled_frames_;
        return true;
      }
      CanNodeStatus& n = nodes_[node];
      ++n.emcys;
      CanEvent e;
      e.kind = CanEvent::Kind::kEmcy;
      e.node_id = node;
      e.time_ns = now_ns;
      e.fault = canopen::FaultFromEmcy(emcy);
      e.emcy_code = emcy.error_code;
      e.error_register = emcy.error_register;
      // snaked modules put their whole fault mask in manufacturer bytes 1-4; another vendor's
      // device gives only the fault of this event.
      const bool ours = e.fault != protocol::FaultCode::kNone &&
                        emcy.manufacturer[0] == static_cast<uint8_t>(e.fault);
      uint32_t mask = 0;
      std::memcpy(&mask, &emcy.manufacturer[1], 4);  // little-endian on the wire and on the host
      if (emcy.error_code == 0) {
        mask = 0;
      } else if (!ours) {
        mask = n.fault_mask | protocol::FaultMaskBit(e.fault);
      }
      e.fault_mask = mask;
      n.fault_mask = mask;
      n.last_fault = e.fault;
      Push(e);
      return true;
    }
    case canopen::Service::kSdoTx: {
      if (sdo_.state() == sdo::Client::State::kBusy) {
        CanFrame out;
        const auto step = sdo_.OnFrame(f, static_cast<double>(now_ns) * 1e-9, &out);
        if (step.send && !bus_.TrySend(out)) sdo_send_failed_ = true;
      } else {
        ++unhandled_frames_;  // an answer nobody waits for (late, or another master's)
      }
      return true;
    }
    default:
      ++unhandled_frames_;
      return false;
  }
}

void CanopenMaster::Service(int64_t now_ns) {
  for (size_t id = 1; id < nodes_.size(); ++id) {
    CanNodeStatus& n = nodes_[id];
    if (n.monitored && !n.lost && now_ns - n.last_heartbeat_ns > heartbeat_timeout_ns_) {
      n.lost = true;
      CanEvent e;
      e.kind = CanEvent::Kind::kHeartbeatLost;
      e.node_id = static_cast<uint8_t>(id);
      e.time_ns = now_ns;
      e.nmt_state = n.nmt_state;
      Push(e);
    }
  }
  // The transport's own view of the controller state, when it has one. Only a change is taken,
  // so a transport that never reports a state (the hub) leaves what error frames said.
  const CanBusState s = bus_.stats().state;
  if (s != last_stats_state_) {
    last_stats_state_ = s;
    SetBusState(s, now_ns);
  }
}

bool CanopenMaster::PumpUntil(int64_t deadline_ns, const FrameCallback& on_frame) {
  for (;;) {
    const size_t n = bus_.Poll(rx_);
    for (size_t i = 0; i < n; ++i) {
      HandleFrame(rx_[i]);
      if (on_frame && on_frame(rx_[i])) return true;
    }
    const int64_t now = time_.NowNs();
    Service(now);
    if (now >= deadline_ns) return false;
    if (n < rx_.size()) time_.SleepUntilNs(std::min(deadline_ns, now + poll_step_ns_));
  }
}

SdoResult CanopenMaster::RunTransfer(const CanFrame& first, bool upload, std::span<uint8_t> out) {
  ++sdo_transfers_;
  SdoResult r;
  const uint64_t errors_before = error_frames_;
  sdo_send_failed_ = false;
  if (!bus_.TrySend(first)) {
    sdo_.Cancel();
    r.send_failed = true;
    return r;
  }
  while (sdo_.state() == sdo::Client::State::kBusy) {
    const int64_t now = time_.NowNs();
    PumpUntil(now + poll_step_ns_, [this](const CanRxFrame&) { return sdo_.state() != sdo::Client::State::kBusy; });
    if (sdo_.state() != sdo::Client::State::kBusy) break;
    CanFrame abort_frame;
    const auto step = sdo_.Poll(static_cast<double>(time_.NowNs()) * 1e-9, &abort_frame);
    if (step.send) (void)bus_.TrySend(abort_frame);  // the timeout abort: best effort
    if (sdo_send_failed_) {
      sdo_.Cancel();
      r.send_failed = true;
      break;
    }
  }
  r.error_frames = static_cast<uint32_t>(error_frames_ - errors_before);
  if (r.send_failed) return r;
  if (sdo_.state() == sdo::Client::State::kAborted) {
    r.abort = sdo_.abort_code();
    r.aborted_by_server = sdo_.aborted_by_server();
    return r;
  }
  if (!upload) return r;
  const std::span<const uint8_t> data = sdo_.data();
  if (data.size() > out.size()) {
    r.abort = sdo::Abort::kLengthTooHigh;  // the object is bigger than the caller's buffer
    return r;
  }
  if (!data.empty()) std::memcpy(out.data(), data.data(), data.size());
  r.size = data.size();
  return r;
}

SdoResult CanopenMaster::Upload(uint8_t node_id, uint16_t index, uint8_t subindex, std::span<uint8_t> out) {
  CanFrame first;
  if (!sdo_.StartUpload(node_id, index, subindex, time_.NowS(), &first)) {
    SdoResult r;
    r.abort = sdo::Abort::kGeneral;  // a transfer is in progress (cannot happen on one thread)
    return r;
  }
  return RunTransfer(first, true, out);
}

SdoResult CanopenMaster::Download(uint8_t node_id, uint16_t index, uint8_t subindex, std::span<const uint8_t> data) {
  CanFrame first;
  if (!sdo_.StartDownload(node_id, index, subindex, data, time_.NowS(), &first)) {
    SdoResult r;
    r.abort = data.empty() || data.size() > sdo::kMaxTransferBytes ? sdo::Abort::kLengthTooHigh : sdo::Abort::kGeneral;
    return r;
  }
  return RunTransfer(first, false, {});
}

SdoResult CanopenMaster::ReadUnsigned(uint8_t node_id, uint16_t index, uint8_t subindex, uint32_t* value) {
  std::array<uint8_t, 4> b{};
  SdoResult r = Upload(node_id, index, subindex, b);
  if (!r.ok()) return r;
  if (r.size == 0) {
    r.abort = sdo::Abort::kLengthTooLow;
    return r;
  }
  uint32_t v = 0;
  for (size_t i = r.size; i-- > 0;) v = (v << 8) | b[i];
  *value = v;
  return r;
}

SdoResult CanopenMaster::WriteUnsigned(uint8_t node_id, uint16_t index, uint8_t subindex, uint32_t value,
                                       size_t bytes) {
  std::array<uint8_t, 4> b{};
  bytes = std::clamp<size_t>(bytes, 1, 4);
  for (size_t i = 0; i < bytes; ++i) b[i] = static_cast<uint8_t>(value >> (8 * i));
  return Download(node_id, index, subindex, std::span<const uint8_t>(b.data(), bytes));
}

SdoResult CanopenMaster::ReadString(uint8_t node_id, uint16_t index, uint8_t subindex, std::string* value) {
  std::array<uint8_t, sdo::kMaxTransferBytes> b{};
  SdoResult r = Upload(node_id, index, subindex, b);
  if (r.ok()) value->assign(reinterpret_cast<const char*>(b.data()), r.size);
  return r;
}

}  // namespace snake::drivers
