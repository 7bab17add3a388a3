#!/usr/bin/env bash
# snake-estimate end to end: snake-sim writes a sensor log and the truth of a tilted, resting
# 8-module chain; snake-estimate (each filter, and the hierarchical mode) must recover the head module's roll and pitch
# within 3 degrees by the end, and a bad log must stop it with file:line:col (exit 2).
#   tests/tools/snake_estimate_cli_test.sh BUILD_DIR
set -uo pipefail
build="${1:?usage: snake_estimate_cli_test.sh BUILD_DIR}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

cat > "$work/tilt.pb.txt" <<'SCENARIO'
modules: 8
seed: 4
realtime: false
duration_s: 3
truth_period_s: 0.01
world { fixed { roll_rad: 0.3 pitch_rad: -0.2 } }
SCENARIO
"$build/vcan_sim/snake-sim" --scenario "$work/tilt.pb.txt" --truth "$work/truth.csv" --sensor-log "$work/log.csv" \
  --status-period 100 >"$work/sim.txt" 2>&1 || fail "snake-sim: $(cat "$work/sim.txt")"

# The truth's head (module 0) roll and pitch at its last row (ZYX Euler of the quaternion).
read -r t_roll t_pitch < <(awk -F, -f "$(dirname "$0")/../../scripts/head_roll_pitch.awk" "$work/truth.csv")

# run_and_check NAME FILTER [OPTIONS...]: the estimate of the last row is within 3 deg of the truth.
run_and_check() {
  local name=$1 filter=$2
  shift 2
  "$build/estimators/snake-estimate" "$work/log.csv" --filter "$filter" "$@" --out "$work/est-$name.csv" \
    2>"$work/err-$name.txt" || fail "$name: exit $?: $(cat "$work/err-$name.txt")"
  rows=$(($(wc -l < "$work/est-$name.csv") - 1))
  [ "$rows" -ge 290 ] || fail "$name: $rows estimate rows, expected about 300"
  head -n 1 "$work/est-$name.csv" | grep -q "^t_s,status,qw,qx,qy,qz,head_roll_rad,head_pitch_rad,head_yaw_rad,joint0_rad,joint0_sigma_rad,outlier0" \
    || fail "$name: header: $(head -n 1 "$work/est-$name.csv")"
  read -r e_roll e_pitch < <(tail -n 1 "$work/est-$name.csv" | awk -F, '{ print $7, $8 }')
  awk -v a="$e_roll" -v b="$t_roll" -v c="$e_pitch" -v d="$t_pitch" 'BEGIN {
        r = a - b; p = c - d; if (r < 0) r = -r; if (p < 0) p = -p;
        exit !(r < 0.0524 && p < 0.0524) }' \
    || fail "$name: head roll/pitch $e_roll/$e_pitch rad, truth $t_roll/$t_pitch rad (tolerance 3 deg)"
  grep -q "snake-estimate: $filter over 8 modules" "$work/err-$name.txt" || fail "$name: summary: $(cat "$work/err-$name.txt")"
}
for filter in ssukf ukf ekf hierarchical; do run_and_check "$filter" "$filter"; done
# The other body frames of Table 4.6.
for frame in shape_matching head_fixed head_orientation_com; do run_and_check "ssukf-$frame" ssukf --body-frame "$frame"; done
# snaked's refinements (RefinedPoseFilter).
run_and_check "ekf-refined" ekf --profile refined
# The NEES tests' consistent configurations, and the rest of the pose filter's options.
run_and_check "ssukf-scaled-iterated" ssukf --ssukf-alpha 0.2 --sigma-iterations 2
run_and_check "ekf-iterated" ekf --ekf-iterations 2 --outlier-threshold 30 --outlier-passes 2
run_and_check "ukf-checked" ukf --quarantine on --divergence-nis-per-row 10 --divergence-after-s 1

# A bad line stops it, naming the place; --lenient skips it and says so.
{ head -n 20 "$work/log.csv"; echo "0.5,0,zz,0,0,0,0,0,0,0"; } > "$work/bad.csv"
"$build/estimators/snake-estimate" "$work/bad.csv" --out "$work/bad-est.csv" 2>"$work/bad.txt"; rc=$?
[ "$rc" = 2 ] || fail "bad log: exit $rc, expected 2"
grep -q "bad.csv:21:7: joint_rad: 'zz' is not a finite number or NA" "$work/bad.txt" || fail "bad log: $(cat "$work/bad.txt")"
"$build/estimators/snake-estimate" "$work/bad.csv" --lenient --out "$work/bad-est.csv" 2>"$work/bad.txt" \
  || fail "--lenient: $(cat "$work/bad.txt")"
grep -q "1 bad log lines skipped" "$work/bad.txt" || fail "--lenient summary: $(cat "$work/bad.txt")"
err=$("$build/estimators/snake-estimate" "$work/log.csv" --filter pf 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "\-\-filter: 'pf' is not one of ssukf, ukf, ekf, hierarchical" <<<"$err" || fail "bad --filter: exit $rc: $err"
for bad in "--ssukf-alpha 0|--ssukf-alpha: '0' is not a number in (0, 1]" \
           "--ekf-iterations 1.5|--ekf-iterations: '1.5' is not a whole number" \
           "--sigma-iterations 0|--sigma-iterations: '0' is not a number in \[1, 100\]" \
           "--outlier-threshold nan|--outlier-threshold: 'nan' is not a number in (0, 1000]" \
           "--divergence-nis-per-row -1|--divergence-nis-per-row: '-1' is not a number in \[0, 1000\]" \
           "--quarantine maybe|--quarantine: 'maybe' is not on or off"; do
  args=${bad%%|*}; want=${bad#*|}
  # shellcheck disable=SC2086
  err=$("$build/estimators/snake-estimate" "$work/log.csv" $args 2>&1); rc=$?
  [ "$rc" = 2 ] && grep -q -- "$want" <<<"$err" || fail "bad $args: exit $rc: $err"
done
err=$("$build/estimators/snake-estimate" "$work/log.csv" --filter hierarchical --ssukf-alpha 0.5 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "do not apply to --filter hierarchical" <<<"$err" || fail "hierarchical with a pose option: exit $rc: $err"
err=$("$build/estimators/snake-estimate" "$work/log.csv" --body-frame tail 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "\-\-body-frame: 'tail' is not one of virtual_chassis" <<<"$err" || fail "bad --body-frame: exit $rc: $err"
err=$("$build/estimators/snake-estimate" "$work/log.csv" --profile best 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "\-\-profile: 'best' is not thesis or refined" <<<"$err" || fail "bad --profile: exit $rc: $err"
err=$("$build/estimators/snake-estimate" "$work/log.csv" --filter hierarchical --profile refined 2>&1); rc=$?
[ "$rc" = 2 ] && grep -q "\-\-filter hierarchical has none" <<<"$err" || fail "--profile with hierarchical: exit $rc: $err"
# snaked's telemetry log (schema version 2, daemon/README.md) holding the same data: the CSV log's
# rows as feedback rows (NA -> NULL) and its commands as commands rows. snake-estimate must give
# the same estimates, byte for byte, from either file.
to_sqlite() {  # to_sqlite CSV DB VERSION
  /usr/bin/python3 - "$1" "$2" "$3" <<'PY'
import csv, sqlite3, sys
src, dst, version = sys.argv[1], sys.argv[2], sys.argv[3]
db = sqlite3.connect(dst)
imu = "" if version == "1" else ", accel_x_m_s2 REAL, accel_y_m_s2 REAL, accel_z_m_s2 REAL, gyro_x_rad_s REAL, gyro_y_rad_s REAL, gyro_z_rad_s REAL"
db.executescript(f"""
CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE feedback(id INTEGER PRIMARY KEY, time_s REAL NOT NULL, module INTEGER NOT NULL, position_rad REAL,
  velocity_rad_s REAL, torque_Nm REAL, current_A REAL, temperature_degC REAL, fault_mask INTEGER{imu});
CREATE TABLE commands(id INTEGER PRIMARY KEY, time_s REAL NOT NULL, module INTEGER NOT NULL, mode INTEGER,
  position_rad REAL, velocity_rad_s REAL, torque_Nm REAL);""")
db.execute("INSERT INTO meta VALUES('schema_version', ?)", (version,))
v = lambda x: None if x in ("", "NA") else float(x)
for row in csv.reader(line for line in open(src) if line.strip() and not line.startswith("#")):
    if row[0] == "t_s":
        continue
    t, m = float(row[0]), int(row[1])
    if version == "1":
        db.execute("INSERT INTO feedback(time_s, module, position_rad) VALUES(?, ?, ?)", (t, m, v(row[2])))
    else:
        db.execute("INSERT INTO feedback(time_s, module, position_rad, accel_x_m_s2, accel_y_m_s2, accel_z_m_s2, "
                   "gyro_x_rad_s, gyro_y_rad_s, gyro_z_rad_s) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?)",
                   (t, m, *[v(x) for x in row[2:9]]))
    if v(row[9]) is not None:
        db.execute("INSERT INTO commands(time_s, module, mode, position_rad) VALUES(?, ?, 1, ?)", (t, m, v(row[9])))
    # Commands that match no feedback row (a module that never answers, a time between steps):
    # the reader must pass over them.
    db.execute("INSERT INTO commands(time_s, module, mode, position_rad) VALUES(?, 40, 1, 0.5)", (t,))
    db.execute("INSERT INTO commands(time_s, module, mode, position_rad) VALUES(?, ?, 1, 0.5)", (t + 1e-4, m))
db.commit()
PY
}
# The log made harder first: module 3 has no rows in every 7th step, module 5's accelerometer is
# NA in every 5th, and every row with a joint angle has a commanded one (the joint plus 0.01 rad;
# snake-estimate uses the commands' rates in the steps where every module has one).
awk -F, -v OFS=, '/^#/ || /^t_s/ || NF == 0 { print; next }
  { if ($1 != last) { ++step; last = $1 }
    if ($2 == 3 && step % 7 == 0) next
    if ($2 == 5 && step % 5 == 0) { $4 = "NA"; $5 = "NA"; $6 = "NA" }
    if ($3 != "NA" && $3 != "") $10 = sprintf("%.6f", $3 + 0.01)
    print }' "$work/log.csv" > "$work/hard.csv"
[ "$(awk -F, '$1 ~ /^[0-9]/ && $10 ~ /^-?[0-9]/' "$work/hard.csv" | wc -l)" -gt 1000 ] || fail "the harder log has no commands"
to_sqlite "$work/hard.csv" "$work/log.sqlite" 2 || fail "could not write the sqlite copy of the log"
for filter in ssukf hierarchical; do
  "$build/estimators/snake-estimate" "$work/hard.csv" --filter "$filter" --out "$work/from-csv.csv" 2>/dev/null \
    || fail "$filter from csv"
  "$build/estimators/snake-estimate" "$work/log.sqlite" --filter "$filter" --out "$work/from-sqlite.csv" \
    2>"$work/sqlite.txt" || fail "$filter from sqlite: $(cat "$work/sqlite.txt")"
  # Field by field, numbers compared as numbers: sqlite keeps no -0.0 (it stores 0), so a printed
  # "-0.000000" may come back as "0.000000"; any other difference fails.
  paste -d '|' "$work/from-csv.csv" "$work/from-sqlite.csv" | awk -F'|' '{
      n = split($1, a, ","); k = split($2, b, ",");
      if (n != k) { print "line " NR ": " n " against " k " fields"; bad = 1; exit 1 }
      for (i = 1; i <= n; ++i) if (a[i] != b[i] && !(a[i] + 0 == b[i] + 0 && a[i] ~ /^-?[0-9.]+$/)) {
        print "line " NR " field " i ": " a[i] " against " b[i]; bad = 1; exit 1 } }
    END { exit bad }' > "$work/cmp.txt" \
    || fail "$filter: the telemetry log's estimates differ from the CSV log's: $(cat "$work/cmp.txt")"
  [ "$(wc -l < "$work/from-csv.csv")" = "$(wc -l < "$work/from-sqlite.csv")" ] || fail "$filter: row counts differ"
done
grep -q "snake-estimate: hierarchical over 8 modules" "$work/sqlite.txt" || fail "sqlite summary: $(cat "$work/sqlite.txt")"
# A version 1 log has no IMU columns: refused with the reason.
to_sqlite "$work/log.csv" "$work/v1.sqlite" 1 || fail "could not write the version 1 copy"
err=$("$build/estimators/snake-estimate" "$work/v1.sqlite" 2>&1); rc=$?
[ "$rc" = 1 ] && grep -q "v1.sqlite': schema_version 1; snake-estimate reads version 2 (version 1 has no IMU columns)" <<<"$err" \
  || fail "version 1 log: exit $rc: $err"
echo "snake-estimate CLI: OK (truth roll/pitch $t_roll/$t_pitch rad)"
