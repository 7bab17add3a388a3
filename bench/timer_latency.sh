#!/usr/bin/env bash
# The machine's own wake-up latency, the floor under snaked's loop: cyclictest (Debian's
# rt-tests) runs one SCHED_FIFO thread (priority 80, memory locked) on an absolute 1 kHz
# schedule, as the control loop does, with nothing else of ours running. Prints the latency
# p50/p99/max and how many wake-ups came a whole period (1 ms) or more late: each of those would
# be an overrun of a 1 kHz loop whatever the loop does.
#   bench/timer_latency.sh [DURATION_S=60] [INTERVAL_US=1000]
set -euo pipefail
duration="${1:-60}"
interval="${2:-1000}"
command -v cyclictest >/dev/null || { echo "timer_latency.sh: cyclictest not found (apt-get install rt-tests)" >&2; exit 2; }
[[ "$duration" =~ ^[0-9]+$ && "$duration" -ge 1 ]] || { echo "timer_latency.sh: DURATION_S '$duration' is not a whole number of seconds >= 1" >&2; exit 2; }
[[ "$interval" =~ ^[0-9]+$ && "$interval" -ge 100 ]] || { echo "timer_latency.sh: INTERVAL_US '$interval' is not a whole number of microseconds >= 100" >&2; exit 2; }
loops=$((duration * 1000000 / interval))
out="$(mktemp)"
trap 'rm -f "$out"' EXIT
# --histogram: one bucket per microsecond up to 100 ms (overflows are counted separately).
cyclictest -m -p 80 -t 1 -i "$interval" -l "$loops" -q --histogram=100000 > "$out"
awk -v interval="$interval" -v loops="$loops" '
  /^[0-9]+[ \t]+[0-9]+/ { n = $2 + 0; if (n > 0) { us[$1 + 0] = n; total += n } }
  /^# Max Latencies:/ { max = $4 + 0 }
  /^# Histogram Overflows:/ { overflow = $4 + 0 }
  END {
    p50 = -1; p99 = -1; run = 0; late = 0
    for (v = 0; v < 100000; ++v) {
      if (!(v in us)) continue
      run += us[v]
      if (p50 < 0 && run >= 0.5 * total) p50 = v
      if (p99 < 0 && run >= 0.99 * total) p99 = v
      if (v >= interval) late += us[v]
    }
    late += overflow
    printf "cyclictest, SCHED_FIFO 80, %d wake-ups every %d us: latency p50 %d us, p99 %d us, max %d us; %d wake-ups (%.4f %%) a period or more late\n", loops, interval, p50, p99, max, late, 100.0 * late / loops
  }' "$out"
