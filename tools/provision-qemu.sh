#!/usr/bin/env bash
# Installs qemu-system-arm (Debian's package) when it is missing: the end-to-end tests boot the
# firmware binary on QEMU's netduinoplus2 (STM32F405). Uses sudo when not root.
set -euo pipefail
if command -v qemu-system-arm >/dev/null 2>&1; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "provision-qemu: qemu-system-arm is missing and apt-get is not available; install QEMU's ARM system emulator" >&2
    exit 1
fi
sudo=""
if [[ "$(id -u)" != 0 ]]; then sudo="sudo"; fi
echo "provision-qemu: installing qemu-system-arm" >&2
$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q qemu-system-arm >/dev/null \
    || { $sudo apt-get update -q >/dev/null && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q qemu-system-arm >/dev/null; }
qemu-system-arm --version | head -n 1 >&2
