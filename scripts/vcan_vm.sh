#!/usr/bin/env bash
# Runs a command against real SocketCAN (vcan) on a machine whose kernel has no AF_CAN: boots
# Debian's own kernel under QEMU (software emulation, about 8 s), loads can, can-raw, can-dev
# and vcan, creates vcan0 (classic, MTU 16) and vcan1 (CAN FD, MTU 72), and runs the command in
# this machine's root file system (shared read-only over 9p). Prints the command's output and
# exits with its status. Recipe: ../shared/notes/vcan-in-qemu.md.
#
#   scripts/vcan_vm.sh [--work DIR] -- COMMAND [ARGS...]
#   e.g. scripts/vcan_vm.sh -- build/dev/tests/drivers/drivers_socketcan_bus_test
#
# Needs qemu-system-x86, busybox-static and cpio (installed when missing), and downloads the
# kernel package once into the work folder (default build/vcan-vm).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$repo/build/vcan-vm"
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="$2"; shift 2 ;;
    --) shift; break ;;
    *) echo "vcan_vm.sh: unknown option '$1' (expected --work DIR or -- COMMAND)" >&2; exit 2 ;;
  esac
done
[ $# -gt 0 ] || { echo "vcan_vm.sh: no command given" >&2; exit 2; }

need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
[ -x /bin/busybox ] || need+=(busybox-static)
command -v cpio >/dev/null || need+=(cpio)
if [ ${#need[@]} -gt 0 ]; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
fi

mkdir -p "$work"
if ! ls "$work"/kernel/boot/vmlinuz-* >/dev/null 2>&1; then
  pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
  [ -n "$pkg" ] || { echo "vcan_vm.sh: cannot find the kernel package of linux-image-amd64" >&2; exit 1; }
  (cd "$work" && rm -f linux-image-*.deb && apt-get download "$pkg" >/dev/null 2>&1 && dpkg -x linux-image-*.deb kernel)
fi
kernel=$(ls "$work"/kernel/boot/vmlinuz-* | head -n 1)
mods=$(ls -d "$work"/kernel/lib/modules/* | head -n 1)/kernel

# The initramfs: busybox, the modules, and an init that runs the command chrooted in the host.
root="$work/initramfs"
rm -rf "$root" && mkdir -p "$root"/{bin,mods,host,proc,sys,dev}
cp /bin/busybox "$root/bin/busybox"
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko \
         drivers/virtio/virtio_ring.ko drivers/virtio/virtio.ko drivers/virtio/virtio_pci_modern_dev.ko \
         drivers/virtio/virtio_pci_legacy_dev.ko drivers/virtio/virtio_pci.ko fs/netfs/netfs.ko \
         fs/fscache/fscache.ko net/9p/9pnet.ko net/9p/9pnet_virtio.ko fs/9p/9p.ko; do
  if [ -f "$mods/$m" ]; then cp "$mods/$m" "$root/mods/"; fi
done
printf '%q ' "$@" > "$root/command"
cat > "$root/init" <<INIT
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
for m in can can-raw can-dev vcan virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci netfs fscache 9pnet 9pnet_virtio 9p; do
  [ -f /mods/\$m.ko ] && insmod /mods/\$m.ko 2>/dev/null
done
mount -t 9p -o trans=virtio,version=9p2000.L,ro host /host || { echo "VCAN_VM: 9p mount failed"; poweroff -f; }
mount -t proc proc /host/proc; mount -t sysfs sys /host/sys; mount -t devtmpfs dev /host/dev
mount -t tmpfs tmp /host/tmp
chroot /host /bin/sh -c 'ip link add dev vcan0 type vcan && ip link set vcan0 mtu 16 && ip link set vcan0 up && ip link add dev vcan1 type vcan && ip link set vcan1 mtu 72 && ip link set vcan1 up && ip link set lo up'
echo "VCAN_VM: start"
chroot /host /bin/sh -c "cd '$repo' && \$(cat /command)"
echo "VCAN_VM: exit=\$?"
poweroff -f
INIT
chmod +x "$root/init"
(cd "$root" && find . | cpio -o -H newc 2>/dev/null | gzip -1 > "$work/initramfs.gz")

log="$work/console.log"
qemu-system-x86_64 -m 1024 -smp 2 -nographic -no-reboot -kernel "$kernel" -initrd "$work/initramfs.gz" \
  -append "console=ttyS0 panic=-1 loglevel=3 quiet" \
  -virtfs local,path=/,mount_tag=host,security_model=none,readonly=on > "$log" 2>&1 || true
sed -n '/VCAN_VM: start/,/VCAN_VM: exit=/p' "$log" | sed '1d;$d'
status=$(sed -n 's/.*VCAN_VM: exit=\([0-9]*\).*/\1/p' "$log" | tail -n 1)
if [ -z "$status" ]; then
  echo "vcan_vm.sh: the VM did not run the command; console log: $log" >&2
  tail -n 20 "$log" >&2
  exit 1
fi
exit "$status"
