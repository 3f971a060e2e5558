"""Map a bw_fil program-counter profile (BW_FIL_PROFILE) to the firmware's functions.

    python -m batwing_rig.fil_profile <firmware.elf> <profile.txt>
Prints the share of simulated CPU time per function, largest first.
"""

from __future__ import annotations

import bisect
import subprocess
import sys
from collections import Counter
from pathlib import Path


def function_shares(elf: Path, profile: Path) -> list[tuple[str, float]]:
    out = subprocess.run(['avr-nm', '-n', '-C', str(elf)], capture_output=True, text=True,
                         check=True).stdout
    syms = []
    for line in out.splitlines():
        parts = line.split(None, 2)
        if len(parts) == 3 and parts[1] in 'tTwW' and int(parts[0], 16) < 0x800000:
            syms.append((int(parts[0], 16), parts[2]))
    syms.sort()
    addrs = [a for a, _ in syms]
    counts: Counter[str] = Counter()
    for line in profile.read_text().splitlines():
        if line.startswith('#'):
            continue
        pc_hex, n = line.split()
        i = bisect.bisect_right(addrs, int(pc_hex, 16)) - 1
        counts[syms[i][1] if i >= 0 else '?'] += int(n)
    total = sum(counts.values()) or 1
    return [(name, n / total) for name, n in counts.most_common()]


RAMEND = 0x08FF  # ATmega328P: last SRAM address; the stack grows down from it


def stack_depth_bytes(profile: Path) -> int | None:
    """Deepest stack seen in the run: RAMEND - lowest SP ('# sp_min' line), None if absent."""
    for line in profile.read_text().splitlines():
        if line.startswith('# sp_min'):
            return RAMEND - int(line.split()[2], 16)
    return None


def main() -> None:
    for name, share in function_shares(Path(sys.argv[1]), Path(sys.argv[2]))[:25]:
        print(f'{100 * share:6.2f} %  {name}')
    print(f'stack depth: {stack_depth_bytes(Path(sys.argv[2]))} bytes')


if __name__ == '__main__':
    main()
