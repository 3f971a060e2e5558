"""Compiles the real Uno firmware with Debian's AVR toolchain (firmware/build.sh, arduino-mk)
and checks that it fits the ATmega328P. A missing toolchain is a failure, not a skip: the
lead's scripts/bootstrap.sh installs gcc-avr, avr-libc, arduino-core-avr and arduino-mk."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.process   # the firmware built with avr-gcc

FW = Path(__file__).resolve().parents[1] / 'firmware'
FLASH_MAX = 32 * 1024 - 512   # 32 KiB minus the 0.5 KiB optiboot bootloader
RAM_MAX = 2048
STACK_MARGIN = 512            # static RAM must leave this much for the stack


@pytest.mark.slow
def test_firmware_builds_for_the_uno_and_fits(tmp_path: Path) -> None:
    r = subprocess.run([str(FW / 'build.sh'), str(tmp_path / 'build-uno')],
                       capture_output=True, text=True, timeout=300)
    if r.returncode == 3:
        raise AssertionError(f'AVR toolchain missing, cannot build the firmware:\n{r.stderr}')
    assert r.returncode == 0, f'firmware build failed:\n{r.stdout}\n{r.stderr}'
    figures = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\nUno firmware: flash {figures['flash_bytes']} / {FLASH_MAX} B, "
          f"static RAM {figures['ram_bytes']} / {RAM_MAX} B")
    assert Path(figures['elf']).is_file()
    assert 4000 < figures['flash_bytes'] <= FLASH_MAX, figures
    assert 200 < figures['ram_bytes'] <= RAM_MAX - STACK_MARGIN, figures
    log = (tmp_path / 'build-uno' / 'make.log').read_text()
    ours = [ln for ln in log.splitlines() if 'warning' in ln
            and re.search(r'(bw_\w+\.(h|cpp)|batwing_fw\.ino)', ln)]
    assert not ours, 'warnings in the firmware sources:\n' + '\n'.join(ours)
    # The image really contains the protocol code and both interrupt handlers.
    syms = subprocess.run(['avr-nm', '-C', figures['elf']], capture_output=True, text=True,
                          check=True).stdout
    # ADC complete, Timer1 compare B (sample clock), INT0 (hall), the codec
    for name in ('__vector_21', '__vector_12', '__vector_1', 'bw::crc16'):
        assert name in syms, f'{name} missing from the firmware image'
