# Sourced by the shell tests: `expect STATUS PATTERN -- COMMAND...` runs COMMAND and checks its
# exit status and that its output (stdout and stderr) holds the grep pattern; a mismatch prints
# the command, its status and the end of its output, and counts in $fails.
fails=0
expect() {
  local want="$1" pattern="$2"; shift 3
  local out rc
  out=$("$@" 2>&1); rc=$?
  if [ "$rc" != "$want" ] || ! grep -q -- "$pattern" <<<"$out"; then
    echo "FAIL: $* -> exit $rc (want $want), output:"; echo "$out" | tail -n 8
    echo "  (wanted the pattern: $pattern)"
    fails=$((fails + 1))
  else
    echo "ok: exit $rc, '$pattern'"
  fi
}
