#!/usr/bin/env bash
# Installs the Debian packages the build needs, when missing. As root it installs them; otherwise
# it prints the exact command and fails.
set -euo pipefail
pkgs=(gcc-arm-none-eabi libnewlib-arm-none-eabi libglib2.0-0 iproute2 qemu-system-arm libeigen3-dev g++ clang
      libclang-rt-dev)
missing=()
for p in "${pkgs[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing Debian packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get -o DPkg::Lock::Timeout=900 update -qq
    apt-get -o DPkg::Lock::Timeout=900 install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
    echo "setup: missing Debian packages. Run: sudo apt-get install -y ${missing[*]}" >&2
    exit 1
fi
