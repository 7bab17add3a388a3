#!/usr/bin/env bash
# snakectl's daemon commands end to end against the fake CLI daemon (tests/daemon/fake_cli_daemon.cc:
# the real CliServer with a scripted handler): status as text and --json, exit codes (69 without a
# server, 64 bad usage, 65 bad mission or statement, 66 no file, 75 while another client holds the
# command lease), safety commands from a non-holder, watch, log export, and the prompt fed a piped
# list of statements; the daemon is still running at the end.
#   tests/tools/snakectl_cli_test.sh BUILD_DIR SOURCE_DIR
set -uo pipefail
build="${1:?usage: snakectl_cli_test.sh BUILD_DIR SOURCE_DIR}"
src="${2:?usage: snakectl_cli_test.sh BUILD_DIR SOURCE_DIR}"
ctl="$build/daemon/snakectl"
fake="$build/tests/daemon/fake_cli_daemon"
work="$(mktemp -d)"
sock="$work/snaked.sock"
daemon_pid=""
shell_pid=""
cleanup() {
  exec 3>&- 2>/dev/null
  [ -n "$shell_pid" ] && kill "$shell_pid" 2>/dev/null
  [ -n "$daemon_pid" ] && kill "$daemon_pid" 2>/dev/null && wait "$daemon_pid" 2>/dev/null
  rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; [ -f "$work/daemon.err" ] && sed 's/^/  daemon: /' "$work/daemon.err"; exit 1; }
c() { "$ctl" --socket "$sock" "$@"; }

# No server: 69, and the message says what is missing.
out=$(c status 2>&1); rc=$?
[ $rc = 69 ] || fail "status without a server: exit $rc, expected 69: $out"
grep -q "cannot connect to snaked at '$sock'" <<<"$out" || fail "no-server message: $out"

"$fake" --socket "$sock" >"$work/daemon.out" 2>"$work/daemon.err" &
daemon_pid=$!
for _ in $(seq 100); do grep -q ready "$work/daemon.out" 2>/dev/null && break; sleep 0.05; done
grep -q ready "$work/daemon.out" || fail "fake daemon did not start"

# status: text and JSON.
out=$(c status 2>&1) || fail "status: exit $?: $out"
grep -q "^state: idle$" <<<"$out" || fail "status state: $out"
grep -q "^chain sim: 16/16 modules, can-inproc, no gait$" <<<"$out" || fail "status chain: $out"
grep -q "^command lease: free$" <<<"$out" || fail "status lease: $out"
out=$(c --json status 2>&1) || fail "status --json: exit $?: $out"
[ "$(wc -l <<<"$out")" = 1 ] || fail "--json prints one line: $out"
grep -q '^{"id":1,"ok":true,"status":{"state":"STATE_IDLE","chains":\[{"name":"sim","transport":"can-inproc","modules":16,"expectedModules":16}\]' <<<"$out" || fail "status --json: $out"
c status --json | grep -q '"logPath":"snaked-state/log/telemetry.db"' || fail "--json after the command"
out=$(c modules) || fail "modules"
[ "$(grep -c '^sim ' <<<"$out")" = 16 ] || fail "modules rows: $out"
c chain | grep -q "chain sim (can-inproc), 16 modules, manifest ok" || fail "chain"

# Bad usage: 64, before anything is sent.
c set amplitude >/dev/null 2>&1; rc=$?
[ $rc = 64 ] || fail "set without a value: exit $rc, expected 64"
out=$(c gait slithering amplitude=2s 2>&1); rc=$?
[ $rc = 64 ] || fail "gait with a wrong unit: exit $rc, expected 64"
grep -q "gait slithering amplitude needs a number in rad, got a number in s ('2s')" <<<"$out" || fail "unit message: $out"
c gait moonwalk >/dev/null 2>&1; rc=$?
[ $rc = 64 ] || fail "unknown gait: exit $rc, expected 64"
c frobnicate >/dev/null 2>&1; rc=$?
[ $rc = 64 ] || fail "unknown command: exit $rc, expected 64"
out=$(c --help) || fail "--help: exit $?"
grep -q "^  66 no input file, 69 daemon unavailable, 75 another client holds the command lease,$" <<<"$out" || fail "--help exit codes: $out"
c --socket >/dev/null 2>&1; rc=$?
[ $rc = 64 ] || fail "--socket without a path: exit $rc, expected 64"

# run: a good mission, a bad one (the parser's diagnostics, 65), a missing file (66).
out=$(c run "$src/missions/demo.mission" 2>&1) || fail "run demo: exit $?: $out"
grep -q "checked and started" <<<"$out" || fail "run demo: $out"
printf 'gait slithering amplitude = 2s\n' >"$work/bad.mission"
out=$(c run "$work/bad.mission" 2>&1); rc=$?
[ $rc = 65 ] || fail "run bad mission: exit $rc, expected 65: $out"
grep -q "bad.mission:1:29: error: gait slithering amplitude needs a number in rad, got a number in s" <<<"$out" || fail "run diagnostics: $out"
grep -q "^                              \^$" <<<"$out" || fail "run caret: $out"
c run "$work/none.mission" >/dev/null 2>&1; rc=$?
[ $rc = 66 ] || fail "run missing file: exit $rc, expected 66"
out=$(c abort 2>&1); rc=$?
[ $rc = 1 ] || fail "abort with no mission: exit $rc, expected 1: $out"
grep -q "no mission is running" <<<"$out" || fail "abort message: $out"

# watch and log export.
out=$(c watch --rate 50 --count 3 gait.amplitude) || fail "watch: exit $?"
[ "$(wc -l <<<"$out")" = 3 ] || fail "watch lines: $out"
grep -q "^3 t=.* gait.amplitude=0.6$" <<<"$out" || fail "watch sample: $out"
out=$(c watch --count 1 no.such 2>&1); rc=$?
[ $rc = 1 ] || fail "watch unknown field: exit $rc: $out"
grep -q "unknown telemetry field 'no.such'" <<<"$out" || fail "watch field message: $out"
out=$(c log export feedback) || fail "log export"
[ "$(head -1 <<<"$out")" = "time_s,module,position_rad" ] || fail "csv header: $out"

# The prompt: piped statements, each its own mission; a bad one shows the parser's diagnostic
# and the following lines still run; the exit status is the last failure's.
out=$(printf 'log chain.count\n\n// a comment\nwait 5\ngait slithering amplitude = 0.5rad\n.lease\n' | c --name carol shell 2>"$work/shell.err"); rc=$?
[ $rc = 65 ] || fail "prompt with a bad statement: exit $rc, expected 65: $out $(cat "$work/shell.err")"
grep -q "^ok: log chain.count$" <<<"$out" || fail "prompt first line: $out"
grep -q "^ok: gait slithering amplitude = 0.5rad$" <<<"$out" || fail "prompt after the error: $out"
grep -q "^command lease: held by carol (pid [0-9]*, uid [0-9]*) since .* (yours)$" <<<"$out" || fail "prompt lease: $out"
grep -q "<prompt>:1:6: error: 'wait' needs a number in s, got a plain number" "$work/shell.err" || fail "prompt diagnostic: $(cat "$work/shell.err")"
out=$(printf 'log chain.count\n' | "$ctl" --socket "$sock") || fail "no command = the prompt: exit $?"
grep -q "^ok: log chain.count$" <<<"$out" || fail "no command prompt: $out"

# A held lease: alice's prompt stays open after a motion statement; bob is refused (75) with
# alice's name, his stop is accepted, and once alice's prompt closes bob may command.
mkfifo "$work/alice.in"
"$ctl" --socket "$sock" --name alice shell <"$work/alice.in" >"$work/alice.out" 2>&1 &
shell_pid=$!
exec 3>"$work/alice.in"
echo 'gait slithering amplitude = 0.5rad' >&3
for _ in $(seq 100); do c status | grep -q "held by alice" && break; sleep 0.05; done
c status | grep -q "^command lease: held by alice (pid $shell_pid, uid $(id -u)) since " || fail "alice's lease: $(c status)"
out=$(c --name bob gait slithering amplitude=0.3rad 2>&1); rc=$?
[ $rc = 75 ] || fail "gait while alice holds the lease: exit $rc, expected 75: $out"
grep -q "command lease held by alice (pid $shell_pid, uid $(id -u)) since " <<<"$out" || fail "refusal text: $out"
out=$(c --name bob --json set amplitude 0.2rad 2>&1); rc=$?
[ $rc = 75 ] || fail "set while alice holds the lease: exit $rc, expected 75"
grep -q '"code":"ERROR_LEASE_HELD"' <<<"$out" || fail "--json refusal: $out"
out=$(c --name bob stop 2>&1) || fail "stop from the non-holder refused: $out"
grep -q "^stopped$" <<<"$out" || fail "stop reply: $out"
c --name bob estop >/dev/null || fail "estop from the non-holder refused"
c --name bob lease acquire >/dev/null 2>&1; rc=$?
[ $rc = 75 ] || fail "lease acquire while held: exit $rc, expected 75"
exec 3>&-
wait "$shell_pid"; shell_pid=""
grep -q "ok: gait slithering" "$work/alice.out" || fail "alice's statement: $(cat "$work/alice.out")"
c status | grep -q "^command lease: free$" || fail "lease not released when alice's prompt closed"
c --name bob clear >/dev/null || fail "clear after the lease was released"
c --name bob gait slithering amplitude=0.3rad | grep -q "gait slithering started for bob" || fail "bob's gait"

kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon died"
echo "snakectl cli: all cases passed"
