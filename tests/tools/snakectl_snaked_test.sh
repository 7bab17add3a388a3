#!/usr/bin/env bash
# The real snakectl against the real snaked (an emulated chain in its process): status as text
# and --json, a gait, a refused motion while e-stopped (exit 1 and the reason), clear, the
# lease's exit 75 for a second client, a statement at the prompt, log export, and a graceful
# SIGTERM (exit 0). The documented exit codes, with the product on both ends.
#   tests/tools/snakectl_snaked_test.sh BUILD_DIR SOURCE_DIR
set -uo pipefail
build="${1:?usage: snakectl_snaked_test.sh BUILD_DIR SOURCE_DIR}"
ctl="$build/daemon/snakectl"
snaked="$build/daemon/snaked"
work="$(mktemp -d)"
sock="$work/run/snaked.sock"
pid=""
holder=""
cleanup() {
  [ -n "$holder" ] && kill "$holder" 2>/dev/null
  [ -n "$pid" ] && kill -KILL "$pid" 2>/dev/null
  rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; sed 's/^/  snaked: /' "$work/snaked.err" | tail -20; exit 1; }
c() { "$ctl" --socket "$sock" "$@"; }

cat > "$work/t.conf" <<'CONF'
chains { name: "sim" sim { link: UDP udp_first_address: "127.0.6.10" udp_port: 17160 } }
cli { group: "" }
safety { module_loss_cycles: 50 }
CONF
STATE_DIRECTORY="$work/state" RUNTIME_DIRECTORY="$work/run" "$snaked" --config "$work/t.conf" \
  > "$work/snaked.out" 2> "$work/snaked.err" &
pid=$!
for _ in $(seq 1 150); do
  c status 2>/dev/null | grep -q "estimator: healthy" && break
  sleep 0.1
done
out=$(c status 2>&1) || fail "status: exit $?: $out"
grep -q "chain sim: 16/16 modules, sim/udp" <<<"$out" || fail "status text: $out"
out=$(c --json status 2>&1) || fail "status --json: $?"
grep -q '"state":"STATE_IDLE"' <<<"$out" || fail "status json: $out"

out=$(c gait slithering amplitude=0.3rad 2>&1) || fail "gait: exit $?: $out"
sleep 1
grep -q "state: moving" <<<"$(c status)" || fail "not moving after gait: $(c status)"

c estop >/dev/null || fail "estop: exit $?"
sleep 0.2
out=$(c gait rolling 2>&1); rc=$?
[ $rc = 1 ] || fail "gait while e-stopped: exit $rc, expected 1: $out"
grep -q "e-stop is engaged" <<<"$out" || fail "refusal reason: $out"
c clear >/dev/null || fail "clear: exit $?"

# A second client while one holds the lease: 75, naming the holder.
mkfifo "$work/in"
"$ctl" --socket "$sock" --name holder@test shell < "$work/in" > "$work/shell.out" 2>&1 &
holder=$!
exec 3> "$work/in"
echo 'gait rolling' >&3
sleep 1
out=$(c --name other@test gait slithering 2>&1); rc=$?
[ $rc = 75 ] || fail "second client: exit $rc, expected 75: $out"
grep -q "holder@test" <<<"$out" || fail "lease refusal names the holder: $out"
exec 3>&-
wait "$holder" 2>/dev/null
holder=""

out=$(c --name other@test shell <<<'log "from the prompt", chain.count' 2>&1) || fail "prompt: $?: $out"
out=$(c log export events 2>&1) || fail "log export: $?"
grep -q "from the prompt 16" <<<"$out" || fail "the prompt's log line is not in the events: $(tail -5 <<<"$out")"

kill -TERM "$pid"
wait "$pid"; rc=$?
pid=""
[ $rc = 0 ] || fail "snaked after SIGTERM: exit $rc"
grep -q "shutting down (signal SIGTERM)" "$work/snaked.err" || fail "no graceful shutdown"
echo "snakectl_snaked_test: OK"
