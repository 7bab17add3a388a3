#!/usr/bin/env bash
# snakectl check from the command line: the example missions pass (exit 0); a mission with
# errors prints every diagnostic with file:line:col, the source line and a caret (exit 65); a
# missing file is exit 66; bad usage is exit 64; daemon commands say they need snaked (exit 69).
#   tests/tools/snakectl_check_test.sh BUILD_DIR SOURCE_DIR
set -uo pipefail
build="${1:?usage: snakectl_check_test.sh BUILD_DIR SOURCE_DIR}"
src="${2:?usage: snakectl_check_test.sh BUILD_DIR SOURCE_DIR}"
ctl="$build/daemon/snakectl"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

out=$("$ctl" check "$src"/missions/*.mission 2>&1) || fail "example missions: $out"
[ "$(grep -c ': ok$' <<<"$out")" = "$(ls "$src"/missions/*.mission | wc -l)" ] || fail "not every mission ok: $out"

# Checker errors: all reported in one run.
cat >"$work/bad.mission" <<'M'
gait slithering amplitude = 2s
wait 5
log speed
M
out=$("$ctl" check "$work/bad.mission" 2>&1); rc=$?
[ $rc = 65 ] || fail "bad mission: exit $rc, expected 65: $out"
grep -q "bad.mission:1:29: error: gait slithering amplitude needs a number in rad, got a number in s" <<<"$out" || fail "unit error: $out"
grep -q "bad.mission:2:6: error: 'wait' needs a number in s, got a plain number" <<<"$out" || fail "wait error: $out"
grep -q "bad.mission:3:5: error: unknown name 'speed'" <<<"$out" || fail "unknown name: $out"
grep -q "^  gait slithering amplitude = 2s$" <<<"$out" || fail "no source line: $out"
grep -q "^                              \^$" <<<"$out" || fail "no caret under column 29: $out"
grep -q "bad.mission: 3 errors" <<<"$out" || fail "no error count: $out"

# Syntax errors: all reported in one run (the checker runs once there are none).
cat >"$work/syntax.mission" <<'M'
wait until estimate.roll > 1rad
while true {
  mark "x"
}
M
out=$("$ctl" check "$work/syntax.mission" 2>&1); rc=$?
[ $rc = 65 ] || fail "syntax errors: exit $rc, expected 65: $out"
grep -q "syntax.mission:1:32: error: 'wait until' needs 'timeout <duration>'" <<<"$out" || fail "missing timeout: $out"
grep -q "syntax.mission:2:.*iteration cap" <<<"$out" || fail "missing while cap: $out"
grep -q "syntax.mission: 2 errors" <<<"$out" || fail "syntax error count: $out"

out=$("$ctl" check --dump "$src/missions/demo.mission" 2>&1) || fail "dump: $out"
grep -q "== mission body" <<<"$out" || fail "no bytecode listing: $out"

"$ctl" check "$work/none.mission" >/dev/null 2>&1; rc=$?
[ $rc = 66 ] || fail "missing file: exit $rc, expected 66"
"$ctl" check >/dev/null 2>&1; rc=$?
[ $rc = 64 ] || fail "no file: exit $rc, expected 64"
"$ctl" frobnicate >/dev/null 2>&1; rc=$?
[ $rc = 64 ] || fail "unknown command: exit $rc, expected 64"
out=$("$ctl" status 2>&1); rc=$?
[ $rc = 69 ] || fail "status without the daemon: exit $rc, expected 69"
grep -q "needs a running snaked" <<<"$out" || fail "status message: $out"
echo "snakectl check: all cases passed"
