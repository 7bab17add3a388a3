#!/usr/bin/env bash
# snake-chain from the command line against snake-sim: numbers a shuffled chain, accepts its
# manifest, passes the check on the same chain (and numbers and cycles it over TCP), refuses another chain (exit 3, not armed) until
# --accept, and names bad arguments (exit 2).
#   tests/tools/snake_chain_cli_test.sh BUILD_DIR
set -uo pipefail
build="${1:?usage: snake_chain_cli_test.sh BUILD_DIR}"
work="$(mktemp -d)"
sim=""
trap '[ -n "$sim" ] && kill "$sim" 2>/dev/null; wait 2>/dev/null; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

start_sim() {  # seed
  [ -n "$sim" ] && { kill "$sim" 2>/dev/null; wait "$sim" 2>/dev/null; }
  "$build/vcan_sim/snake-sim" --modules 6 --seed "$1" --udp 127.0.160.10 --udp-port 28300 \
    --discovery-port 28301 --tcp --tcp-port 28302 --status-period 3600 >"$work/sim.log" 2>&1 &
  sim=$!
  sleep 0.5  # neighbour announcements
}
chain() { "$build/drivers/snake-chain" --udp 127.0.160.10-15:28300 --modules 6 "$@"; }

start_sim 11
out=$(chain --manifest "$work/m.txt" --accept) || fail "first numbering: $out"
grep -q "accepted the current numbering" <<<"$out" || fail "no acceptance: $out"
[ "$(grep -c '^  [0-9]' <<<"$out")" = 6 ] || fail "expected 6 numbered modules: $out"
grep -q '^  0 .* head ' <<<"$out" || fail "index 0 is not the head: $out"
grep -q '^  5 .* tail ' <<<"$out" || fail "index 5 is not the tail: $out"
out=$(chain --manifest "$work/m.txt" --cycle-hz 200 --cycle-s 0.5 --move 2:0.3) || fail "check on the same chain: $out"
grep -q "matches" <<<"$out" || fail "manifest should match: $out"
grep -q "group cycles over .*: 100 at 200 Hz" <<<"$out" || fail "no cycles: $out"
# The same chain over TCP, a stream per module (the manifest names the transport it was made on).
out=$("$build/drivers/snake-chain" --tcp 127.0.160.10-15 --port 28302 --modules 6 --cycle-hz 200 --cycle-s 0.5) ||
  fail "over tcp: $out"
grep -q "discovered 6 modules over tcp" <<<"$out" || fail "not over tcp: $out"
[ "$(grep -c '^  [0-9]' <<<"$out")" = 6 ] || fail "expected 6 numbered modules over tcp: $out"
grep -q "group cycles over meta:tcp: 100 at 200 Hz" <<<"$out" || fail "no cycles over tcp: $out"

start_sim 12  # other serials: another chain
out=$(chain --manifest "$work/m.txt"); rc=$?
[ "$rc" = 3 ] || fail "another chain: exit $rc, expected 3: $out"
grep -q "not armed" <<<"$out" || fail "no refusal: $out"
chain --manifest "$work/m.txt" --accept >/dev/null || fail "explicit accept"
chain --manifest "$work/m.txt" >/dev/null || fail "check after accept"

err=$("$build/drivers/snake-chain" --udp 127.0.160.10-15 --cycle-hz 100 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q -- "--cycle-hz and --cycle-s go together" <<<"$err" || fail "bad args: exit $rc: $err"
err=$("$build/drivers/snake-chain" --can vcan0 --lss-known 1:x:2 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "word 2 is bad" <<<"$err" || fail "bad --lss-known: exit $rc: $err"
err=$("$build/drivers/snake-chain" --udp 127.0.160.10-15 --serial /dev/null 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "exactly one of" <<<"$err" || fail "two transports: exit $rc: $err"
echo "snake-chain CLI: OK"
