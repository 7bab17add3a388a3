#include "snake/protocol/sdo.h"

#include <algorithm>
#include <cstring>

#include "snake/common/bytes.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/object_dictionary.h"

namespace snake::protocol::sdo {
namespace {

using canopen::CobId;
using canopen::FunctionCode;

constexpr uint8_t kCsAbort = 4;

uint8_t Bit(bool b, int shift) { return static_cast<uint8_t>(b ? (1u << shift) : 0u); }

bool IsKnownAbort(uint32_t code) {
  switch (static_cast<Abort>(code)) {
    case Abort::kToggleBit: case Abort::kTimeout: case Abort::kInvalidCommand:
    case Abort::kInvalidBlockSize: case Abort::kOutOfMemory: case Abort::kUnsupportedAccess:
    case Abort::kWriteOnly: case Abort::kReadOnly: case Abort::kNoObject: case Abort::kCannotMap:
    case Abort::kParameterIncompatible: case Abort::kHardware: case Abort::kTypeMismatch:
    case Abort::kLengthTooHigh: case Abort::kLengthTooLow: case Abort::kNoSubindex:
    case Abort::kInvalidValue: case Abort::kValueTooHigh: case Abort::kValueTooLow:
    case Abort::kGeneral: case Abort::kCannotStore: case Abort::kLocalControl:
    case Abort::kDeviceState:
      return true;
    case Abort::kNone:
      return false;
  }
  return false;
}

Message AbortMessage(uint16_t index, uint8_t subindex, Abort code) {
  Message m;
  m.command = Command::kAbort;
  m.index = index;
  m.subindex = subindex;
  m.abort_code = static_cast<uint32_t>(code);
  return m;
}

}  // namespace

std::string_view AbortName(Abort a) {
  switch (a) {
    case Abort::kNone: return "no abort";
    case Abort::kToggleBit: return "toggle bit not alternated";
    case Abort::kTimeout: return "SDO protocol timed out";
    case Abort::kInvalidCommand: return "command specifier not valid or unknown";
    case Abort::kInvalidBlockSize: return "invalid block size";
    case Abort::kOutOfMemory: return "out of memory";
    case Abort::kUnsupportedAccess: return "unsupported access to an object";
    case Abort::kWriteOnly: return "attempt to read a write-only object";
    case Abort::kReadOnly: return "attempt to write a read-only object";
    case Abort::kNoObject: return "object does not exist in the object dictionary";
    case Abort::kCannotMap: return "object cannot be mapped to the PDO";
    case Abort::kParameterIncompatible: return "general parameter incompatibility";
    case Abort::kHardware: return "access failed due to a hardware error";
    case Abort::kTypeMismatch: return "data type does not match, length does not match";
    case Abort::kLengthTooHigh: return "data type does not match, length too high";
    case Abort::kLengthTooLow: return "data type does not match, length too low";
    case Abort::kNoSubindex: return "sub-index does not exist";
    case Abort::kInvalidValue: return "invalid value for parameter";
    case Abort::kValueTooHigh: return "value of parameter written too high";
    case Abort::kValueTooLow: return "value of parameter written too low";
    case Abort::kGeneral: return "general error";
    case Abort::kCannotStore: return "data cannot be transferred or stored";
    case Abort::kLocalControl: return "data cannot be transferred because of local control";
    case Abort::kDeviceState: return "data cannot be transferred in the present device state";
  }
  return "unknown abort code";
}

CanFrame Encode(Direction direction, uint8_t node_id, const Message& m) {
  CanFrame f;
  f.can_id = CobId(direction == Direction::kClientToServer ? FunctionCode::kSdoRx
                                                           : FunctionCode::kSdoTx,
                   node_id);
  f.len = 8;
  const bool c2s = direction == Direction::kClientToServer;
  uint8_t& cs = f.data[0];
  const auto put_mux = [&] {
    StoreLe16(&f.data[1], m.index);
    f.data[3] = m.subindex;
  };
  switch (m.command) {
    case Command::kDownloadInitiate:
      if (c2s) {
        cs = static_cast<uint8_t>(0x20 | Bit(m.expedited, 1) | Bit(m.size_indicated, 0));
        put_mux();
        if (m.expedited) {
          const uint8_t len = std::min<uint8_t>(m.data_len, 4);
          if (m.size_indicated) cs = static_cast<uint8_t>(cs | ((4 - len) << 2));
          std::memcpy(&f.data[4], m.data.data(), len);
        } else if (m.size_indicated) {
          StoreLe32(&f.data[4], m.size);
        }
      } else {
        cs = 0x60;
        put_mux();
      }
      break;
    case Command::kDownloadSegment:
      if (c2s) {
        const uint8_t len = std::min<uint8_t>(m.data_len, 7);
        cs = static_cast<uint8_t>(Bit(m.toggle, 4) | ((7 - len) << 1) | Bit(m.last, 0));
        std::memcpy(&f.data[1], m.data.data(), len);
      } else {
        cs = static_cast<uint8_t>(0x20 | Bit(m.toggle, 4));
      }
      break;
    case Command::kUploadInitiate:
      if (c2s) {
        cs = 0x40;
        put_mux();
      } else {
        cs = static_cast<uint8_t>(0x40 | Bit(m.expedited, 1) | Bit(m.size_indicated, 0));
        put_mux();
        if (m.expedited) {
          const uint8_t len = std::min<uint8_t>(m.data_len, 4);
          if (m.size_indicated) cs = static_cast<uint8_t>(cs | ((4 - len) << 2));
          std::memcpy(&f.data[4], m.data.data(), len);
        } else if (m.size_indicated) {
          StoreLe32(&f.data[4], m.size);
        }
      }
      break;
    case Command::kUploadSegment:
      if (c2s) {
        cs = static_cast<uint8_t>(0x60 | Bit(m.toggle, 4));
      } else {
        const uint8_t len = std::min<uint8_t>(m.data_len, 7);
        cs = static_cast<uint8_t>(Bit(m.toggle, 4) | ((7 - len) << 1) | Bit(m.last, 0));
        std::memcpy(&f.data[1], m.data.data(), len);
      }
      break;
    case Command::kAbort:
      cs = kCsAbort << 5;
      put_mux();
      StoreLe32(&f.data[4], m.abort_code);
      break;
  }
  return f;
}

DecodeStatus Decode(Direction direction, const CanFrame& frame, uint8_t* node_id, Message* m) {
  if (frame.extended() || frame.remote()) return DecodeStatus::kWrongId;
  const auto info = canopen::ClassifyCobId(frame.id());
  const bool c2s = direction == Direction::kClientToServer;
  if (info.service != (c2s ? canopen::Service::kSdoRx : canopen::Service::kSdoTx)) {
    return DecodeStatus::kWrongId;
  }
  if (frame.len != 8) return DecodeStatus::kBadLength;
  *node_id = info.node_id;
  *m = Message{};
  const uint8_t cs = frame.data[0];
  const uint8_t ccs = static_cast<uint8_t>(cs >> 5);
  const auto get_mux = [&] {
    m->index = LoadLe16(&frame.data[1]);
    m->subindex = frame.data[3];
  };
  const auto get_initiate = [&] {
    get_mux();
    m->expedited = (cs & 0x02) != 0;
    m->size_indicated = (cs & 0x01) != 0;
    if (m->expedited) {
      m->data_len = m->size_indicated ? static_cast<uint8_t>(4 - ((cs >> 2) & 3)) : 4;
      std::memcpy(m->data.data(), &frame.data[4], 4);
      m->size = m->data_len;
    } else {
      if ((cs & 0x0c) != 0) return false;  // n must be 0 when not expedited
      m->size = m->size_indicated ? LoadLe32(&frame.data[4]) : 0;
    }
    return true;
  };
  const auto get_segment = [&] {
    m->toggle = (cs & 0x10) != 0;
    m->last = (cs & 0x01) != 0;
    m->data_len = static_cast<uint8_t>(7 - ((cs >> 1) & 7));
    std::memcpy(m->data.data(), &frame.data[1], 7);
  };
  if (ccs == kCsAbort) {
    m->command = Command::kAbort;
    get_mux();
    m->abort_code = LoadLe32(&frame.data[4]);
    return DecodeStatus::kOk;
  }
  if (c2s) {
    switch (ccs) {
      case 0: m->command = Command::kDownloadSegment; get_segment(); return DecodeStatus::kOk;
      case 1:
        m->command = Command::kDownloadInitiate;
        if ((cs & 0x10) != 0) return DecodeStatus::kMalformed;
        return get_initiate() ? DecodeStatus::kOk : DecodeStatus::kMalformed;
      case 2:
        m->command = Command::kUploadInitiate;
        if ((cs & 0x1f) != 0) return DecodeStatus::kMalformed;
        get_mux();
        return DecodeStatus::kOk;
      case 3:
        m->command = Command::kUploadSegment;
        if ((cs & 0x0f) != 0) return DecodeStatus::kMalformed;
        m->toggle = (cs & 0x10) != 0;
        return DecodeStatus::kOk;
      case 5: case 6: return DecodeStatus::kUnsupported;  // block download / upload
      default: return DecodeStatus::kMalformed;
    }
  }
  switch (ccs) {
    case 0: m->command = Command::kUploadSegment; get_segment(); return DecodeStatus::kOk;
    case 1:
      m->command = Command::kDownloadSegment;
      if ((cs & 0x0f) != 0) return DecodeStatus::kMalformed;
      m->toggle = (cs & 0x10) != 0;
      return DecodeStatus::kOk;
    case 2:
      m->command = Command::kUploadInitiate;
      if ((cs & 0x10) != 0) return DecodeStatus::kMalformed;
      return get_initiate() ? DecodeStatus::kOk : DecodeStatus::kMalformed;
    case 3:
      m->command = Command::kDownloadInitiate;
      if ((cs & 0x1f) != 0) return DecodeStatus::kMalformed;
      get_mux();
      return DecodeStatus::kOk;
    case 5: case 6: return DecodeStatus::kUnsupported;
    default: return DecodeStatus::kMalformed;
  }
}

// ---------------------------------------------------------------------------------------------
// Server

Server::Server(uint8_t node_id, od::ObjectDictionary* dictionary, Options options)
    : node_id_(node_id), dictionary_(dictionary), options_(options) {}

void Server::Reset() {
  state_ = State::kIdle;
  offset_ = 0;
  size_ = 0;
}

bool Server::SendAbort(uint16_t index, uint8_t subindex, Abort code, CanFrame* reply) {
  Reset();
  ++stats_.aborts_sent;
  *reply = Encode(Direction::kServerToClient, node_id_, AbortMessage(index, subindex, code));
  return true;
}

bool Server::OnFrame(const CanFrame& request, double now_s, CanFrame* reply) {
  if (request.extended() || request.remote() ||
      request.id() != CobId(FunctionCode::kSdoRx, node_id_)) {
    return false;
  }
  ++stats_.requests;
  uint8_t node = 0;
  Message m;
  const DecodeStatus status = Decode(Direction::kClientToServer, request, &node, &m);
  if (status == DecodeStatus::kBadLength) {
    // CiA 301: an SDO frame always has 8 bytes. Answer with the multiplexer we have, if any.
    ++stats_.malformed;
    const uint16_t index = request.len >= 3 ? LoadLe16(&request.data[1]) : 0;
    const uint8_t sub = request.len >= 4 ? request.data[3] : 0;
    return SendAbort(index, sub, Abort::kInvalidCommand, reply);
  }
  if (status != DecodeStatus::kOk) {
    ++stats_.malformed;
    return SendAbort(LoadLe16(&request.data[1]), request.data[3], Abort::kInvalidCommand, reply);
  }

  switch (m.command) {
    case Command::kAbort:
      Reset();  // the client gave up; nothing to answer
      return false;

    case Command::kDownloadInitiate: {
      Reset();
      index_ = m.index;
      subindex_ = m.subindex;
      if (m.expedited) {
        const Abort a = dictionary_->Write(m.index, m.subindex, {m.data.data(), m.data_len});
        if (a != Abort::kNone) return SendAbort(m.index, m.subindex, a, reply);
        Message r;
        r.command = Command::kDownloadInitiate;
        r.index = m.index;
        r.subindex = m.subindex;
        *reply = Encode(Direction::kServerToClient, node_id_, r);
        return true;
      }
      if (m.size_indicated && m.size > kMaxTransferBytes) {
        return SendAbort(m.index, m.subindex, Abort::kOutOfMemory, reply);
      }
      state_ = State::kDownloading;
      size_ = m.size_indicated ? m.size : 0;
      toggle_ = false;
      deadline_s_ = now_s + options_.segment_timeout_s;
      Message r;
      r.command = Command::kDownloadInitiate;
      r.index = m.index;
      r.subindex = m.subindex;
      *reply = Encode(Direction::kServerToClient, node_id_, r);
      return true;
    }

    case Command::kDownloadSegment: {
      if (state_ != State::kDownloading) {
        return SendAbort(index_, subindex_, Abort::kInvalidCommand, reply);
      }
      if (m.toggle != toggle_) return SendAbort(index_, subindex_, Abort::kToggleBit, reply);
      if (offset_ + m.data_len > kMaxTransferBytes) {
        return SendAbort(index_, subindex_, Abort::kOutOfMemory, reply);
      }
      if (size_ != 0 && offset_ + m.data_len > size_) {
        return SendAbort(index_, subindex_, Abort::kLengthTooHigh, reply);
      }
      std::memcpy(&buffer_[offset_], m.data.data(), m.data_len);
      offset_ += m.data_len;
      Message r;
      r.command = Command::kDownloadSegment;
      r.toggle = toggle_;
      toggle_ = !toggle_;
      deadline_s_ = now_s + options_.segment_timeout_s;
      if (m.last) {
        if (size_ != 0 && offset_ != size_) {
          return SendAbort(index_, subindex_, Abort::kLengthTooLow, reply);
        }
        const Abort a = dictionary_->Write(index_, subindex_, {buffer_.data(), offset_});
        if (a != Abort::kNone) return SendAbort(index_, subindex_, a, reply);
        Reset();
      }
      *reply = Encode(Direction::kServerToClient, node_id_, r);
      return true;
    }

    case Command::kUploadInitiate: {
      Reset();
      index_ = m.index;
      subindex_ = m.subindex;
      size_t size = 0;
      const Abort a = dictionary_->Read(m.index, m.subindex, buffer_, &size);
      if (a != Abort::kNone) return SendAbort(m.index, m.subindex, a, reply);
      Message r;
      r.command = Command::kUploadInitiate;
      r.index = m.index;
      r.subindex = m.subindex;
      r.size_indicated = true;
      if (size <= 4 && size > 0) {
        r.expedited = true;
        r.data_len = static_cast<uint8_t>(size);
        std::memcpy(r.data.data(), buffer_.data(), size);
      } else {
        // Segmented (also for empty strings: an expedited transfer cannot carry 0 bytes).
        r.size = static_cast<uint32_t>(size);
        state_ = State::kUploading;
        size_ = size;
        toggle_ = false;
        deadline_s_ = now_s + options_.segment_timeout_s;
      }
      *reply = Encode(Direction::kServerToClient, node_id_, r);
      return true;
    }

    case Command::kUploadSegment: {
      if (state_ != State::kUploading) {
        return SendAbort(index_, subindex_, Abort::kInvalidCommand, reply);
      }
      if (m.toggle != toggle_) return SendAbort(index_, subindex_, Abort::kToggleBit, reply);
      Message r;
      r.command = Command::kUploadSegment;
      r.toggle = toggle_;
      const size_t n = std::min<size_t>(7, size_ - offset_);
      r.data_len = static_cast<uint8_t>(n);
      std::memcpy(r.data.data(), &buffer_[offset_], n);
      offset_ += n;
      r.last = offset_ >= size_;
      toggle_ = !toggle_;
      deadline_s_ = now_s + options_.segment_timeout_s;
      if (r.last) Reset();
      *reply = Encode(Direction::kServerToClient, node_id_, r);
      return true;
    }
  }
  return false;
}

bool Server::Poll(double now_s, CanFrame* reply) {
  if (state_ == State::kIdle || now_s < deadline_s_) return false;
  return SendAbort(index_, subindex_, Abort::kTimeout, reply);
}

// ---------------------------------------------------------------------------------------------
// Client

bool Client::StartUpload(uint8_t node_id, uint16_t index, uint8_t subindex, double now_s,
                         CanFrame* out) {
  if (state_ == State::kBusy) return false;
  state_ = State::kBusy;
  phase_ = Phase::kUploadInitiate;
  node_id_ = node_id;
  index_ = index;
  subindex_ = subindex;
  size_ = 0;
  expected_size_ = 0;
  abort_ = Abort::kNone;
  aborted_by_server_ = false;
  toggle_ = false;
  deadline_s_ = now_s + options_.timeout_s;
  Message m;
  m.command = Command::kUploadInitiate;
  m.index = index;
  m.subindex = subindex;
  *out = Encode(Direction::kClientToServer, node_id, m);
  return true;
}

bool Client::StartDownload(uint8_t node_id, uint16_t index, uint8_t subindex,
                           std::span<const uint8_t> data, double now_s, CanFrame* out) {
  if (state_ == State::kBusy || data.empty() || data.size() > kMaxTransferBytes) return false;
  state_ = State::kBusy;
  node_id_ = node_id;
  index_ = index;
  subindex_ = subindex;
  abort_ = Abort::kNone;
  aborted_by_server_ = false;
  toggle_ = false;
  offset_ = 0;
  size_ = data.size();
  std::memcpy(buffer_.data(), data.data(), data.size());
  deadline_s_ = now_s + options_.timeout_s;
  phase_ = Phase::kDownloadInitiate;
  Message m;
  m.command = Command::kDownloadInitiate;
  m.index = index;
  m.subindex = subindex;
  m.size_indicated = true;
  if (data.size() <= 4) {
    m.expedited = true;
    m.data_len = static_cast<uint8_t>(data.size());
    std::memcpy(m.data.data(), data.data(), data.size());
  } else {
    m.size = static_cast<uint32_t>(data.size());
  }
  *out = Encode(Direction::kClientToServer, node_id, m);
  return true;
}

Client::Step Client::Fail(Abort code, bool send_abort, CanFrame* out) {
  state_ = State::kAborted;
  abort_ = code;
  Step s{false, state_};
  if (send_abort) {
    *out = Encode(Direction::kClientToServer, node_id_, AbortMessage(index_, subindex_, code));
    s.send = true;
  }
  return s;
}

void Client::BuildNextDownloadSegment(CanFrame* out) {
  Message m;
  m.command = Command::kDownloadSegment;
  m.toggle = toggle_;
  const size_t n = std::min<size_t>(7, size_ - offset_);
  m.data_len = static_cast<uint8_t>(n);
  std::memcpy(m.data.data(), &buffer_[offset_], n);
  offset_ += n;
  m.last = offset_ >= size_;
  *out = Encode(Direction::kClientToServer, node_id_, m);
}

Client::Step Client::OnFrame(const CanFrame& frame, double now_s, CanFrame* out) {
  if (state_ != State::kBusy) return {false, state_};
  uint8_t node = 0;
  Message m;
  const DecodeStatus status = Decode(Direction::kServerToClient, frame, &node, &m);
  if (status == DecodeStatus::kWrongId || node != node_id_) return {false, state_};
  if (status != DecodeStatus::kOk) return Fail(Abort::kInvalidCommand, true, out);

  if (m.command == Command::kAbort) {
    if (m.index != index_ || m.subindex != subindex_) return {false, state_};
    aborted_by_server_ = true;
    state_ = State::kAborted;
    abort_ = IsKnownAbort(m.abort_code) ? static_cast<Abort>(m.abort_code) : Abort::kGeneral;
    return {false, state_};
  }
  deadline_s_ = now_s + options_.timeout_s;

  switch (phase_) {
    case Phase::kUploadInitiate: {
      if (m.command != Command::kUploadInitiate) return Fail(Abort::kInvalidCommand, true, out);
      if (m.index != index_ || m.subindex != subindex_) return Fail(Abort::kGeneral, true, out);
      if (m.expedited) {
        size_ = m.data_len;
        std::memcpy(buffer_.data(), m.data.data(), m.data_len);
        state_ = State::kDone;
        return {false, state_};
      }
      expected_size_ = m.size_indicated ? m.size : 0;
      if (expected_size_ > kMaxTransferBytes) return Fail(Abort::kOutOfMemory, true, out);
      phase_ = Phase::kUploadSegment;
      Message r;
      r.command = Command::kUploadSegment;
      r.toggle = toggle_;
      *out = Encode(Direction::kClientToServer, node_id_, r);
      return {true, state_};
    }
    case Phase::kUploadSegment: {
      if (m.command != Command::kUploadSegment) return Fail(Abort::kInvalidCommand, true, out);
      if (m.toggle != toggle_) return Fail(Abort::kToggleBit, true, out);
      if (size_ + m.data_len > kMaxTransferBytes) return Fail(Abort::kOutOfMemory, true, out);
      std::memcpy(&buffer_[size_], m.data.data(), m.data_len);
      size_ += m.data_len;
      toggle_ = !toggle_;
      if (m.last) {
        if (expected_size_ != 0 && size_ != expected_size_) {
          return Fail(Abort::kTypeMismatch, true, out);
        }
        state_ = State::kDone;
        return {false, state_};
      }
      if (expected_size_ != 0 && size_ >= expected_size_) {
        return Fail(Abort::kLengthTooHigh, true, out);
      }
      Message r;
      r.command = Command::kUploadSegment;
      r.toggle = toggle_;
      *out = Encode(Direction::kClientToServer, node_id_, r);
      return {true, state_};
    }
    case Phase::kDownloadInitiate: {
      if (m.command != Command::kDownloadInitiate) return Fail(Abort::kInvalidCommand, true, out);
      if (m.index != index_ || m.subindex != subindex_) return Fail(Abort::kGeneral, true, out);
      if (size_ <= 4) {
        state_ = State::kDone;
        return {false, state_};
      }
      phase_ = Phase::kDownloadSegment;
      BuildNextDownloadSegment(out);
      return {true, state_};
    }
    case Phase::kDownloadSegment: {
      if (m.command != Command::kDownloadSegment) return Fail(Abort::kInvalidCommand, true, out);
      if (m.toggle != toggle_) return Fail(Abort::kToggleBit, true, out);
      toggle_ = !toggle_;
      if (offset_ >= size_) {
        state_ = State::kDone;
        return {false, state_};
      }
      BuildNextDownloadSegment(out);
      return {true, state_};
    }
  }
  return {false, state_};
}

Client::Step Client::Poll(double now_s, CanFrame* out) {
  if (state_ != State::kBusy || now_s < deadline_s_) return {false, state_};
  return Fail(Abort::kTimeout, true, out);
}

}  // namespace snake::protocol::sdo
