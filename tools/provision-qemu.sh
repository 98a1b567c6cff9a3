#!/usr/bin/env bash
# Installs qemu-system-arm (Debian's package) when it is missing: the end-to-end tests boot the
# firmware binary on QEMU's netduinoplus2 (STM32F405). Uses sudo when not root.
#
# A fresh machine often runs apt in its first minutes (unattended upgrades, its own
# provisioning), and apt refuses at once while another apt holds the dpkg or the package
# lists' lock. So each apt step waits for the lock, saying so, for at most
# ADAPTIGRIP_APT_LOCK_WAIT_S seconds (default 600), before it fails.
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
wait_limit_s="${ADAPTIGRIP_APT_LOCK_WAIT_S:-600}"

# Runs apt-get with the given arguments; while it fails because another process holds an apt
# lock, waits and tries again, up to wait_limit_s in all. Returns 1 (with apt's error) when
# apt fails otherwise, 2 when the lock was not released in time.
apt_waiting() {
    local waited=0 log
    log="$(mktemp)"
    while true; do
        # apt's own wait for the dpkg lock (DPkg::Lock::Timeout) covers install; the loop
        # covers the lists' lock of `update` and an apt that does not honour the option.
        if $sudo env DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=10 -q "$@" >"$log" 2>&1; then
            rm -f "$log"
            return 0
        fi
        if ! grep -q "Could not get lock\|Unable to lock\|is held by process" "$log"; then
            cat "$log" >&2
            rm -f "$log"
            return 1
        fi
        if (( waited >= wait_limit_s )); then
            echo "provision-qemu: another apt process still holds its lock after ${waited} s; giving up (raise ADAPTIGRIP_APT_LOCK_WAIT_S, or wait for it and run make qemu again):" >&2
            tail -n 2 "$log" >&2
            rm -f "$log"
            return 2
        fi
        if (( waited == 0 )); then
            echo "provision-qemu: another apt process holds its lock ($(grep -m1 -o 'held by process [0-9]* ([^)]*)' "$log" || echo 'see below')); waiting for it, at most ${wait_limit_s} s" >&2
        fi
        sleep 5
        waited=$((waited + 15))
    done
}

echo "provision-qemu: installing qemu-system-arm" >&2
status=0
apt_waiting install -y qemu-system-arm || status=$?
if (( status == 1 )); then
    # Most often the package lists are missing or stale on a fresh machine.
    apt_waiting update && apt_waiting install -y qemu-system-arm
elif (( status != 0 )); then
    exit 1
fi
qemu-system-arm --version | head -n 1 >&2
