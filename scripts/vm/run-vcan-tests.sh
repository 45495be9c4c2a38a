#!/usr/bin/env bash
# Run the real-SocketCAN (vcan) tests: `pytest -m vcan tests/vcan [ARGS...]`.
#
# Usage: scripts/vm/run-vcan-tests.sh [pytest args...]
#
# If this machine's kernel has CAN (AF_CAN raw sockets work and vcan0 exists or can be
# created), pytest runs directly on the host. Otherwise (e.g. the project's CI machines,
# whose kernel lacks CONFIG_CAN), a throw-away QEMU VM is booted with a stock Debian kernel
# and a busybox initramfs; it shares the host's root file system over 9p, chroots into it,
# creates vcan0 and runs the same pytest command with the project's venv python. The
# guest's console is streamed to stdout and the script exits with pytest's exit status
# (non-zero if the guest never reported one: crash, timeout, ...). See docs/guide/vcan.md.
#
# Environment knobs:
#   GYRO_VM_CACHE    cache dir for kernel + initramfs (default: <project>/.vm, git-ignored)
#   GYRO_VM_TIMEOUT  seconds before the VM is killed (default: 600; the suite takes 150-320 s under TCG, longer on a loaded machine)
#   GYRO_VM_CPUS     guest CPUs (default: 2)      GYRO_VM_MEM  guest MiB (default: 1024)
#   GYRO_VM_FORCE=1  use the VM even if the host has CAN
#   GYRO_VM_KERNEL   Debian kernel package to use (default: resolved from linux-image-amd64)
#   GYRO_VM_DEBUG=1  show kernel boot messages (no quiet/loglevel=0)
#   PYTHON           python to run pytest with (default: <project>/.venv/bin/python)
set -euo pipefail

SCRIPT_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
PROJECT=$(cd "$SCRIPT_DIR/../.." && pwd)
CACHE=${GYRO_VM_CACHE:-$PROJECT/.vm}
TIMEOUT=${GYRO_VM_TIMEOUT:-600}
CPUS=${GYRO_VM_CPUS:-2}
MEM=${GYRO_VM_MEM:-1024}
PYTHON=${PYTHON:-$PROJECT/.venv/bin/python}

# The guest modules we need; their dependencies are resolved from the modules' .modinfo.
WANTED_MODULES="virtio_pci 9pnet_virtio 9p can_raw vcan"
APT_PACKAGES="qemu-system-x86 busybox-static cpio iproute2"

log() { printf 'run-vcan-tests: %s\n' "$*" >&2; }
die() { log "ERROR: $*"; exit 2; }

t_start=$(date +%s.%N)
elapsed() { awk -v a="$t_start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }

[ -x "$PYTHON" ] || die "no python at $PYTHON (run 'make setup' or set PYTHON=)"

# Run a command as root (directly, or via non-interactive sudo).
as_root() {
    if [ "$(id -u)" -eq 0 ]; then "$@"
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then sudo -n "$@"
    else return 1
    fi
}

# ---------------------------------------------------------------------------------------
# 1. The host already has CAN? Then no VM.
# ---------------------------------------------------------------------------------------
host_has_can() {
    "$PYTHON" -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' \
        2>/dev/null || return 1
    if [ ! -e /sys/class/net/vcan0 ]; then
        as_root modprobe vcan 2>/dev/null || true
        as_root ip link add dev vcan0 type vcan 2>/dev/null || return 1
    fi
    # IFF_UP (0x1) in the interface flags
    if [ $(( $(cat /sys/class/net/vcan0/flags 2>/dev/null || echo 0) & 1 )) -eq 0 ]; then
        as_root ip link set up vcan0 2>/dev/null || return 1
    fi
    return 0
}

if [ "${GYRO_VM_FORCE:-0}" != 1 ] && host_has_can; then
    log "host kernel has CAN and vcan0 is up: running pytest on the host (GYRO_VM_FORCE=1 for the VM)"
    cd "$PROJECT"
    exec "$PYTHON" -m pytest -m vcan tests/vcan "$@"
fi

# ---------------------------------------------------------------------------------------
# 2. Host tools (apt), kernel package, initramfs -- all cached, under a lock.
# ---------------------------------------------------------------------------------------
[ "$(dpkg --print-architecture 2>/dev/null || true)" = amd64 ] \
    || die "the VM harness supports Debian/Ubuntu amd64 hosts only (needs apt, dpkg, qemu-system-x86_64)"

ensure_packages() {
    local missing=() p
    for p in $APT_PACKAGES; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    log "installing ${missing[*]} (apt-get, --no-install-recommends)"
    export DEBIAN_FRONTEND=noninteractive
    if ! as_root apt-get install -y -q --no-install-recommends "${missing[@]}" >&2; then
        log "apt-get install failed; refreshing package lists (apt-get update) and retrying"
        as_root apt-get update -q >&2 || die "apt-get update failed (need root or passwordless sudo)"
        as_root apt-get install -y -q --no-install-recommends "${missing[@]}" >&2 \
            || die "could not install ${missing[*]}"
    fi
}

# Name of the kernel package linux-image-amd64 currently points at, e.g. linux-image-6.1.0-58-amd64.
resolve_kernel_pkg() {
    apt-cache depends linux-image-amd64 2>/dev/null \
        | awk '!found && $1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ { print $2; found = 1 }'
}

# Fetch the kernel package and keep only vmlinuz and the .ko files we need (uncompressed).
fetch_kernel() {
    local pkg=$1 dir=$CACHE/kernel/$1 tmp deb rel m
    [ -f "$dir/.complete" ] && return 0
    log "fetching $pkg (apt-get download; unpacked with dpkg-deb -x, not installed)"
    rm -rf "$dir"
    mkdir -p "$CACHE/kernel"
    tmp=$(mktemp -d "$CACHE/kernel/.tmp.XXXXXX")
    # Let apt's sandbox user write the .deb (avoids the "download is performed unsandboxed" warning).
    chmod 0755 "$tmp"; getent passwd _apt >/dev/null && chown _apt "$tmp" 2>/dev/null || true
    if ! (cd "$tmp" && apt-get download -q "$pkg" >&2); then
        log "apt-get download $pkg failed; refreshing package lists and retrying"
        as_root apt-get update -q >&2 || true
        pkg=$(resolve_kernel_pkg); [ -n "$pkg" ] || die "cannot resolve the kernel package"
        dir=$CACHE/kernel/$pkg
        (cd "$tmp" && apt-get download -q "$pkg" >&2) || die "apt-get download $pkg failed"
    fi
    deb=$(ls "$tmp"/*.deb)
    dpkg-deb -x "$deb" "$tmp/root"
    rel=$(ls "$tmp/root/lib/modules" | head -n1)
    [ -n "$rel" ] && [ -f "$tmp/root/boot/vmlinuz-$rel" ] || die "unexpected layout in $deb"
    mkdir -p "$tmp/out/modules"
    cp "$tmp/root/boot/vmlinuz-$rel" "$tmp/out/vmlinuz"
    echo "$rel" >"$tmp/out/release"
    # Index: module name (dashes -> underscores) -> file.
    (cd "$tmp/root/lib/modules/$rel" && find kernel -name '*.ko*') | while read -r rel_path; do
        m=${rel_path##*/}; m=${m%%.ko*}; printf '%s %s\n' "${m//-/_}" "$rel_path"
    done >"$tmp/index"
    local order=() seen=" "
    add_module() {  # depth-first: dependencies first
        local name=${1//-/_} path file deps d
        case "$seen" in *" $name "*) return 0 ;; esac
        seen+="$name "
        path=$(awk -v n="$name" '$1 == n { print $2; exit }' "$tmp/index")
        if [ -z "$path" ]; then
            grep -q "/${name}.ko\$\|/${1}.ko\$" "$tmp/root/lib/modules/$rel/modules.builtin" 2>/dev/null \
                && return 0   # built into the kernel
            die "module $1 not found in $pkg"
        fi
        file=$tmp/out/modules/$name.ko
        case "$path" in
            *.ko) cp "$tmp/root/lib/modules/$rel/$path" "$file" ;;
            *.ko.xz) xz -dc "$tmp/root/lib/modules/$rel/$path" >"$file" ;;
            *.ko.zst) zstd -dcq "$tmp/root/lib/modules/$rel/$path" >"$file" ;;
            *.ko.gz) gzip -dc "$tmp/root/lib/modules/$rel/$path" >"$file" ;;
            *) die "unknown module format: $path" ;;
        esac
        deps=$(LC_ALL=C tr '\0' '\n' <"$file" | LC_ALL=C sed -n 's/^depends=//p')
        deps=${deps%%$'\n'*}
        for d in ${deps//,/ }; do add_module "$d"; done
        order+=("$name")
    }
    for m in $WANTED_MODULES; do add_module "$m"; done
    printf '%s\n' "${order[@]}" >"$tmp/out/modules/order"
    rm -rf "$dir"
    mv "$tmp/out" "$dir"
    touch "$dir/.complete"
    rm -rf "$tmp"
    # Older kernels are no longer needed.
    find "$CACHE/kernel" -mindepth 1 -maxdepth 1 -type d ! -name "$pkg" ! -name '.tmp.*' -exec rm -rf {} + 2>/dev/null || true
    log "kernel $rel ready in $dir (modules: $(tr '\n' ' ' <"$dir/modules/order"))"
    KERNEL_PKG=$pkg
}

# (Re)build the initramfs when init.sh, busybox or the kernel's modules changed.
build_initramfs() {
    local kdir=$1 key out=$CACHE/initramfs.cpio.gz tmp busybox
    busybox=/bin/busybox   # from busybox-static: no shared libraries needed in the initramfs
    key=$( { sha256sum "$SCRIPT_DIR/init.sh" "$busybox" "$kdir/modules/"*; echo "format 2"; } | sha256sum | cut -d' ' -f1)
    if [ -f "$out" ] && [ "$(cat "$CACHE/initramfs.key" 2>/dev/null)" = "$key" ]; then
        return 0
    fi
    log "building initramfs"
    tmp=$(mktemp -d "$CACHE/.initramfs.XXXXXX")
    mkdir -p "$tmp/root/bin" "$tmp/root/lib/modules" "$tmp/root/proc" "$tmp/root/sys" \
             "$tmp/root/dev" "$tmp/root/mnt"
    cp "$busybox" "$tmp/root/bin/busybox"
    ln -s busybox "$tmp/root/bin/sh"   # /init's interpreter; the other applets are linked at boot
    cp "$SCRIPT_DIR/init.sh" "$tmp/root/init"
    chmod 0755 "$tmp/root/init" "$tmp/root/bin/busybox"
    cp "$kdir/modules/"* "$tmp/root/lib/modules/"
    (cd "$tmp/root" && find . | cpio -o -H newc --quiet | gzip -1) >"$tmp/initramfs.cpio.gz"
    mv -f "$tmp/initramfs.cpio.gz" "$out"
    echo "$key" >"$CACHE/initramfs.key"
    rm -rf "$tmp"
}

mkdir -p "$CACHE"
exec 9>"$CACHE/.lock"
flock 9
ensure_packages
KERNEL_PKG=${GYRO_VM_KERNEL:-$(resolve_kernel_pkg)}
if [ -z "$KERNEL_PKG" ]; then
    # No package lists (fresh container) or offline: refresh once, else use a cached kernel.
    as_root apt-get update -q >&2 || true
    KERNEL_PKG=$(resolve_kernel_pkg)
    if [ -z "$KERNEL_PKG" ]; then
        KERNEL_PKG=$(ls -t "$CACHE/kernel" 2>/dev/null | head -n1)
        [ -n "$KERNEL_PKG" ] || die "cannot resolve the Debian kernel package (apt-cache depends linux-image-amd64)"
        log "apt has no kernel package; using cached $KERNEL_PKG"
    fi
fi
fetch_kernel "$KERNEL_PKG"
KDIR=$CACHE/kernel/$KERNEL_PKG
build_initramfs "$KDIR"
flock -u 9

# ---------------------------------------------------------------------------------------
# 3. Boot the VM and run the tests in it.
# ---------------------------------------------------------------------------------------
mkdir -p "$CACHE/runs"
find "$CACHE/runs" -mindepth 1 -maxdepth 1 -type d -mmin +60 -exec rm -rf {} + 2>/dev/null || true
RUNDIR=$(mktemp -d "$CACHE/runs/run.XXXXXX")
cleanup() { rm -rf "$RUNDIR"; }
trap cleanup EXIT
case "$RUNDIR" in
    *[[:space:]]*) die "cache path must not contain whitespace: $RUNDIR" ;;
    /run/*|/proc/*|/sys/*|/dev/*) die "cache dir must be on the host's real file system, not $CACHE (the guest mounts its own /run, /proc, /sys, /dev)" ;;
esac
case "$PROJECT" in
    /run/*|/proc/*|/sys/*|/dev/*) die "the project must not live under /run, /proc, /sys or /dev for the VM" ;;
esac
mkdir -p "$RUNDIR/tmp"
# As root, 9p "passthrough" keeps file ownership exact; a non-root QEMU cannot chown, so "none".
[ "$(id -u)" -eq 0 ] && sec_model=passthrough || sec_model=none

columns=${COLUMNS:-}
[ -z "$columns" ] && [ -t 1 ] && columns=$(tput cols 2>/dev/null || true)
[ -t 1 ] && colors=1 || colors=0
{
    echo '#!/bin/bash'
    echo "# generated by run-vcan-tests.sh; run by the VM's /init inside the chroot"
    [ -n "$columns" ] && printf 'export COLUMNS=%q\n' "$columns"
    printf 'export PY_COLORS=%q\n' "$colors"
    [ -n "${MPLBACKEND:-}" ] && printf 'export MPLBACKEND=%q\n' "$MPLBACKEND"
    printf 'exec /bin/bash %q %q %q %q' "$SCRIPT_DIR/guest.sh" "$RUNDIR" "$PROJECT" "$PYTHON"
    [ $# -gt 0 ] && printf ' %q' "$@"
    echo
} >"$RUNDIR/cmd"

# qboot (shipped with QEMU) boots -kernel directly and prints nothing; SeaBIOS is slower under
# TCG and writes terminal escapes (screen clear, line-wrap off) to the serial console.
firmware=()
if [ -f /usr/share/qemu/qboot.rom ] && [ "${GYRO_VM_SEABIOS:-0}" != 1 ]; then
    firmware=(-bios /usr/share/qemu/qboot.rom)
else
    firmware=(-fw_cfg "name=etc/sercon-port,string=0")
fi
kernel_log="quiet loglevel=0"
[ "${GYRO_VM_DEBUG:-0}" = 1 ] && kernel_log="loglevel=7"
log "booting VM (kernel $(cat "$KDIR/release"), TCG, ${CPUS} CPUs, ${MEM} MiB, timeout ${TIMEOUT}s); prepared in $(elapsed)s"
qemu_rc=0
# --foreground: keep QEMU in the terminal's process group so Ctrl-C reaches it.
# stdin from /dev/null: QEMU leaves the terminal alone and the guest gets no input.
timeout --foreground -k 10 "$TIMEOUT" \
    qemu-system-x86_64 \
        -nodefaults -no-user-config -nographic -no-reboot \
        "${firmware[@]}" \
        -accel tcg,thread=multi -cpu max -m "$MEM" -smp "$CPUS" \
        -serial stdio -monitor none -nic none \
        -kernel "$KDIR/vmlinuz" -initrd "$CACHE/initramfs.cpio.gz" \
        -append "console=ttyS0 $kernel_log panic=-1 mitigations=off gyrorun=$RUNDIR" \
        -virtfs "local,path=/,mount_tag=host,security_model=$sec_model,id=host,multidevs=remap" \
        </dev/null || qemu_rc=$?

if [ "$qemu_rc" -eq 124 ] || [ "$qemu_rc" -eq 137 ]; then
    log "VM killed after the ${TIMEOUT}s timeout (GYRO_VM_TIMEOUT)"
elif [ "$qemu_rc" -ne 0 ]; then
    log "qemu exited with status $qemu_rc"
fi

if [ -f "$RUNDIR/status" ]; then
    status=$(cat "$RUNDIR/status")
    [[ "$status" =~ ^[0-9]+$ ]] || { log "garbled guest status '$status'"; status=2; }
    log "guest pytest exit status $status; total $(elapsed)s"
    exit "$status"
fi
log "ERROR: the guest wrote no exit status (crashed, timed out or failed to boot); total $(elapsed)s"
exit 3
