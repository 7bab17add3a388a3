#!/usr/bin/env bash
# The README's main job, until snaked exists (issue 8): starts the module emulator with a
# 16-module chain on UDP, TCP, a serial pty and the CAN hub, runs the protocol demo, a client
# built from the protocol codecs alone, and the drivers (snake-chain: discovery, physical-order
# numbering, the manifest gate and the cyclic group I/O) against it, stops the emulator, replays
# an emulated log through the estimators, and checks the example missions with snakectl.
#   scripts/demo.sh BUILD_DIR
set -euo pipefail
build="${1:?usage: scripts/demo.sh BUILD_DIR}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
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

echo
echo "== 4. snake-chain: the drivers - discover, number in physical order, check the manifest, run"
echo "==    the group cycle at 500 Hz for 2 s moving joint 5 to -0.4 rad"
manifest="$run/chain-manifest.txt"
rm -f "$manifest"
chain=("$build/drivers/snake-chain" --udp 127.0.0.10-25 --modules 16 --manifest "$manifest")
"${chain[@]}" --accept >/dev/null || status=$?
"${chain[@]}" --cycle-hz 500 --cycle-s 2 --move 5:-0.4 || status=$?
cleanup
trap - EXIT

echo
echo "== 5. the estimators: snake-sim (simulated time) logs a 16-module chain tilted by roll 0.3, pitch"
echo "==    -0.2 rad for 5 s; snake-estimate replays the log through the SSUKF and the hierarchical filter"
cat > "$run/tilt.pb.txt" <<'SCENARIO'
modules: 16
realtime: false
duration_s: 5
truth_period_s: 0.005
world { fixed { roll_rad: 0.3 pitch_rad: -0.2 } }
SCENARIO
"$build/vcan_sim/snake-sim" --scenario "$run/tilt.pb.txt" --truth "$run/truth.csv" --sensor-log "$run/sensors.csv" \
  --status-period 100 >/dev/null 2>&1 || status=$?
truth_rp=$(awk -F, -f "$here/head_roll_pitch.awk" "$run/truth.csv" | awk '{ printf "roll %.4f, pitch %.4f", $1, $2 }')
for filter in ssukf hierarchical; do
  "$build/estimators/snake-estimate" "$run/sensors.csv" --filter "$filter" --out "$run/estimates-$filter.csv" || status=$?
  tail -n 1 "$run/estimates-$filter.csv" | awk -F, -v f="$filter" -v truth="$truth_rp" \
    '{ printf "  %-12s head module at t=%.2f s: roll %.4f, pitch %.4f rad (truth: %s)\n", f, $1, $7, $8, truth }'
done
echo "   (ZYX Euler angles of the head module's own frame, whose z runs along the backbone: they are not"
echo "    the chain's tilt itself; the truth is the emulator's head frame at the same time)"
echo
echo "== 6. the mission language: snakectl check runs the parser and checker the daemon will run before"
echo "==    anything moves, on the example missions and then on a mission with mistakes"
"$build/daemon/snakectl" check "$here"/../missions/*.mission || status=$?
cat > "$run/mistakes.mission" <<'MISSION'
gait slithering amplitude = 2s
wait 5
set amplitude = 3rad over 1s
MISSION
if "$build/daemon/snakectl" check "$run/mistakes.mission"; then
  echo "  snakectl check accepted a mission with mistakes"; status=1
else
  echo "  (exit status $? as documented: the mission has errors and nothing would move)"
fi
echo
echo "snake-sim log (status lines): $run/snake-sim.log"
tail -n 2 "$run/snake-sim.log"
echo
if [ "$status" = 0 ]; then echo "demo: OK"; else echo "demo: FAILED (status $status)"; fi
echo "Not built yet: a pose filter that meets all its accuracy bands (issue 5; ./scripts/setup.sh accuracy) and"
echo "the daemon snaked (8), so the demo mission is checked here but not yet run on the emulated chain."
exit "$status"
