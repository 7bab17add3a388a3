#!/usr/bin/env bash
# snaked end to end: snake-sim in its own process (MODULES modules over UDP on loopback, the
# pole world of missions/demo.scenario), snaked at RATE Hz discovering it like hardware, with
# the SSUKF pose filter and pole climbing under curvature compliance for DURATION seconds.
# Prints snaked's summary: the loop's period error p50/p99/max and overruns, the command to
# feedback round trip, the feedback missed, and snaked's own CPU.
#   bench/snaked_e2e.sh BUILD_DIR [RATE_HZ=500] [DURATION_S=60] [MODULES=16]
# BUSY_POLL=1 makes snake-sim's I/O thread spin and snaked spin while collecting feedback
# (udp.busy_poll): answers in microseconds on VMs whose idle CPUs wake slowly; costs CPU.
# LOSS_CYCLES=N sets safety.module_loss_cycles (default 10: a module silent for 10 cycles is lost).
# TRANSPORT=tcp: snaked reaches the modules over TCP, a stream per module (tcp { addresses }),
# instead of UDP (the default); BUSY_POLL then applies to snake-sim only.
# CHAINS=N: the snake on N chains (segments of one snake, snake-sim --address-blocks), each over
# the transport on its own block of addresses and its own socket(s), cycled as one body.
set -euo pipefail
build="${1:?usage: bench/snaked_e2e.sh BUILD_DIR [RATE_HZ] [DURATION_S] [MODULES]}"
rate="${2:-500}"
duration="${3:-60}"
modules="${4:-16}"
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="$(cd "$build" && pwd)"
run="$(mktemp -d /tmp/snaked_bench.XXXXXX)"
port=$((18000 + RANDOM % 1000 * 2))
extra=()
busy=false
if [ "${BUSY_POLL:-0}" = 1 ]; then extra+=(--io-busy-poll); busy=true; fi
transport="${TRANSPORT:-udp}"
chains="${CHAINS:-1}"
if ! [[ "$chains" =~ ^[0-9]+$ ]] || [ "$chains" -lt 1 ] || [ "$chains" -gt "$modules" ]; then
  echo "bench/snaked_e2e.sh: CHAINS='$chains' is not 1..$modules" >&2
  exit 2
fi
# Block sizes: as even as they go, the first ones one larger.
blocks=()
for ((k = 0; k < chains; ++k)); do blocks+=($((modules / chains + (k < modules % chains ? 1 : 0)))); done
if [ "$chains" -gt 1 ]; then extra+=(--address-blocks "$(IFS=,; echo "${blocks[*]}")"); fi
case "$transport" in
  udp) ;;
  tcp) extra+=(--tcp --tcp-port $((port + 2))) ;;
  *) echo "bench/snaked_e2e.sh: TRANSPORT='$transport' is neither udp nor tcp" >&2; exit 2 ;;
esac
"$build/vcan_sim/snake-sim" --scenario "$root/missions/demo.scenario" --modules "$modules" --udp 127.0.4.10 \
  --udp-port "$port" --discovery-port $((port + 1)) --status-period 3600 "${extra[@]}" 2> "$run/sim.log" &
sim=$!
trap 'kill -TERM "$sim" 2>/dev/null || true; wait "$sim" 2>/dev/null || true; rm -rf "$run"' EXIT
sleep 0.5
safety=""
if [ -n "${LOSS_CYCLES:-}" ]; then safety="safety { module_loss_cycles: $LOSS_CYCLES }"; fi
chain_blocks=""
first=10
for ((k = 0; k < chains; ++k)); do
  last=$((first + blocks[k] - 1))
  if [ "$transport" = tcp ]; then
    link="tcp { addresses: \"127.0.4.$first-$last\" port: $((port + 2)) }"
  else
    link="udp { addresses: \"127.0.4.$first-$last\" port: $port discovery_port: $((port + 1)) local_address: \"127.0.0.1\" busy_poll: $busy }"
  fi
  chain_blocks+="chains { name: \"bench$k\" expected_modules: ${blocks[k]} $link }"$'\n'
  first=$((last + 1))
done
cat > "$run/bench.conf" <<CONF
$chain_blocks
control { rate_hz: $rate }
cli { group: "" }
$safety
CONF
cat > "$run/bench.mission" <<MISSION
mission "bench" timeout $((duration + 60))s
gait pole_climbing amplitude = 1.1rad, temporal_frequency = 0.2Hz
compliance on amplitude = 0.1rad
wait ${duration}s
stop
MISSION
echo "== snaked at $rate Hz, $modules modules over ${transport^^} on $chains chain(s) (snake-sim in its own process), pole climbing with compliance, ${duration} s"
STATE_DIRECTORY="$run/state" RUNTIME_DIRECTORY="$run/run" "$build/daemon/snaked" --config "$run/bench.conf" \
  --mission "$run/bench.mission" --exit-after-mission 2> "$run/snaked.log" || { tail -20 "$run/snaked.log"; exit 1; }
