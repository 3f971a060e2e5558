#!/usr/bin/env bash
# Builds the firmware-in-the-loop harness (bw_fil) on libsimavr + libsimavrparts.
#   firmware/simavr/build.sh [OUTDIR]     default OUTDIR: firmware/simavr/build
# Prints the path of the executable. Needs Debian's libsimavr-dev and libsimavrparts1.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/build}"
if [ ! -f /usr/include/simavr/sim_avr.h ] || [ ! -f /usr/include/simavr/parts/uart_pty.h ]; then
  echo "error: libsimavr-dev missing (sudo apt-get install libsimavr-dev libsimavrparts1)" >&2
  exit 3
fi
parts=/usr/lib/x86_64-linux-gnu/libsimavrparts.so.1
[ -e "$(dirname "$parts")/libsimavrparts.so" ] && parts=-lsimavrparts
mkdir -p "$out"
cc -std=gnu11 -O2 -Wall -Wextra -Werror -I/usr/include/simavr "$here/bw_fil.c" \
  -o "$out/bw_fil" -lsimavr $parts -lpthread -lutil
echo "$out/bw_fil"
