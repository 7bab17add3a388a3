#!/usr/bin/env bash
# snaked set-up script: installs the Debian 12 packages the project needs (only those that are
# missing), configures a CMake preset, builds it, and then runs the requested job.
#
#   scripts/setup.sh demo            main job (see README.md)
#   scripts/setup.sh test            build and run every test of the default suite, then the
#                                    vcan suite (tests/vcan/run: real SocketCAN, on this
#                                    machine's vcan or in a QEMU VM; not for --preset asan;
#                                    SNAKE_VCAN=skip leaves it out, and says so)
#   scripts/setup.sh build           install, configure and build only
#   scripts/setup.sh fuzz [SECONDS]  build the fuzz preset (clang + libFuzzer), run each target
#   scripts/setup.sh bench           build the release preset and run the benchmarks
#   scripts/setup.sh accuracy        build the release preset and run the pose filters' accuracy
#                                    benchmark (thesis Tables 4.1-4.6, Fig. 4.9, bands EST-1..10;
#                                    about two minutes) in both profiles: accuracy_tables.md,
#                                    accuracy.csv and fig_4_5_4_6.svg in the --out directory's
#                                    thesis/ (the spec's readings) and refined/ (snaked's refinements)
#
# Options (after the job):
#   --preset NAME   CMake preset (default: dev; fuzz uses "fuzz", bench and accuracy "release")
#   --werror        treat warnings as errors (also on when SNAKE_WERROR=ON or CI is set)
#   --jobs N        parallel build jobs (default: number of cores)
#   --out DIR       accuracy: output directory (default: build/<preset>/accuracy)
#
# The script is idempotent: re-running it only rebuilds what changed.
set -euo pipefail

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo_root"

job="${1:-}"
[ $# -gt 0 ] && shift
preset=""
werror="${SNAKE_WERROR:-}"
if [ -n "${CI:-}" ] && [ -z "$werror" ]; then werror=ON; fi
jobs="$(nproc 2>/dev/null || echo 2)"
fuzz_seconds=60
accuracy_out=""

die() { echo "setup.sh: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
  case "$1" in
    --preset) [ $# -ge 2 ] || die "--preset needs a name"; preset="$2"; shift 2 ;;
    --werror) werror=ON; shift ;;
    --jobs) [ $# -ge 2 ] || die "--jobs needs a number"; jobs="$2"; shift 2 ;;
    --out) [ $# -ge 2 ] || die "--out needs a directory"; accuracy_out="$2"; shift 2 ;;
    [0-9]*) [ "$job" = fuzz ] || die "unexpected argument '$1'"; fuzz_seconds="$1"; shift ;;
    *) die "unknown option '$1' (see the header of scripts/setup.sh)" ;;
  esac
done

case "$job" in
  demo|test|build) preset="${preset:-dev}" ;;
  fuzz) preset="${preset:-fuzz}" ;;
  bench|accuracy) preset="${preset:-release}" ;;
  ""|-h|--help) sed -n '2,24p' "$0"; exit 0 ;;
  *) die "unknown job '$job': expected demo, test, build, fuzz, bench or accuracy" ;;
esac
case "$job" in
  accuracy) ;;
  *) [ -z "$accuracy_out" ] || die "--out is an option of the accuracy job only" ;;
esac

# Debian packages. Everything comes from Debian 12; nothing is downloaded at build time.
packages=(
  cmake ninja-build g++ pkg-config
  libboost-dev libeigen3-dev libprotobuf-dev protobuf-compiler libsqlite3-dev
  libgtest-dev libgmock-dev libbenchmark-dev libsystemd-dev can-utils
)
if [ "$preset" = fuzz ]; then packages+=(clang libclang-rt-14-dev); fi
# The vcan suite: QEMU, busybox and cpio for its VM, python-can for its interoperability test.
if [ "$job" = test ]; then packages+=(qemu-system-x86 busybox-static cpio python3-can); fi
# The machine's wake-up latency (bench/timer_latency.sh), the floor under the loop's numbers.
if [ "$job" = bench ]; then packages+=(rt-tests); fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup.sh: installing missing Debian packages: ${missing[*]}"
  sudo_cmd=()
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || die "need root or sudo to install: ${missing[*]}"
    sudo_cmd=(sudo)
  fi
  "${sudo_cmd[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends \
    "${missing[@]}"
fi

configure_args=(--preset "$preset")
if [ "$werror" = ON ] || [ "$werror" = 1 ]; then
  configure_args+=(-DSNAKE_WERROR=ON)
else
  configure_args+=(-DSNAKE_WERROR=OFF)
fi
echo "setup.sh: configuring preset '$preset' (SNAKE_WERROR=${werror:-OFF})"
cmake "${configure_args[@]}" >/dev/null
echo "setup.sh: building preset '$preset' with $jobs jobs"
cmake --build --preset "$preset" --parallel "$jobs"

build_dir="build/$preset"
case "$job" in
  build) ;;
  demo)
    exec scripts/demo.sh "$build_dir" ;;
  test)
    ctest --preset "$preset" --parallel "$jobs"
    if [ "$preset" = asan ]; then
      echo "setup.sh: the vcan suite runs with the dev preset only (its end-to-end tests hold real-time deadlines)"
    elif [ "${SNAKE_VCAN:-}" = skip ]; then
      echo "setup.sh: SNAKE_VCAN=skip: the vcan suite (real SocketCAN) was NOT run" >&2
    else
      tests/vcan/run "$build_dir"
    fi ;;
  fuzz)
    exec scripts/fuzz.sh "$build_dir" "$fuzz_seconds" ;;
  bench)
    for b in snake_bench snake_sim_bench snake_estimators_bench snake_estimators_thermal_bench snake_estimators_gait_ekf_bench snake_estimators_attitude_bench snake_estimators_filter_bench snake_gaits_bench snake_compliance_bench snake_low_impedance_bench snake_pipe_navigation_bench snake_scripting_bench snake_telemetry_log_bench; do
      "$build_dir/bench/$b" --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
    done
    "$build_dir/bench/snake-can-bench" --runs 5
    # The UDP group cycle at 1 kHz for 60 s, busy-polling and then sleeping (drivers/README.md
    # says why they differ on a VM). A missed target is reported, and the other benchmarks run.
    BUSY_POLL=1 bench/udp_e2e.sh "$build_dir" 60 1000 || echo "setup.sh: UDP benchmark (busy-polling): targets not met"
    BUSY_POLL=0 bench/udp_e2e.sh "$build_dir" 60 1000 || echo "setup.sh: UDP benchmark (sleeping): targets not met"
    bench/timer_latency.sh 60 1000 || echo "setup.sh: timer latency: cyclictest failed"
    exec bench/sim_e2e.sh "$build_dir" 10 ;;
  accuracy)
    out="${accuracy_out:-$build_dir/accuracy}"
    "$build_dir/bench/snake-estimators-accuracy" --profile thesis --out "$out/thesis"
    exec "$build_dir/bench/snake-estimators-accuracy" --profile refined --out "$out/refined" ;;
esac
