#!/usr/bin/env bash
# bench/timer_latency.sh: its reading of cyclictest's histogram (a stub cyclictest prints a known
# one; the expected percentiles and late count are worked out by hand below) and its errors.
#   timer_latency_test.sh SOURCE_DIR
set -uo pipefail
src="$1"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
source "$src/tests/utilities/expect.sh"  # expect STATUS PATTERN -- COMMAND..., $fails
mkdir -p "$tmp/bin"
# 1000 wake-ups: 600 at 20 us, 390 at 30 us, 9 at 1500 us and 1 beyond the histogram.
# p50: the 500th is in the 20 us bucket; p99: the 990th is the last of the 30 us bucket; a period
# (1000 us) or more late: 9 + the overflow = 10, 1.0000 %.
cat > "$tmp/bin/cyclictest" <<'STUB'
#!/usr/bin/env bash
echo "$*" > "$(dirname "$0")/args"
printf '# Histogram\n000020 000600\n000030 000390\n001500 000009\n# Total: 000000999\n'
printf '# Min Latencies: 00020\n# Avg Latencies: 00040\n# Max Latencies: 250000\n# Histogram Overflows: 00001\n'
STUB
chmod +x "$tmp/bin/cyclictest"
expect 0 "1000 wake-ups every 1000 us: latency p50 20 us, p99 30 us, max 250000 us; 10 wake-ups (1.0000 %) a period or more late" \
  -- env PATH="$tmp/bin:$PATH" bash "$src/bench/timer_latency.sh" 1 1000
expect 0 "-p 80" -- cat "$tmp/bin/args"
expect 0 "-l 1000" -- cat "$tmp/bin/args"
# At 2 ms the 1500 us bucket is not a period late: only the overflow is.
expect 0 "500 wake-ups every 2000 us: .* 1 wake-ups (0.2000 %) a period or more late" \
  -- env PATH="$tmp/bin:$PATH" bash "$src/bench/timer_latency.sh" 1 2000
expect 2 "DURATION_S 'x' is not a whole number" -- env PATH="$tmp/bin:$PATH" bash "$src/bench/timer_latency.sh" x
expect 2 "INTERVAL_US '50' is not a whole number of microseconds >= 100" \
  -- env PATH="$tmp/bin:$PATH" bash "$src/bench/timer_latency.sh" 1 50
rm "$tmp/bin/cyclictest"
expect 2 "cyclictest not found (apt-get install rt-tests)" -- env PATH="$tmp/bin:/usr/local/nonexistent" /bin/bash "$src/bench/timer_latency.sh" 1
[ "$fails" = 0 ] || { echo "$fails check(s) failed"; exit 1; }
echo "all checks passed"
