#pragma once

#include <cstdint>

#include "snake/protocol/can_frame.h"

namespace snake::protocol {

// Bit-level timing of classic CAN (ISO 11898-1) frames, used for bus budgets and by the
// emulator's bus model. Counts include the 3-bit intermission, so frames_per_s = bitrate / bits.
//
// Standard data frame: SOF 1, ID 11, RTR 1, IDE 1, r0 1, DLC 4, data 8n, CRC 15 = 34 + 8n bits
// subject to stuffing, then CRC delimiter 1, ACK 2, EOF 7, IFS 3 = 13 fixed bits.
// Extended: SOF 1, ID 11, SRR 1, IDE 1, ID 18, RTR 1, r1 1, r0 1, DLC 4, data, CRC 15 = 54 + 8n.
// Worst-case stuffing inserts one bit after every 4 of the stuffed region after the first:
// floor((L - 1) / 4) stuff bits for a stuffed length L.

/// Bits of a frame with `data_bytes` (0..8) data bytes under worst-case bit stuffing.
int WorstCaseFrameBits(int data_bytes, bool extended);

/// Bits of a frame with no stuffing at all (the lower bound).
int UnstuffedFrameBits(int data_bytes, bool extended);

/// Exact bits of this frame: builds the frame's bit stream (including its CRC-15) and counts
/// the stuff bits the transmitter would insert. Remote frames carry no data bits.
int ExactFrameBits(const CanFrame& frame);

/// The CAN CRC-15 (polynomial 0x4599) over the first `num_bits` bits of `bits` (one bit per byte).
uint16_t CanCrc15(const uint8_t* bits, int num_bits);

}  // namespace snake::protocol
