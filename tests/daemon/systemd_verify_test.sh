#!/usr/bin/env bash
# `systemd-analyze verify` on every unit of systemd/, failing on any warning about the units
# themselves; then the sysusers.d and tmpfiles.d snippets applied to a scratch root.
# Usage: systemd_verify_test.sh <systemd dir> [<build dir>]
# Exit status 77 (CTest's SKIP_RETURN_CODE) when systemd-analyze is not installed.
set -u
units_dir=$(cd "$1" && pwd)
build_dir=${2:-}

if ! command -v systemd-analyze >/dev/null 2>&1; then
  echo "SKIP: systemd-analyze is not installed (Debian: apt-get install systemd)"
  exit 77
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# The executables the units name do not exist at test time (/usr/bin/snaked), and verify
# rejects a unit whose command is not executable: copy each unit with every missing Exec*=
# executable rewritten to the built snaked (if any) or /bin/true.
rewrite_exec() {
  local src=$1 dst=$2
  : >"$dst"
  while IFS= read -r line || [[ -n $line ]]; do
    if [[ $line =~ ^(Exec[A-Za-z]*=)([-@:+!]*)(/[^[:space:]]+)(.*)$ ]]; then
      local key=${BASH_REMATCH[1]} prefix=${BASH_REMATCH[2]} exe=${BASH_REMATCH[3]} rest=${BASH_REMATCH[4]}
      if [[ ! -x $exe ]]; then
        local replacement=/bin/true
        if [[ $exe == */snaked && -n $build_dir && -x $build_dir/daemon/snaked ]]; then
          replacement=$build_dir/daemon/snaked
        fi
        echo "note: $(basename "$src"): $key$exe does not exist here; verified as $replacement"
        line="$key$prefix$replacement$rest"
      fi
    fi
    printf '%s\n' "$line" >>"$dst"
  done <"$src"
}

shopt -s nullglob
units=()
for unit in "$units_dir"/*.service "$units_dir"/*.socket "$units_dir"/*.timer; do
  name=$(basename "$unit")
  rewrite_exec "$unit" "$tmp/$name"
  if [[ $name == *@.* ]]; then
    # A template: also verify an instance, so %i is resolved (can0 for the CAN setup).
    instance=${name/@./@can0.}
    cp "$tmp/$name" "$tmp/$instance"
    units+=("$tmp/$instance")
  fi
  units+=("$tmp/$name")
done
if ((${#units[@]} == 0)); then
  fail "no units found in $units_dir"
  exit 1
fi

verify() {
  # --man=no: the Documentation= pages are not installed here. The environment variables keep
  # the output to the units' own problems.
  SYSTEMD_LOG_COLOR=0 SYSTEMD_LOG_LOCATION=0 systemd-analyze verify --man=no "$@" 2>&1
}

for unit in "${units[@]}"; do
  name=$(basename "$unit")
  output=$(verify "$unit")
  status=$?
  # Lines about other units (system targets pulled in as dependencies) are shown, not fatal.
  own=$(printf '%s\n' "$output" | grep -F -e "$name" -e "$tmp" || true)
  if ((status != 0)) || [[ -n $own ]]; then
    fail "systemd-analyze verify $name (status $status):"
    printf '%s\n' "$output" | sed 's/^/  /'
  else
    echo "ok: systemd-analyze verify $name"
    [[ -n $output ]] && printf '%s\n' "$output" | sed 's/^/  (other units) /'
  fi
done

# The hardening must not regress: systemd-analyze security's exposure of snaked.service (0..10,
# lower is better; 1.9 when written) must stay at or below 2.5. --threshold counts in tenths.
exposure=$(systemd-analyze security --offline=true "$tmp/snaked.service" 2>&1 | sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p')
if systemd-analyze security --offline=true --threshold=25 "$tmp/snaked.service" >/dev/null 2>&1; then
  echo "ok: snaked.service exposure $exposure (at most 2.5)"
else
  fail "snaked.service: systemd-analyze security exposure ${exposure:-unknown} is above 2.5"
fi

# The check must be able to fail: a copy with an unknown key has to produce a warning.
broken=$tmp/snaked-broken-copy.service
{ cat "$tmp/snaked.service"; printf '[Service]\nNoSuchSetting=1\n'; } >"$broken"
if ! verify "$broken" | grep -q "NoSuchSetting"; then
  fail "systemd-analyze verify reports nothing for an unknown key: this test could not catch a bad unit"
else
  echo "ok: an unknown key in a unit is reported"
fi

# What the issue requires of snaked.service, so a later edit cannot drop it silently.
service=$units_dir/snaked.service
for setting in '^Type=notify$' '^NotifyAccess=main$' '^WatchdogSec=' '^Restart=on-failure$' '^RestartSec=' \
  '^User=snaked$' '^Group=snaked$' '^StateDirectory=snaked$' '^RuntimeDirectory=snaked$' \
  '^ConfigurationDirectory=snaked$' '^ExecStart=/usr/bin/snaked --config \$\{CONFIGURATION_DIRECTORY\}/snaked.conf$' \
  '^ExecReload=/bin/kill -HUP \$MAINPID$' '^NoNewPrivileges=yes$' '^ProtectSystem=strict$' '^ProtectHome=yes$' \
  '^PrivateTmp=yes$' '^RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6 AF_CAN AF_NETLINK$' '^LimitRTPRIO=' \
  '^LimitMEMLOCK=infinity$' '^DevicePolicy=closed$' '^DeviceAllow=char-ttyS rw$' '^DeviceAllow=char-ttyUSB rw$' \
  '^CapabilityBoundingSet=$'; do
  grep -Eq "$setting" "$service" || fail "snaked.service lacks a line matching $setting"
done
setup=$units_dir/snaked-can-setup@.service
for setting in '^Type=oneshot$' '^RemainAfterExit=yes$' 'type can bitrate \$\{BITRATE\} restart-ms \$\{RESTART_MS\}' \
  '^ExecStart=/sbin/ip link set %i up$' '^EnvironmentFile=-'; do
  grep -Eq "$setting" "$setup" || fail "snaked-can-setup@.service lacks a line matching $setting"
done

# sysusers.d and tmpfiles.d, applied to a scratch root (nothing on this machine changes).
root=$tmp/root
mkdir -p "$root/etc"
if command -v systemd-sysusers >/dev/null 2>&1; then
  if systemd-sysusers --root="$root" "$units_dir/sysusers.d/snaked.conf" >"$tmp/sysusers.log" 2>&1 &&
    grep -q '^snaked:x:[0-9]*:[0-9]*:snaked robot control daemon:/var/lib/snaked:' "$root/etc/passwd" &&
    grep -q '^snaked:x:' "$root/etc/group"; then
    echo "ok: sysusers.d/snaked.conf creates user and group snaked"
  else
    fail "sysusers.d/snaked.conf:"
    cat "$tmp/sysusers.log" "$root/etc/passwd" "$root/etc/group" 2>/dev/null | sed 's/^/  /'
  fi
  if (($(id -u) != 0)); then
    echo "note: not root, so systemd-tmpfiles cannot chown to snaked; tmpfiles.d/snaked.conf not applied"
  elif command -v systemd-tmpfiles >/dev/null 2>&1; then
    if systemd-tmpfiles --root="$root" --create "$units_dir/tmpfiles.d/snaked.conf" >"$tmp/tmpfiles.log" 2>&1; then
      for d in var/lib/snaked var/lib/snaked/log var/lib/snaked/manifests run/snaked; do
        mode=$(stat -c %a "$root/$d" 2>/dev/null)
        [[ $mode == 750 ]] || fail "tmpfiles.d/snaked.conf: /$d has mode '${mode:-missing}', not 750"
      done
      echo "ok: tmpfiles.d/snaked.conf creates the directories"
    else
      fail "tmpfiles.d/snaked.conf:"
      sed 's/^/  /' "$tmp/tmpfiles.log"
    fi
  else
    echo "note: systemd-tmpfiles is not installed; tmpfiles.d/snaked.conf not applied"
  fi
else
  echo "note: systemd-sysusers is not installed; sysusers.d and tmpfiles.d snippets not applied"
fi

if ((failures > 0)); then
  echo "$failures failure(s)"
  exit 1
fi
echo "systemd units: OK"
