#!/usr/bin/python3
"""A CANopen observer written with python-can (Debian's python3-can), a library snaked does not
use: it reads each module's identity object (0x1018, sub 1-4) by expedited SDO upload, then
counts the SYNCs and the listed nodes' TPDO1s for a while, on a live bus that snaked runs.

  python_can_observer.py --interface vcan0 --nodes 1-16 --rate-nodes 1,8,16 --seconds 3

Prints one line per result, for the test to read:
  identity NODE VENDOR PRODUCT REVISION SERIAL   (hex)
  rate NAME HZ                                   (NAME: sync or tpdo1-NODE)
  error TEXT                                     (and exits 1)
"""
import argparse
import struct
import sys
import time

import can


def node_list(text):
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def sdo_upload(bus, node, index, sub, timeout_s=1.0, tries=3):
    """CiA 301 expedited upload: request 0x600+node [0x40 idx_lo idx_hi sub 0 0 0 0], reply
    0x580+node [0x4n idx sub data...]; an abort (0x80) is an error with its code."""
    request = can.Message(arbitration_id=0x600 + node, is_extended_id=False,
                          data=[0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0])
    for _ in range(tries):
        bus.send(request)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = bus.recv(timeout=end - time.monotonic())
            if msg is None or msg.arbitration_id != 0x580 + node or len(msg.data) != 8:
                continue
            if msg.data[1] != (index & 0xFF) or msg.data[2] != index >> 8 or msg.data[3] != sub:
                continue
            cs = msg.data[0]
            if cs == 0x80:
                raise RuntimeError("node %d: SDO abort 0x%08x for 0x%04x:%d" %
                                   (node, struct.unpack_from("<I", msg.data, 4)[0], index, sub))
            if (cs >> 5) != 2 or not cs & 0x02:  # scs 2 (upload initiate), e = 1 (expedited)
                raise RuntimeError("node %d: not an expedited upload reply: %s" % (node, msg.data.hex()))
            size = 4 - ((cs >> 2) & 3) if cs & 0x01 else 4  # s = 1: n bytes unused
            return int.from_bytes(msg.data[4:4 + size], "little")
    raise RuntimeError("node %d: no SDO reply for 0x%04x:%d after %d tries" % (node, index, sub, tries))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--interface", default="vcan0")
    ap.add_argument("--nodes", default="1-16")
    ap.add_argument("--rate-nodes", default="1")
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    nodes = node_list(args.nodes)
    rate_nodes = node_list(args.rate_nodes)
    # Kernel filters: the SDO replies first, then SYNC and the TPDO1s to count (the bus carries
    # every module's four TPDOs each cycle; the filters keep this process's share small).
    sdo_filters = [{"can_id": 0x580 + n, "can_mask": 0x7FF, "extended": False} for n in nodes]
    try:
        with can.Bus(interface="socketcan", channel=args.interface, can_filters=sdo_filters) as bus:
            for n in nodes:
                ident = [sdo_upload(bus, n, 0x1018, sub) for sub in (1, 2, 3, 4)]
                print("identity %d %08x %08x %08x %08x" % (n, *ident), flush=True)
            ids = [0x080] + [0x180 + n for n in rate_nodes]
            bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])
            seen = {i: [] for i in ids}
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                msg = bus.recv(timeout=0.1)
                if msg is not None and msg.arbitration_id in seen:
                    seen[msg.arbitration_id].append(msg.timestamp)  # kernel receive time
            for i in ids:
                t = seen[i]
                hz = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0
                print("rate %s %.2f" % ("sync" if i == 0x080 else "tpdo1-%d" % (i - 0x180), hz), flush=True)
    except (can.CanError, OSError, RuntimeError) as e:
        print("error %s" % e, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
