#!/usr/bin/env bash
# snake-estimators-accuracy --quick (1 trial of 10 s): the markdown, CSV and SVG are written,
# the SVG is an SVG with plotted lines, the CSV has every table's rows with finite numbers, and
# bad options stop it with a non-zero exit and a message naming the option. The numbers
# themselves are not judged here (the full run is the benchmark, scripts/setup.sh accuracy).
#   tests/tools/accuracy_smoke_test.sh BUILD_DIR
set -uo pipefail
build="${1:?usage: accuracy_smoke_test.sh BUILD_DIR}"
prog="$build/bench/snake-estimators-accuracy"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

[ -x "$prog" ] || fail "$prog is not built"
"$prog" --quick --out "$work/out" >"$work/stdout.txt" 2>"$work/stderr.txt" \
  || fail "--quick: exit $?: $(tail -n 20 "$work/stderr.txt")"

md="$work/out/accuracy_tables.md"
csv="$work/out/accuracy.csv"
svg="$work/out/fig_4_5_4_6.svg"
for f in "$md" "$csv" "$svg"; do [ -s "$f" ] || fail "missing or empty: $f"; done

# Markdown: every table's heading, and the same text on stdout.
for h in "Table 4.1" "Table 4.2" "Table 4.3" "Table 4.4" "Table 4.5" "Table 4.6" "Fig. 4.9" "EST-9" "EST-10" \
         "Acceptance bands"; do
  grep -q "^## $h" "$md" || fail "markdown has no '$h' section"
done
cmp -s "$md" "$work/stdout.txt" || fail "stdout differs from accuracy_tables.md"

# SVG: well-formed enough to be one.
head -c 4 "$svg" | grep -q "<svg" || fail "SVG does not start with <svg: $(head -c 80 "$svg")"
grep -q "<polyline" "$svg" || fail "SVG has no polyline"
tail -n 1 "$svg" | grep -q "</svg>" || fail "SVG does not end with </svg>"
[ "$(grep -c "<svg" "$svg")" = 1 ] || fail "SVG has more than one <svg"

# CSV: header, expected rows, finite values where status is ok.
[ "$(head -n 1 "$csv")" = "table,condition,metric,value,unit,thesis,status" ] || fail "CSV header: $(head -n 1 "$csv")"
for row in "4.1,EKF,roll_mae" "4.1,UKF,pitch_mae" "4.1,SSUKF,yaw_mae" "4.2,SSUKF,roll_mae" \
           "4.3,baseline,roll_mae" "4.3,missing_25,roll_mae" "4.3,missing_50,pitch_mae" "4.3,missing_75,yaw_mae" \
           "4.4,missing_4_modules,roll_mae" "4.4,missing_4_modules,module7_joint_mae" \
           "4.4,missing_4_modules,module7_joint_inside_3sigma" "4.4,missing_4_modules,module7_joint_max_error" \
           "4.5,od_off,roll_mae" "4.5,od_on,roll_mae" "4.5,clean,roll_mae" \
           "4.6,head_fixed,roll_mae" "4.6,head_orientation_com,roll_mae" "4.6,virtual_chassis,roll_mae" \
           "4.6,shape_matching,roll_mae" "4.9,imus_1,yaw_drift" "4.9,imus_16,roll_mae" \
           "EST-9,no_encoders,joint_mae" "EST-10,SSUKF,step_wall_time" "EST-10,EKF,step_wall_time" \
           "bands,EST-1,met" "bands,EST-8,met" "bands,EST-10,met"; do
  grep -q "^$row," "$csv" || fail "CSV has no row $row"
done
for n in $(seq 1 16); do grep -q "^4.9,imus_$n,roll_mae," "$csv" || fail "CSV has no Fig. 4.9 row for $n IMUs"; done
bad=$(awk -F, 'NR > 1 {
    if (NF != 7) { print "line " NR ": " NF " fields"; next }
    if ($7 == "ok" && $4 !~ /^-?[0-9]+(\.[0-9]+)?(e[-+]?[0-9]+)?$/) print "line " NR ": value " $4
    if ($7 != "ok" && $7 != "not_run") print "line " NR ": status " $7
  }' "$csv")
[ -z "$bad" ] || fail "CSV: $bad"
grep -q "^bands,EST-1,met,[01],bool,,ok$" "$csv" || fail "EST-1 band row: $(grep "^bands,EST-1," "$csv")"
grep -q "^Profile: \*\*thesis\*\*" "$md" || fail "the default run does not say it is the thesis profile"
# EST-8's seed resampling: one seed (--quick) has no spread, so every draw is that seed.
for m in yaw_drift_loglog_slope_1_8_bootstrap_se yaw_drift_loglog_slope_8_16_bootstrap_se; do
  grep -q "^4.9,all,$m,0,1,,ok$" "$csv" || fail "one seed: $m is not 0: $(grep "^4.9,all,$m," "$csv")"
done
grep -Eq "^4.9,all,yaw_drift_slopes_in_band_bootstrap_fraction,[01],fraction,,ok$" "$csv" \
  || fail "one seed: the in-band fraction is not 0 or 1: $(grep "in_band_bootstrap" "$csv")"
grep -q "^Seeds resampled (2000 draws with replacement from the 1 seed," "$md" || fail "Fig. 4.9 does not report the resampling"
# Two seeds: the draws mix them, so both spreads are positive and the share is a fraction.
"$prog" --seeds 2 --duration 5 --out "$work/two_seeds" >/dev/null 2>&1 || fail "--seeds 2 --duration 5 failed"
two="$work/two_seeds/accuracy.csv"
for m in yaw_drift_loglog_slope_1_8_bootstrap_se yaw_drift_loglog_slope_8_16_bootstrap_se; do
  awk -F, -v m="$m" '$1 == "4.9" && $3 == m && $7 == "ok" && $4 > 0 { found = 1 } END { exit !found }' "$two" \
    || fail "two seeds: $m is not positive: $(grep ",$m," "$two")"
done
awk -F, '$3 == "yaw_drift_slopes_in_band_bootstrap_fraction" && $4 >= 0 && $4 <= 1 { found = 1 } END { exit !found }' "$two" \
  || fail "two seeds: the in-band fraction is not in [0, 1]: $(grep in_band_bootstrap "$two")"
grep -q "^Seeds resampled (2000 draws with replacement from the 2 seeds," "$work/two_seeds/accuracy_tables.md" \
  || fail "two seeds: Fig. 4.9 does not report the resampling of 2 seeds"

# The refined profile: the same tables, and it says so (5 s trial: its options, not its numbers).
"$prog" --quick --duration 5 --profile refined --out "$work/refined" >/dev/null 2>"$work/stderr_refined.txt" \
  || fail "--profile refined: exit $?: $(tail -n 20 "$work/stderr_refined.txt")"
grep -q "^Profile: \*\*refined\*\*" "$work/refined/accuracy_tables.md" || fail "the refined run does not say so"
grep -q "^## Acceptance bands" "$work/refined/accuracy_tables.md" || fail "the refined run has no band summary"

# Another baseline filter and overrides on top of the profile: the report names both.
"$prog" --quick --duration 5 --profile refined --baseline ukf --ssukf-alpha 0.3 --sigma-iterations 2 \
  --shape-step 0 --out "$work/ukf" >/dev/null 2>"$work/stderr_ukf.txt" \
  || fail "--baseline ukf: exit $?: $(tail -n 20 "$work/stderr_ukf.txt")"
umd="$work/ukf/accuracy_tables.md"
grep -q "^## Table 4.3: UKF," "$umd" || fail "--baseline ukf: Table 4.3's heading does not name the UKF"
# The filter each configuration ran (the progress lines): the baseline's rows run the UKF, and
# Tables 4.1-4.2 keep their own filters.
for id in missing_25 modules_removed flipped_od_on frame_head_fixed imus_8 no_encoders; do
  grep -Eq "^  $id +ukf " "$work/stderr_ukf.txt" || fail "--baseline ukf: $id did not run the UKF: $(grep " $id " "$work/stderr_ukf.txt")"
done
grep -Eq "^  ssukf_no_adjustment +ssukf " "$work/stderr_ukf.txt" || fail "--baseline ukf: Table 4.2's SSUKF row did not run the SSUKF"
grep -Eq "^  ekf +ekf " "$work/stderr_ukf.txt" || fail "--baseline ukf: Table 4.1's EKF row did not run the EKF"
grep -q "^| Baseline .*| 3.2 / 3.8 / 11.3 " "$umd" || fail "--baseline ukf: the baseline rows do not show the thesis's UKF numbers"
grep -q "^| EST-1 *| UKF baseline" "$umd" || fail "--baseline ukf: EST-1 is not judged on the UKF"
grep -q "^| UKF .*EST-1 " "$umd" || fail "--baseline ukf: Table 4.1's EST-1 verdict is not on the UKF row"
grep -q "^\*\*Overrides\*\* .*ssukf_alpha = 0.3, sigma_iterations = 2, shape_step_s = 0 (the filter's dt)" "$umd" \
  || fail "--baseline ukf: the overrides are not named: $(grep -i override "$umd")"

# Bad options: non-zero exit and a message that names the option.
check_bad() {
  local name="$1"; shift
  local err rc
  err=$("$prog" "$@" 2>&1 >/dev/null); rc=$?
  [ "$rc" -ne 0 ] || fail "'$*': exit 0"
  grep -q -- "$name" <<<"$err" || fail "'$*': message does not name $name: $err"
}
check_bad "--rate" --rate abc --out "$work/bad"
check_bad "--rate" --rate 30 --out "$work/bad"
check_bad "--seeds" --seeds 0 --out "$work/bad"
check_bad "--duration" --duration -3 --out "$work/bad"
check_bad "--bogus" --bogus --out "$work/bad"
check_bad "--profile" --profile fast --out "$work/bad"
check_bad "--out" --quick --out
check_bad "--baseline" --baseline kalman --out "$work/bad"
check_bad "--ssukf-alpha" --ssukf-alpha 0 --out "$work/bad"
check_bad "--ukf-alpha" --ukf-alpha 1.5 --out "$work/bad"
check_bad "--ukf-beta" --ukf-beta -1 --out "$work/bad"
# Refused by the filter itself (its centre weight), before any trial: the message names the setting.
check_bad "ukf_alpha = 0.5" --ukf-alpha 0.5 --out "$work/bad"
check_bad "--ekf-iterations" --ekf-iterations 0 --out "$work/bad"
check_bad "--sigma-iterations" --sigma-iterations 11 --out "$work/bad"
check_bad "--shape-step" --shape-step -0.01 --out "$work/bad"
check_bad "--joint-sigma-floor" --joint-sigma-floor 91 --out "$work/bad"
[ ! -e "$work/bad" ] || fail "a rejected command line still wrote $work/bad"

echo "snake-estimators-accuracy smoke: OK ($(grep -c . "$csv") CSV lines)"
