#!/usr/bin/env bash
# The README's main job: snaked with an emulated 16-module SEA Snake chain and the demo mission.
#   1. snakectl check: the example missions through the parser and checker snaked runs;
#   2. snaked --config daemon/config/demo.conf: the emulator in the daemon's process, served
#      over UDP on loopback, discovered and numbered in physical order like hardware; the
#      control loop at 500 Hz with the pose filter, the gaits and curvature compliance; the
#      demo mission (slithering, sidewinding, pole climbing on an emulated pole);
#   3. meanwhile snakectl asks the running daemon for its status over the CLI socket;
#   4. snaked's summary: modules found, loop timing, estimator health, where the log is.
#   scripts/demo.sh BUILD_DIR
set -euo pipefail
build="${1:?usage: scripts/demo.sh BUILD_DIR}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$here/.."
run="$build/demo-run"
rm -rf "$run"
mkdir -p "$run"
run="$(cd "$run" && pwd)"
snakectl="$build/daemon/snakectl"
[ "${build:0:1}" = / ] || snakectl="$root/$snakectl"
snaked="$build/daemon/snaked"
[ "${build:0:1}" = / ] || snaked="$root/$snaked"

echo "== 1. snakectl check: the missions through the parser and checker snaked runs before anything moves"
"$snakectl" check "$root"/missions/*.mission
cat > "$run/mistakes.mission" <<'MISSION'
mission "mistakes" timeout 1min
gait slithering amplitude = 2s
wait until module[3].temprature > 60degC timeout 5s else abort "too hot"
MISSION
echo "   and a mission with mistakes (snakectl exits 65 and names each one):"
if "$snakectl" check "$run/mistakes.mission"; then
  echo "   snakectl check accepted a mission with mistakes"; exit 1
fi

echo
echo "== 2. snaked: emulated 16-module chain over UDP, 500 Hz loop, the demo mission (about 25 s)"
export STATE_DIRECTORY="$run/state" RUNTIME_DIRECTORY="$run/run"
cd "$root"
# The socket's group: the daemon's own (the 'snaked' group exists only once systemd/ is installed).
printf 'cli { group: "" }\n' | cat daemon/config/demo.conf - > "$run/demo.conf"
"$snaked" --config "$run/demo.conf" --mission missions/demo.mission --exit-after-mission &
daemon=$!
trap 'kill -TERM "$daemon" 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do
  [ -S "$run/run/snaked.sock" ] && break
  sleep 0.1
done
sleep 8
echo
echo "== 3. snakectl status, while the mission runs"
"$snakectl" --socket "$run/run/snaked.sock" status || true
echo
status=0
wait "$daemon" || status=$?
trap - EXIT
echo "== 4. the telemetry log: $run/state/log/telemetry.sqlite (snakectl log export --csv TABLE while snaked runs)"
if [ "$status" -ne 0 ]; then echo "snaked exited with status $status"; fi
exit "$status"
