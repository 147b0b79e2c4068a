#!/usr/bin/env bash
# Sets up the micro-VM that runs the SocketCAN/vcan tests (this host's kernel has no SocketCAN).
# Idempotent and fast once done. Prints the kernel image path on stdout (its only stdout line);
# progress goes to stderr.
#
#   tools/vm/setup-vm.sh
#
# It ensures:
#   - Debian packages: qemu-system-x86, busybox-static, can-utils (cansend/candump), kmod
#     (depmod on the host, modprobe in the guest), iproute2 (ip in the guest). As root it installs
#     them; otherwise it prints the exact apt-get command and exits 1.
#   - vng (PyPI virtme-ng, pinned below) in the repo's .venv (created when missing).
#   - a Debian kernel (linux-image-<ver>) unpacked under $VM_CACHE/<ver>, with depmod run.
#
# Environment:
#   VM_CACHE           kernel cache folder (default: <repo>/build/vm/kernel)
#   VM_KERNEL_VERSION  e.g. 6.1.0-58-amd64; default: the one already cached, else the one that
#                      Debian's linux-image-amd64 currently depends on
#   VM_VENV            the venv to put vng into (default: <repo>/.venv)
set -euo pipefail

VNG_VERSION=1.42
PKGS=(qemu-system-x86 busybox-static can-utils kmod iproute2)

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
repo=$(cd "$here/../.." && pwd -P)
cache=${VM_CACHE:-$repo/build/vm/kernel}
venv=${VM_VENV:-$repo/.venv}
export DEBIAN_FRONTEND=noninteractive

log() { echo "setup-vm: $*" >&2; }
die() { echo "setup-vm: ERROR: $*" >&2; exit 1; }
is_root() { [ "$(id -u)" -eq 0 ]; }

apt_updated=0
apt_update() {
    [ "$apt_updated" = 1 ] && return 0
    is_root || return 1
    log "apt-get update"
    apt-get -o DPkg::Lock::Timeout=900 update -qq >&2 || return 1
    apt_updated=1
}

# One setup at a time (parallel vm-run calls on a fresh machine).
mkdir -p "$cache"
exec 9>"$cache/.lock"
flock 9

# ---- 1. Debian packages ---------------------------------------------------------------------
missing=()
for p in "${PKGS[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    if is_root; then
        apt_update || die "apt-get update failed"
        log "installing Debian packages: ${missing[*]}"
        apt-get -o DPkg::Lock::Timeout=900 install -y -qq --no-install-recommends "${missing[@]}" >&2 \
            || die "apt-get install ${missing[*]} failed"
    else
        echo "setup-vm: missing Debian packages. Run: sudo apt-get install -y --no-install-recommends ${missing[*]}" >&2
        exit 1
    fi
fi
command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 not found after install"
DEPMOD=$(command -v depmod || echo /sbin/depmod)
[ -x "$DEPMOD" ] || die "depmod not found (package kmod)"

# ---- 2. vng (virtme-ng) in the repo's venv --------------------------------------------------
if [ ! -x "$venv/bin/vng" ] || [ "$("$venv/bin/vng" --version 2>/dev/null)" != "virtme-ng $VNG_VERSION" ]; then
    if [ ! -x "$venv/bin/python" ]; then
        log "creating venv $venv"
        python3 -m venv "$venv" >&2 || die "python3 -m venv $venv failed"
    fi
    log "pip install virtme-ng==$VNG_VERSION into $venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check "virtme-ng==$VNG_VERSION" >&2 \
        || die "pip install virtme-ng==$VNG_VERSION failed"
fi

# ---- 3. kernel ------------------------------------------------------------------------------
kernel_ok() { # $1 = version
    [ -f "$cache/$1/boot/vmlinuz-$1" ] && [ -f "$cache/$1/lib/modules/$1/modules.dep.bin" ] \
        && [ -f "$cache/$1/.complete" ]
}

ver=${VM_KERNEL_VERSION:-}
if [ -z "$ver" ] && [ -f "$cache/current" ]; then
    ver=$(cat "$cache/current")
    kernel_ok "$ver" || ver=""
fi
if [ -z "$ver" ]; then
    resolve() { apt-cache depends linux-image-amd64 2>/dev/null \
        | sed -n 's/^ *Depends: linux-image-\([0-9][^ ]*-amd64\)$/\1/p' | head -n1; }
    ver=$(resolve || true)
    if [ -z "$ver" ]; then
        apt_update || die "cannot resolve the Debian kernel (apt lists missing?). Run: sudo apt-get update"
        ver=$(resolve || true)
    fi
    [ -n "$ver" ] || die "apt-cache depends linux-image-amd64 names no linux-image-*-amd64"
fi

if ! kernel_ok "$ver"; then
    t0=$(date +%s)
    work=$(mktemp -d "$cache/.tmp.XXXXXX")
    trap 'rm -rf "$work"' EXIT
    log "downloading linux-image-$ver"
    # -o APT::Sandbox::User=root: the _apt user may not be able to write into $work.
    dl() { (cd "$work" && apt-get download -q -o APT::Sandbox::User=root "linux-image-$ver" >&2); }
    if ! dl; then
        apt_update || die "apt-get download linux-image-$ver failed. Run: sudo apt-get update"
        dl || die "apt-get download linux-image-$ver failed"
    fi
    deb=$(ls "$work"/linux-image-*.deb)
    log "unpacking $(basename "$deb")"
    mkdir -p "$work/root"
    # Leave out big module trees the guest never loads (GPU, media, sound, wireless, USB, SCSI...).
    dpkg-deb --fsys-tarfile "$deb" | tar -x -C "$work/root" \
        --exclude='*/kernel/sound' \
        --exclude='*/kernel/drivers/gpu' --exclude='*/kernel/drivers/media' \
        --exclude='*/kernel/drivers/net/wireless' --exclude='*/kernel/drivers/net/ethernet' \
        --exclude='*/kernel/drivers/infiniband' --exclude='*/kernel/drivers/staging' \
        --exclude='*/kernel/drivers/scsi' --exclude='*/kernel/drivers/usb' \
        --exclude='*/kernel/drivers/iio' --exclude='*/kernel/drivers/comedi' \
        --exclude='*/kernel/drivers/isdn' --exclude='*/kernel/drivers/mtd' \
        --exclude='*/kernel/net/wireless' --exclude='*/kernel/net/mac80211' \
        --exclude='*/kernel/net/bluetooth' --exclude='*/kernel/drivers/bluetooth' \
        || die "unpacking $deb failed"
    rm -f "$deb"
    [ -f "$work/root/boot/vmlinuz-$ver" ] || die "no boot/vmlinuz-$ver in the package"
    for m in vcan can can-raw; do
        find "$work/root/lib/modules/$ver" -name "$m.ko*" | grep -q . || die "module $m missing from linux-image-$ver"
    done
    "$DEPMOD" -b "$work/root" "$ver" || die "depmod failed"
    touch "$work/root/.complete"
    rm -rf "${cache:?}/$ver"
    mv "$work/root" "$cache/$ver"
    rm -rf "$work"
    trap - EXIT
    log "kernel $ver ready in $cache/$ver ($(( $(date +%s) - t0 )) s)"
fi
echo "$ver" >"$cache/current.tmp" && mv -f "$cache/current.tmp" "$cache/current"
echo "$cache/$ver/boot/vmlinuz-$ver"
