#!/usr/bin/env bash
# End-to-end emulator runs: the real-time CPU cost of 32 modules at 1 kHz, and the speed of
# 16 modules in simulated time. Medians of the per-second status lines.
#   bench/sim_e2e.sh BUILD_DIR [SECONDS]
set -euo pipefail
build="${1:?usage: bench/sim_e2e.sh BUILD_DIR [SECONDS]}"
secs="${2:-10}"
sim="$build/vcan_sim/snake-sim"
median() { sort -g | awk '{a[NR]=$1} END {if (NR == 0) {print "n/a"} else if (NR % 2) {print a[(NR+1)/2]} else {print (a[NR/2]+a[NR/2+1])/2}}'; }

echo "== real time, 32 modules, ${secs}s (status cpu = whole process, % of one core)"
"$sim" --modules 32 --duration "$secs" --status-period 1 2>&1 | tee /tmp/snake-sim-rt.log | tail -n 2
cpu=$(grep -o 'cpu=[0-9.]*' /tmp/snake-sim-rt.log | cut -d= -f2 | tail -n +2 | median)
echo "median cpu: ${cpu}% of one core (target: at most 25%)"

echo "== real time, 32 modules with UDP, TCP, serial and the CAN hub, ${secs}s"
"$sim" --modules 32 --duration "$secs" --status-period 1 --udp 127.0.7.10 --udp-port 27900 \
  --discovery-port 27901 --tcp --tcp-port 27902 --serial /tmp/snake-sim-bench.tty \
  --can-hub /tmp/snake-sim-bench.sock 2>&1 | tee /tmp/snake-sim-rt2.log | tail -n 1
cpu2=$(grep -o 'cpu=[0-9.]*' /tmp/snake-sim-rt2.log | cut -d= -f2 | tail -n +2 | median)
echo "median cpu: ${cpu2}% of one core"

fast_secs=$((secs * 20))
echo "== simulated time, 16 modules, ${fast_secs}s of simulated time"
"$sim" --modules 16 --fast --duration "$fast_secs" --status-period 10 2>&1 | tee /tmp/snake-sim-fast.log | tail -n 2
rate=$(grep -o ' x[0-9.]*' /tmp/snake-sim-fast.log | tr -d ' x' | median)
echo "median speed: ${rate}x real time (target: at least 50x)"
