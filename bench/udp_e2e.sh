#!/usr/bin/env bash
# End-to-end UDP benchmark: snake-sim (16 modules, real time) in one process, the drivers'
# discovery, autonumbering and group cycle in another (snake-udp-bench).
#   bench/udp_e2e.sh BUILD_DIR [SECONDS] [RATE_HZ]
# RT_PRIORITY=N (default 0: normal scheduling) runs both processes SCHED_FIFO at N (as root),
# as a deployment on the tether computer would.
# BUSY_POLL=1 makes both sides spin instead of sleeping while they wait for datagrams (snake-sim
# --io-busy-poll; the bench --busy-poll 1 --spin-us 100): on a virtual machine an idle CPU can
# take up to ~2 ms to wake (a sleeping 1 kHz loop there wakes > 500 us late ~0.4 % of the time).
# TRANSPORT=tcp: the group cycle over TCP, a stream per module (snake-sim --tcp; the bench's
# --transport tcp), instead of UDP datagrams.
set -euo pipefail
build="${1:?usage: bench/udp_e2e.sh BUILD_DIR [SECONDS] [RATE_HZ]}"
secs="${2:-60}"
rate="${3:-1000}"
prio="${RT_PRIORITY:-0}"
busy="${BUSY_POLL:-0}"
sim_busy=()
bench_busy=()
if [ "$busy" = 1 ]; then sim_busy=(--io-busy-poll); bench_busy=(--busy-poll 1 --spin-us 100); fi
log="$(mktemp)"
prefix=()
if [ "$prio" -gt 0 ]; then prefix=(chrt -f "$prio"); fi
transport="${TRANSPORT:-udp}"
port=27910
case "$transport" in
  udp) ;;
  tcp) sim_busy+=(--tcp --tcp-port 27912); port=27912 ;;
  *) echo "bench/udp_e2e.sh: TRANSPORT='$transport' is neither udp nor tcp" >&2; exit 2 ;;
esac
"${prefix[@]}" "$build/vcan_sim/snake-sim" --modules 16 --seed 3 --udp 127.0.8.10 --udp-port 27910 \
  --discovery-port 27911 --status-period 3600 "${sim_busy[@]}" >"$log" 2>&1 &
sim=$!
trap 'kill $sim 2>/dev/null; wait $sim 2>/dev/null; rm -f "$log"' EXIT
sleep 1  # let the modules hear their neighbours (announcements at 10 Hz)
echo "== ${transport^^} group cycle, 16 modules in a separate snake-sim process, ${rate} Hz for ${secs} s (RT_PRIORITY=${prio}, BUSY_POLL=${busy})"
"$build/bench/snake-udp-bench" --modules 16 --first-address 127.0.8.10 --port "$port" --rate-hz "$rate" \
  --duration-s "$secs" --rt-priority "$prio" --transport "$transport" "${bench_busy[@]}" ${BENCH_ARGS:-}
