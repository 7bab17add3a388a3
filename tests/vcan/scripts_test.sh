#!/usr/bin/env bash
# tests/vcan/run and run-in-vm fail loudly, never pass silently: bad arguments, a kernel package
# that cannot be had, and a VM that does not report all give a non-zero status and the reason.
# QEMU and apt-cache are stubbed (no VM boots here); the default suite runs this (label unit).
#   scripts_test.sh SOURCE_DIR
set -uo pipefail
src="$1"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
source "$src/tests/utilities/expect.sh"  # expect STATUS PATTERN -- COMMAND..., $fails

expect 2 "no command given" -- "$src/tests/vcan/run-in-vm"
expect 2 "unknown option '--bogus'" -- "$src/tests/vcan/run-in-vm" --bogus -- true
expect 2 "is not a folder" -- "$src/tests/vcan/run-in-vm" --writable "$tmp/none" -- true
expect 2 "is not NAME=VALUE" -- "$src/tests/vcan/run-in-vm" --env NOVALUE -- true
expect 2 "usage: tests/vcan/run BUILD_DIR" -- "$src/tests/vcan/run"
expect 2 "is not a configured build folder" -- "$src/tests/vcan/run" "$tmp"
mkdir -p "$tmp/build" && touch "$tmp/build/CTestTestfile.cmake"
expect 2 "SNAKE_VCAN_MODE='sometimes'" -- env SNAKE_VCAN_MODE=sometimes "$src/tests/vcan/run" "$tmp/build"

# Stubs: a qemu that boots nothing, an apt-cache that knows no kernel package.
mkdir -p "$tmp/bin"
printf '#!/bin/sh\necho "qemu stub: no guest"\nexit 1\n' > "$tmp/bin/qemu-system-x86_64"
printf '#!/bin/sh\nexit 0\n' > "$tmp/bin/apt-cache"
printf '#!/bin/sh\ncat > /dev/null\n' > "$tmp/bin/cpio"
chmod +x "$tmp/bin/"*
if [ -x /bin/busybox ]; then
  expect 125 "knows no kernel package" -- env PATH="$tmp/bin:$PATH" SNAKE_VCAN_VM_CACHE="$tmp/cache1" \
    "$src/tests/vcan/run-in-vm" -- true
  # A cached kernel whose VM never reports: exit 125, and the run says so in its banner.
  k="$tmp/cache2/kernel"
  mkdir -p "$k/boot" && touch "$k/boot/vmlinuz-6.1.0-stub-amd64"
  for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko \
           drivers/virtio/virtio_ring.ko drivers/virtio/virtio.ko drivers/virtio/virtio_pci_modern_dev.ko \
           drivers/virtio/virtio_pci_legacy_dev.ko drivers/virtio/virtio_pci.ko fs/netfs/netfs.ko \
           fs/fscache/fscache.ko net/9p/9pnet.ko net/9p/9pnet_virtio.ko fs/9p/9p.ko; do
    mkdir -p "$(dirname "$k/lib/modules/6.1.0-stub-amd64/kernel/$m")" && touch "$k/lib/modules/6.1.0-stub-amd64/kernel/$m"
  done
  expect 125 "did not report the command's exit status" -- env PATH="$tmp/bin:$PATH" SNAKE_VCAN_VM_CACHE="$tmp/cache2" \
    "$src/tests/vcan/run-in-vm" -- true
  expect 125 "did NOT run on this machine" -- env PATH="$tmp/bin:$PATH" SNAKE_VCAN_VM_CACHE="$tmp/cache2" SNAKE_VCAN_MODE=vm \
    "$src/tests/vcan/run" "$tmp/build"
  # A module missing from the kernel package is named.
  rm "$k/lib/modules/6.1.0-stub-amd64/kernel/drivers/net/can/vcan.ko"
  expect 125 "the kernel package has no drivers/net/can/vcan.ko" -- env PATH="$tmp/bin:$PATH" \
    SNAKE_VCAN_VM_CACHE="$tmp/cache2" "$src/tests/vcan/run-in-vm" -- true
else
  echo "FAIL: /bin/busybox missing (busybox-static; setup.sh test installs it)"; fails=$((fails + 1))
fi
[ "$fails" -eq 0 ] && echo "all passed" || { echo "$fails failed"; exit 1; }
