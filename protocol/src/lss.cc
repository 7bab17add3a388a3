#include "snake/protocol/lss.h"

#include "snake/common/bytes.h"
#include "snake/protocol/canopen.h"

namespace snake::protocol::lss {
namespace {

using canopen::kLssMasterToSlaveId;
using canopen::kLssSlaveToMasterId;

bool IsKnownCs(uint8_t cs) {
  switch (cs) {
    case 0x04: case 0x11: case 0x13: case 0x15: case 0x17: case 0x40: case 0x41: case 0x42:
    case 0x43: case 0x44: case 0x4c: case 0x4f: case 0x50: case 0x51: case 0x5a: case 0x5b:
    case 0x5c: case 0x5d: case 0x5e:
      return true;
    default:
      return false;
  }
}

CanFrame Blank(uint32_t id, Cs cs) {
  CanFrame f;
  f.can_id = id;
  f.len = 8;
  f.data[0] = static_cast<uint8_t>(cs);
  return f;
}

void Fill(const Message& m, CanFrame* f) {
  switch (m.cs) {
    case Cs::kSwitchGlobal:
    case Cs::kConfigureNodeId:
    case Cs::kStoreConfiguration:
      f->data[1] = m.byte1;
      f->data[2] = m.byte2;
      break;
    case Cs::kConfigureBitTiming:
      f->data[1] = m.byte1;
      f->data[2] = m.byte2;
      break;
    case Cs::kActivateBitTiming:
      StoreLe16(&f->data[1], m.switch_delay_ms);
      break;
    case Cs::kSwitchSelectiveVendor: case Cs::kSwitchSelectiveProduct:
    case Cs::kSwitchSelectiveRevision: case Cs::kSwitchSelectiveSerial:
    case Cs::kInquireVendor: case Cs::kInquireProduct: case Cs::kInquireRevision:
    case Cs::kInquireSerial:
      StoreLe32(&f->data[1], m.value);
      break;
    case Cs::kInquireNodeId:
      f->data[1] = static_cast<uint8_t>(m.value);
      break;
    case Cs::kFastscan:
      StoreLe32(&f->data[1], m.value);
      f->data[5] = m.bit_checked;
      f->data[6] = m.lss_sub;
      f->data[7] = m.lss_next;
      break;
    case Cs::kSwitchSelectiveResponse: case Cs::kIdentifyNonConfigured:
    case Cs::kIdentifySlaveResponse: case Cs::kIdentifyNonConfiguredResponse:
      break;
  }
}

DecodeStatus Parse(const CanFrame& frame, uint32_t expected_id, Message* m) {
  if (frame.extended() || frame.remote() || frame.id() != expected_id) return DecodeStatus::kWrongId;
  if (frame.len != 8) return DecodeStatus::kBadLength;
  const uint8_t cs = frame.data[0];
  if (!IsKnownCs(cs)) return DecodeStatus::kUnsupported;
  *m = Message{};
  m->cs = static_cast<Cs>(cs);
  switch (m->cs) {
    case Cs::kSwitchGlobal:
    case Cs::kConfigureNodeId:
    case Cs::kStoreConfiguration:
    case Cs::kConfigureBitTiming:
      m->byte1 = frame.data[1];
      m->byte2 = frame.data[2];
      break;
    case Cs::kActivateBitTiming:
      m->switch_delay_ms = LoadLe16(&frame.data[1]);
      break;
    case Cs::kSwitchSelectiveVendor: case Cs::kSwitchSelectiveProduct:
    case Cs::kSwitchSelectiveRevision: case Cs::kSwitchSelectiveSerial:
    case Cs::kInquireVendor: case Cs::kInquireProduct: case Cs::kInquireRevision:
    case Cs::kInquireSerial:
      m->value = LoadLe32(&frame.data[1]);
      break;
    case Cs::kInquireNodeId:
      m->value = frame.data[1];
      break;
    case Cs::kFastscan:
      m->value = LoadLe32(&frame.data[1]);
      m->bit_checked = frame.data[5];
      m->lss_sub = frame.data[6];
      m->lss_next = frame.data[7];
      if (!(m->bit_checked <= 31 || m->bit_checked == kFastscanReset) || m->lss_sub > 3 ||
          m->lss_next > 3) {
        return DecodeStatus::kOutOfRange;
      }
      break;
    case Cs::kSwitchSelectiveResponse: case Cs::kIdentifyNonConfigured:
    case Cs::kIdentifySlaveResponse: case Cs::kIdentifyNonConfiguredResponse:
      break;
  }
  return DecodeStatus::kOk;
}

}  // namespace

uint32_t Identity::word(int i) const {
  switch (i) {
    case 0: return vendor_id;
    case 1: return product_code;
    case 2: return revision;
    default: return serial;
  }
}

void Identity::set_word(int i, uint32_t v) {
  switch (i) {
    case 0: vendor_id = v; break;
    case 1: product_code = v; break;
    case 2: revision = v; break;
    default: serial = v; break;
  }
}

std::string_view CsName(Cs cs) {
  switch (cs) {
    case Cs::kSwitchGlobal: return "switch-state-global";
    case Cs::kConfigureNodeId: return "configure-node-id";
    case Cs::kConfigureBitTiming: return "configure-bit-timing";
    case Cs::kActivateBitTiming: return "activate-bit-timing";
    case Cs::kStoreConfiguration: return "store-configuration";
    case Cs::kSwitchSelectiveVendor: return "switch-selective-vendor";
    case Cs::kSwitchSelectiveProduct: return "switch-selective-product";
    case Cs::kSwitchSelectiveRevision: return "switch-selective-revision";
    case Cs::kSwitchSelectiveSerial: return "switch-selective-serial";
    case Cs::kSwitchSelectiveResponse: return "switch-selective-response";
    case Cs::kIdentifyNonConfigured: return "identify-non-configured";
    case Cs::kIdentifySlaveResponse: return "identify-slave";
    case Cs::kIdentifyNonConfiguredResponse: return "identify-non-configured-response";
    case Cs::kFastscan: return "fastscan";
    case Cs::kInquireVendor: return "inquire-vendor";
    case Cs::kInquireProduct: return "inquire-product";
    case Cs::kInquireRevision: return "inquire-revision";
    case Cs::kInquireSerial: return "inquire-serial";
    case Cs::kInquireNodeId: return "inquire-node-id";
  }
  return "unknown";
}

CanFrame EncodeRequest(const Message& m) {
  CanFrame f = Blank(kLssMasterToSlaveId, m.cs);
  Fill(m, &f);
  return f;
}

CanFrame EncodeResponse(const Message& m) {
  CanFrame f = Blank(kLssSlaveToMasterId, m.cs);
  Fill(m, &f);
  return f;
}

DecodeStatus DecodeRequest(const CanFrame& frame, Message* m) {
  return Parse(frame, kLssMasterToSlaveId, m);
}

DecodeStatus DecodeResponse(const CanFrame& frame, Message* m) {
  return Parse(frame, kLssSlaveToMasterId, m);
}

CanFrame SwitchGlobal(Mode mode) {
  Message m;
  m.cs = Cs::kSwitchGlobal;
  m.byte1 = static_cast<uint8_t>(mode);
  return EncodeRequest(m);
}

std::array<CanFrame, 4> SwitchSelective(const Identity& identity) {
  std::array<CanFrame, 4> frames;
  for (int i = 0; i < 4; ++i) {
    Message m;
    m.cs = static_cast<Cs>(static_cast<uint8_t>(Cs::kSwitchSelectiveVendor) + i);
    m.value = identity.word(i);
    frames[static_cast<size_t>(i)] = EncodeRequest(m);
  }
  return frames;
}

CanFrame ConfigureNodeId(uint8_t node_id) {
  Message m;
  m.cs = Cs::kConfigureNodeId;
  m.byte1 = node_id;
  return EncodeRequest(m);
}

CanFrame StoreConfiguration() {
  Message m;
  m.cs = Cs::kStoreConfiguration;
  return EncodeRequest(m);
}

CanFrame Inquire(Cs which) {
  Message m;
  m.cs = which;
  return EncodeRequest(m);
}

CanFrame Fastscan(uint32_t id_number, uint8_t bit_checked, uint8_t lss_sub, uint8_t lss_next) {
  Message m;
  m.cs = Cs::kFastscan;
  m.value = id_number;
  m.bit_checked = bit_checked;
  m.lss_sub = lss_sub;
  m.lss_next = lss_next;
  return EncodeRequest(m);
}

// ---------------------------------------------------------------------------------------------
// Slave

Slave::Slave(const Identity& identity, uint8_t node_id, Options options)
    : identity_(identity),
      options_(options),
      active_node_id_(node_id),
      pending_node_id_(node_id),
      stored_node_id_(node_id) {}

void Slave::PowerCycle() {
  mode_ = Mode::kWaiting;
  pending_node_id_ = stored_node_id_;
  active_node_id_ = stored_node_id_;
  selective_progress_ = 0;
  fastscan_pos_ = 0;
}

bool Slave::OnFrame(const CanFrame& request, CanFrame* reply) {
  Message m;
  if (DecodeRequest(request, &m) != DecodeStatus::kOk) return false;
  Message r;
  r.cs = m.cs;
  const bool configuring = mode_ == Mode::kConfiguration;
  switch (m.cs) {
    case Cs::kSwitchGlobal:
      if (m.byte1 == static_cast<uint8_t>(Mode::kWaiting)) {
        mode_ = Mode::kWaiting;
      } else if (m.byte1 == static_cast<uint8_t>(Mode::kConfiguration)) {
        mode_ = Mode::kConfiguration;
      }
      selective_progress_ = 0;
      return false;  // no response (CiA 305)

    case Cs::kSwitchSelectiveVendor: case Cs::kSwitchSelectiveProduct:
    case Cs::kSwitchSelectiveRevision: case Cs::kSwitchSelectiveSerial: {
      const int word = static_cast<uint8_t>(m.cs) - static_cast<uint8_t>(Cs::kSwitchSelectiveVendor);
      if (mode_ != Mode::kWaiting) return false;
      if (word != selective_progress_ || m.value != identity_.word(word)) {
        selective_progress_ = (word == 0 && m.value == identity_.vendor_id) ? 1 : 0;
        return false;
      }
      ++selective_progress_;
      if (selective_progress_ < 4) return false;
      selective_progress_ = 0;
      mode_ = Mode::kConfiguration;
      r.cs = Cs::kSwitchSelectiveResponse;
      *reply = EncodeResponse(r);
      return true;
    }

    case Cs::kConfigureNodeId:
      if (!configuring) return false;
      if ((m.byte1 >= canopen::kMinNodeId && m.byte1 <= canopen::kMaxNodeId) ||
          m.byte1 == canopen::kUnconfiguredNodeId) {
        pending_node_id_ = m.byte1;
        r.byte1 = 0;  // success
      } else {
        r.byte1 = 1;  // node-ID out of range
      }
      *reply = EncodeResponse(r);
      return true;

    case Cs::kConfigureBitTiming:
      if (!configuring) return false;
      r.byte1 = 1;  // bit timing not supported: the chain runs at the configured bitrate
      *reply = EncodeResponse(r);
      return true;

    case Cs::kActivateBitTiming:
      return false;

    case Cs::kStoreConfiguration:
      if (!configuring) return false;
      if (options_.can_store) {
        stored_node_id_ = pending_node_id_;
        ++store_count_;
        r.byte1 = 0;
      } else {
        r.byte1 = 1;  // store not supported
      }
      *reply = EncodeResponse(r);
      return true;

    case Cs::kInquireVendor: case Cs::kInquireProduct: case Cs::kInquireRevision:
    case Cs::kInquireSerial:
      if (!configuring) return false;
      r.value = identity_.word(static_cast<uint8_t>(m.cs) - static_cast<uint8_t>(Cs::kInquireVendor));
      *reply = EncodeResponse(r);
      return true;

    case Cs::kInquireNodeId:
      if (!configuring) return false;
      r.value = active_node_id_;
      *reply = EncodeResponse(r);
      return true;

    case Cs::kIdentifyNonConfigured:
      if (pending_node_id_ != canopen::kUnconfiguredNodeId) return false;
      r.cs = Cs::kIdentifyNonConfiguredResponse;
      *reply = EncodeResponse(r);
      return true;

    case Cs::kFastscan: {
      if (mode_ != Mode::kWaiting) return false;
      if (pending_node_id_ != options_.fastscan_node_id) return false;
      bool ack = false;
      if (m.bit_checked == kFastscanReset) {
        fastscan_pos_ = 0;
        ack = true;
      } else if (m.lss_sub == fastscan_pos_) {
        const uint32_t mine = identity_.word(m.lss_sub);
        if (m.bit_checked == 0) {
          if (mine == m.value) {
            ack = true;
            fastscan_pos_ = m.lss_next;
            if (m.lss_next < m.lss_sub) mode_ = Mode::kConfiguration;  // complete match
          }
        } else if (((mine ^ m.value) >> m.bit_checked) == 0) {
          ack = true;
        }
      }
      if (!ack) return false;
      r.cs = Cs::kIdentifySlaveResponse;
      *reply = EncodeResponse(r);
      return true;
    }

    case Cs::kSwitchSelectiveResponse: case Cs::kIdentifySlaveResponse:
    case Cs::kIdentifyNonConfiguredResponse:
      return false;  // responses are never requests
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// Fastscan master

FastscanMaster::Step FastscanMaster::Start(double now_s, CanFrame* out) {
  phase_ = Phase::kReset;
  id_ = Identity{};
  sub_ = 0;
  bit_ = 31;
  requests_ = 0;
  return SendCurrent(now_s, out);
}

FastscanMaster::Step FastscanMaster::SendCurrent(double now_s, CanFrame* out) {
  answered_ = false;
  deadline_s_ = now_s + options_.response_timeout_s;
  ++requests_;
  const auto sub = static_cast<uint8_t>(sub_);
  switch (phase_) {
    case Phase::kReset:
      *out = Fastscan(0, kFastscanReset, 0, 0);
      break;
    case Phase::kScanBit: {
      // Bits above bit_ are known; bit_ is tested as 0; lower bits are not compared.
      const uint32_t tested = id_.word(sub_) & ~((uint32_t{1} << bit_) | ((uint32_t{1} << bit_) - 1));
      *out = Fastscan(tested, static_cast<uint8_t>(bit_), sub, sub);
      break;
    }
    case Phase::kVerify:
      *out = Fastscan(id_.word(sub_), 0, sub, static_cast<uint8_t>((sub_ + 1) % 4));
      break;
    case Phase::kIdle:
    case Phase::kDone:
      return {false, Result::kRunning};
  }
  return {true, Result::kRunning};
}

FastscanMaster::Step FastscanMaster::OnFrame(const CanFrame& frame, double now_s, CanFrame* out) {
  (void)now_s;
  (void)out;
  if (phase_ == Phase::kIdle || phase_ == Phase::kDone) return {false, Result::kRunning};
  Message m;
  if (DecodeResponse(frame, &m) == DecodeStatus::kOk && m.cs == Cs::kIdentifySlaveResponse) {
    answered_ = true;
  }
  // Waits for the full response window even after an answer: other slaves may still answer
  // this request, and a late answer must not be taken for the next one (CANopenNode does the
  // same; see CANopenNode #597 on fastscan going "too fast").
  return {false, Result::kRunning};
}

FastscanMaster::Step FastscanMaster::Poll(double now_s, CanFrame* out) {
  if (phase_ == Phase::kIdle || phase_ == Phase::kDone) return {false, Result::kRunning};
  if (now_s < deadline_s_) return {false, Result::kRunning};
  return Advance(answered_, now_s, out);
}

FastscanMaster::Step FastscanMaster::Advance(bool answered, double now_s, CanFrame* out) {
  const auto begin_word = [&]() -> Step {
    if (options_.known[static_cast<size_t>(sub_)]) {
      id_.set_word(sub_, *options_.known[static_cast<size_t>(sub_)]);
      phase_ = Phase::kVerify;
    } else {
      id_.set_word(sub_, 0);
      bit_ = 31;
      phase_ = Phase::kScanBit;
    }
    return SendCurrent(now_s, out);
  };
  switch (phase_) {
    case Phase::kReset:
      if (!answered) {
        phase_ = Phase::kDone;
        return {false, Result::kNoSlave};
      }
      sub_ = 0;
      return begin_word();
    case Phase::kScanBit:
      if (!answered) id_.set_word(sub_, id_.word(sub_) | (uint32_t{1} << bit_));
      if (bit_ == 0) {
        phase_ = Phase::kVerify;
        return SendCurrent(now_s, out);
      }
      --bit_;
      return SendCurrent(now_s, out);
    case Phase::kVerify:
      if (!answered) {
        phase_ = Phase::kDone;
        return {false, Result::kMismatch};
      }
      if (++sub_ == 4) {
        phase_ = Phase::kDone;
        return {false, Result::kFound};
      }
      return begin_word();
    case Phase::kIdle:
    case Phase::kDone:
      break;
  }
  return {false, Result::kRunning};
}

}  // namespace snake::protocol::lss
