#!/usr/bin/env bash
# The README's main job, until snaked exists (issue 8): starts the module emulator with a
# 16-module chain on UDP, TCP, a serial pty and the CAN hub, runs the protocol demo and then a
# client built from the protocol codecs alone against the emulator, and stops the emulator.
#   scripts/demo.sh BUILD_DIR
set -euo pipefail
build="${1:?usage: scripts/demo.sh BUILD_DIR}"
run="$build/demo-run"
mkdir -p "$run"
rm -f "$run/snake.tty" "$run/can.sock"

echo "== snaked demo: the daemon is not built yet; this runs the parts that exist."
echo "== 1. snake-wire demo: the protocol layer on its own"
"$build/protocol/snake-wire" demo

echo
echo "== 2. snake-sim: 16 emulated SEA Snake modules (UDP 127.0.0.10+, TCP, serial pty, CAN hub)"
"$build/vcan_sim/snake-sim" --modules 16 --udp --tcp --serial "$run/snake.tty" \
  --can-hub "$run/can.sock" --status-period 5 2> "$run/snake-sim.log" &
sim=$!
cleanup() { kill -TERM "$sim" 2>/dev/null || true; wait "$sim" 2>/dev/null || true; }
trap cleanup EXIT
for _ in $(seq 1 100); do
  if [ -e "$run/snake.tty" ] && [ -S "$run/can.sock" ]; then break; fi
  if ! kill -0 "$sim" 2>/dev/null; then
    echo "snake-sim exited early:"; cat "$run/snake-sim.log"; exit 1
  fi
  sleep 0.05
done
sleep 0.5  # let the serial links announce the neighbours
head -n 1 "$run/snake-sim.log"

echo
echo "== 3. snake-probe: a client built from the protocol codecs alone, on every transport"
status=0
"$build/vcan_sim/snake-probe" --modules 16 --serial "$run/snake.tty" --can-hub "$run/can.sock" || status=$?
cleanup
trap - EXIT
echo
echo "snake-sim log (status lines): $run/snake-sim.log"
tail -n 2 "$run/snake-sim.log"
echo
echo "Not built yet: the drivers (issue 4), estimators (5), gaits (6), the mission language (7) and"
echo "the daemon snaked (8). When snaked exists, this command starts it on the emulated chain."
exit "$status"
