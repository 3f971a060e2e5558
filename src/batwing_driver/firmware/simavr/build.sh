#!/usr/bin/env bash
# Builds the firmware-in-the-loop harness (bw_fil) on libsimavr.
#   firmware/simavr/build.sh [OUTDIR]     default OUTDIR: firmware/simavr/build
# Prints the path of the executable. Needs Debian's libsimavr-dev.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/build}"
if [ ! -f /usr/include/simavr/sim_avr.h ]; then
  echo "error: libsimavr-dev missing (sudo apt-get install libsimavr-dev)" >&2
  exit 3
fi
mkdir -p "$out"
cc -std=gnu11 -O2 -Wall -Wextra -Werror -I/usr/include/simavr "$here/bw_fil.c" \
  -o "$out/bw_fil" -lsimavr -lutil
echo "$out/bw_fil"
