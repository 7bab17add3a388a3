#!/usr/bin/env bash
# Runs every libFuzzer target for SECONDS seconds each, seeded from tests/fuzz/seeds/.
#   scripts/fuzz.sh BUILD_DIR SECONDS     (scripts/setup.sh fuzz [SECONDS] builds and calls this)
# Exits non-zero on the first crash; the crashing input is saved under BUILD_DIR/fuzz-findings.
set -euo pipefail
build_dir="${1:?usage: scripts/fuzz.sh BUILD_DIR SECONDS}"
seconds="${2:-60}"
repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
targets=(meta_decode serial_framer delimited_framer cobs can_decoders drivers_text chain_order can_master sensor_log mission_parser mission_checker daemon_text)
mkdir -p "$build_dir/fuzz-findings"
for t in "${targets[@]}"; do
  bin="$build_dir/tests/fuzz/fuzz_$t"
  [ -x "$bin" ] || { echo "fuzz.sh: $bin not built (use the fuzz preset)" >&2; exit 2; }
  corpus="$build_dir/fuzz-corpus/$t"
  mkdir -p "$corpus"
  seeds="$repo_root/tests/fuzz/seeds/$t.hex"
  if [ -f "$seeds" ]; then
    i=0
    while IFS= read -r line; do
      line="${line%%#*}"; line="${line//[[:space:]]/}"
      [ -n "$line" ] || continue
      printf "%s" "$line" | perl -ne "print pack(q(H*), \$_)" > "$corpus/seed-$i"
      i=$((i + 1))
    done < "$seeds"
  fi
  echo "== fuzz_$t for ${seconds}s"
  "$bin" -max_total_time="$seconds" -print_final_stats=1 \
    -artifact_prefix="$build_dir/fuzz-findings/$t-" "$corpus" 2>&1 | \
    grep -E "^(#[0-9]+ +DONE|stat::number_of_executed_units|stat::peak_rss_mb|==|SUMMARY|FUZZ_CHECK)" || true
  # libFuzzer's exit status is lost in the pipe above; a finding leaves an artifact.
  if ls "$build_dir/fuzz-findings/$t-"* >/dev/null 2>&1; then
    echo "fuzz.sh: fuzz_$t found a failing input: $(ls "$build_dir/fuzz-findings/$t-"*)" >&2
    exit 1
  fi
done
echo "fuzz.sh: all ${#targets[@]} targets ran ${seconds}s each without a failure"
