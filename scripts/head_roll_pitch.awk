# The head module's (module 0) ZYX roll and pitch, in rad, at the last row of a snake-sim truth
# CSV (columns: t_s, module, x, y, z, ..., qw, qx, qy, qz in 9-12). One copy for every script
# that compares an estimate with the truth.
#   awk -F, -f scripts/head_roll_pitch.awk truth.csv   ->   "ROLL PITCH"
$2 == "0" { w = $9; x = $10; y = $11; z = $12 }
END {
  s = 2 * (w * y - z * x); if (s > 1) s = 1; if (s < -1) s = -1;
  printf "%.6f %.6f\n", atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)), atan2(s, sqrt(1 - s * s))
}
