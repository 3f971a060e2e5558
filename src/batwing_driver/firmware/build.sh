#!/usr/bin/env bash
# Compiles the batwing firmware for the Arduino Uno with Debian's AVR toolchain (gcc-avr,
# avr-libc, arduino-core-avr, arduino-mk) and prints its flash and RAM use.
#   firmware/build.sh [OBJDIR]      default OBJDIR: firmware/batwing_fw/build-uno
#   BW_EXTRA_CPPFLAGS=-DBW_BAUD=1000000UL firmware/build.sh DIR    a variant (other baud)
# Last line: JSON {"elf":..., "flash_bytes":..., "flash_max":32256, "ram_bytes":..., ...}.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
objdir="${1:-$here/batwing_fw/build-uno}"
missing=()
for tool in avr-gcc avr-g++ avr-size make; do
  command -v "$tool" >/dev/null || missing+=("$tool")
done
[ -f /usr/share/arduino/Arduino.mk ] || missing+=("arduino-mk (/usr/share/arduino/Arduino.mk)")
[ -f /usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h ] \
  || missing+=("arduino-core-avr (Arduino.h)")
if [ ${#missing[@]} -gt 0 ]; then
  echo "error: AVR toolchain missing: ${missing[*]}" >&2
  echo "install: sudo apt-get install gcc-avr avr-libc arduino-core-avr arduino-mk" >&2
  exit 3
fi
mkdir -p "$objdir"
make -C "$here/batwing_fw" OBJDIR="$objdir" BW_EXTRA_CPPFLAGS="${BW_EXTRA_CPPFLAGS:-}" -j2 >"$objdir/make.log" 2>&1 || {
  tail -40 "$objdir/make.log" >&2
  echo "error: firmware build failed (log: $objdir/make.log)" >&2
  exit 1
}
elf="$objdir/batwing_fw.elf"
avr-size --mcu=atmega328p -C "$elf"
# text + data go to flash; data + bss are static RAM.
read -r text data bss _ < <(avr-size -A "$elf" | awk '
  $1==".text"{t=$2} $1==".data"{d=$2} $1==".bss"{b=$2} END{print t+0, d+0, b+0}')
flash=$((text + data))
ram=$((data + bss))
awk -v elf="$elf" -v f="$flash" -v r="$ram" 'BEGIN {
  printf "{\"elf\": \"%s\", \"flash_bytes\": %d, \"flash_max\": 32256, \"ram_bytes\": %d, ", elf, f, r
  printf "\"ram_max\": 2048, \"flash_pct\": %.1f, \"ram_pct\": %.1f}\n", 100 * f / 32256, 100 * r / 2048
}'
