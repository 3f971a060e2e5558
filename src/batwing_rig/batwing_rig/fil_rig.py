"""The real firmware on the hardware-free rig's physics: simavr runs batwing_fw.elf, and
batwing_driver.rig.plant.RigPlant (motors, 58:1 gearbox, crank, batwing_sim's wing load, ACS712
sensors) turns the firmware's PWM into crank motion, motor currents and hall pulses, in lock-step
in simulated time. The firmware's UART is a pty the driver can open like a board.

    python src/batwing_driver/firmware/simavr/fil_rig.py [--elf ELF] [--harness BW_FIL]
prints the pty path, then runs until interrupted. Build the ELF and harness first (or let this
script build them into a temporary directory).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import fil  # noqa: E402


class PlantBridge:
    """plant callback for FirmwareInTheLoop: firmware drive in, ADC counts and hall level out.

    The drive of the two motors is their mean duty (the firmware drives them in unison); the
    hall sensor is low for one step when the crank passes theta = 0 (the magnet)."""

    def __init__(self, plant: object) -> None:
        self.plant = plant
        self.prev_theta = 0.0
        self.pulses = 0
        self.last = None

    def __call__(self, sim_us: int, up_permille: int, down_permille: int) -> tuple[int, int, bool]:
        duty = 0.5 * (up_permille + down_permille) / 1000.0
        enabled = up_permille != 0 or down_permille != 0
        out = self.plant.step_to(sim_us / 1e6, None, duty, enabled)  # type: ignore[attr-defined]
        theta = out.phase_rad
        wrapped = theta < self.prev_theta - math.pi  # passed 2 pi -> 0 going forward
        self.prev_theta = theta
        if wrapped:
            self.pulses += 1
        self.last = out
        return out.adc_up, out.adc_down, not wrapped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--elf', type=Path)
    ap.add_argument('--harness', type=Path)
    ap.add_argument('--step-us', type=int, default=2000)
    args = ap.parse_args()
    from batwing_driver.rig.plant import RigPlant  # the driver package's plant

    with tempfile.TemporaryDirectory(prefix='bw_fil_rig_') as tmp_dir:
        tmp = Path(tmp_dir)
        elf = args.elf
        if elf is None:
            subprocess.run([str(HERE.parent / 'build.sh'), str(tmp / 'fw')], check=True,
                           capture_output=True)
            elf = tmp / 'fw' / 'batwing_fw.elf'
        harness = args.harness or fil.build_harness(tmp / 'fil')
        bridge = PlantBridge(RigPlant())
        with fil.FirmwareInTheLoop(elf, harness, plant=bridge, step_us=args.step_us) as sim:
            print(sim.port, flush=True)
            try:
                while sim.alive():
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass


if __name__ == '__main__':
    main()
