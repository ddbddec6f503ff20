#!/usr/bin/env bash
# Installs the Debian packages that parts of the test suite need, when any is missing:
#   postgresql                                   ankle sweep's multi-machine storage (tests start their own server)
#   gcc-avr avr-libc arduino-core-avr arduino-mk the firmware for the Arduino Uno (make firmware)
#   arduino                                      the Arduino Servo library (not in arduino-core-avr)
#   simavr libsimavr-dev                         the firmware run in an AVR simulator
#   chromium chromium-driver                     the browser live view, tested headless
# Needs root (or sudo). Without these the tests that need them skip with the reason, except under
# CI=true, where a skip is a failure.
set -euo pipefail
PACKAGES=(postgresql gcc-avr avr-libc arduino-core-avr arduino-mk arduino simavr libsimavr-dev chromium chromium-driver)
missing=()
for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "system-packages.sh: installing ${missing[*]}"
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
