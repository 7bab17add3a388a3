// CAN decoders and state machines (and CheckCanFrame/DescribeCanFrame over all of them): the input is a sequence of frames (2 bytes id, 1 byte
// length, 8 data bytes, 1 byte time step). Every decoder sees every frame; the SDO server and
// client, the LSS slave and the fastscan master consume them as if they came off the bus.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>

#include "fuzz_check.h"
#include "snake/protocol/can_decode.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/lss.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/protocol/pdo.h"
#include "snake/protocol/sdo.h"

namespace {
using namespace snake::protocol;

void DecodeEverything(const CanFrame& f) {
  uint8_t node = 0;
  canopen::NmtCommand nmt;
  canopen::NmtState state;
  std::optional<uint8_t> counter;
  canopen::Emcy emcy;
  const canopen::CobIdInfo cob = canopen::ClassifyCobId(f.id());
  // The profile-wide check (the emulator's bus monitor) and the tools' description.
  const CanFrameCheck check = CheckCanFrame(f);
  FUZZ_CHECK(check.cob.service == cob.service && check.cob.node_id == cob.node_id);
  FUZZ_CHECK(!DescribeCanFrame(f).empty());
  (void)canopen::DecodeNmt(f, &nmt, &node);
  (void)canopen::DecodeHeartbeat(f, &node, &state);
  (void)canopen::DecodeSync(f, &counter);
  if (canopen::DecodeEmcy(f, &node, &emcy) == DecodeStatus::kOk) (void)canopen::FaultFromEmcy(emcy);
  pdo::CyclicCommand c;
  pdo::MotionFeedback m;
  pdo::ImuFeedback imu;
  pdo::PowerFeedback p;
  pdo::SpringFeedback s;
  (void)pdo::DecodeCommand(f, &node, &c);
  (void)pdo::DecodeMotion(f, &node, &m);
  (void)pdo::DecodeImu(f, &node, &imu);
  (void)pdo::DecodePower(f, &node, &p);
  (void)pdo::DecodeSpring(f, &node, &s);
  sdo::Message sm;
  for (auto d : {sdo::Direction::kClientToServer, sdo::Direction::kServerToClient}) {
    if (sdo::Decode(d, f, &node, &sm) == DecodeStatus::kOk) {
      FUZZ_CHECK(sm.data_len <= 7);
      // Re-encoding a decoded frame gives back a frame that decodes the same way.
      sdo::Message again;
      uint8_t node2 = 0;
      FUZZ_CHECK(sdo::Decode(d, sdo::Encode(d, node, sm), &node2, &again) == DecodeStatus::kOk);
      FUZZ_CHECK(again.command == sm.command && node2 == node);
    }
  }
  lss::Message lm;
  (void)lss::DecodeRequest(f, &lm);
  (void)lss::DecodeResponse(f, &lm);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static od::Store store(od::SnakeModuleEntries());
  sdo::Server server(5, &store);
  sdo::Client client;
  lss::Slave slave({1, 2, 3, 4}, canopen::kUnconfiguredNodeId);
  lss::FastscanMaster master;
  double now = 0;
  CanFrame out;
  master.Start(now, &out);
  constexpr size_t kRecord = 12;
  for (size_t pos = 0; pos + kRecord <= size; pos += kRecord) {
    const uint8_t* r = data + pos;
    CanFrame f;
    f.can_id = static_cast<uint32_t>(r[0] | (r[1] << 8)) & 0x7ff;
    f.len = static_cast<uint8_t>(r[2] % 9);
    std::memcpy(f.data.data(), r + 3, 8);
    now += r[11] * 0.001;
    DecodeEverything(f);
    server.OnFrame(f, now, &out);
    server.Poll(now, &out);
    if (client.state() != sdo::Client::State::kBusy) {
      if (r[11] & 1) {
        client.StartUpload(5, static_cast<uint16_t>(0x2000 | r[4]), r[5], now, &out);
      } else {
        const uint8_t payload[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};
        client.StartDownload(5, od::kModuleInfo, 2, {payload, static_cast<size_t>(1 + r[5] % 9)},
                             now, &out);
      }
    }
    client.OnFrame(f, now, &out);
    client.Poll(now, &out);
    FUZZ_CHECK(client.data().size() <= sdo::kMaxTransferBytes);
    CanFrame reply;
    slave.OnFrame(f, &reply);
    master.OnFrame(f, now, &out);
    master.Poll(now, &out);
  }
  return 0;
}
