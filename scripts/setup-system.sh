#!/usr/bin/env bash
# Install the Debian packages softcath's tests need, skipping those already there:
# the AVR toolchain and simavr (firmware, hardware-in-the-loop tests), avrdude
# and the Arduino Mega's stock bootloader (arduino-core-avr: flashing, tested
# through that bootloader in simavr) and
# Chromium (browser tests of the teleoperation page).
set -euo pipefail

PACKAGES=(gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config chromium
          avrdude arduino-core-avr)

missing=()
for pkg in "${PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$pkg")
    fi
done

if [ ${#missing[@]} -eq 0 ]; then
    echo "setup-system: all Debian packages present"
    exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then SUDO="sudo"; else
        echo "setup-system: need root (or sudo) to install: ${missing[*]}" >&2
        exit 1
    fi
fi
echo "setup-system: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
