#pragma once

#include <string>

#include "snake/protocol/can_frame.h"
#include "snake/protocol/canopen.h"
#include "snake/protocol/status.h"

// Decodes any frame of snaked's CAN profile (protocol/CAN.md): the CiA 301 predefined connection
// set (NMT, SYNC, EMCY, heartbeat, SDO), the fixed PDO mapping and CiA 305 LSS. Used by the
// tools (snake-wire decode-can) and by the emulator's bus monitor, which checks that a capture
// replayed with can-utils' canplayer is made of well-formed frames only. Pure.
namespace snake::protocol {

struct CanFrameCheck {
  canopen::CobIdInfo cob;                   // the service the identifier names
  DecodeStatus status = DecodeStatus::kOk;  // that service's decoder's verdict on the bytes
};

/// The service and the decoder's verdict; allocates nothing. Extended-identifier, RTR and error
/// frames, and identifiers outside the profile (TIME, PDOs 2-4 of the master, unknown
/// identifiers), are kUnsupported.
CanFrameCheck CheckCanFrame(const CanFrame& frame);

/// The same, as one line of text for people: "SDO-rx node 5: upload-initiate 0x1018:1".
std::string DescribeCanFrame(const CanFrame& frame);

}  // namespace snake::protocol
