"""``batwing-fake-rig --backend simavr`` (or ``--firmware-in-the-loop``): the real Uno firmware
behind the rig's pty, a :class:`~batwing_rig.backend.RigBackend` registered as ``simavr``.

Instead of the Python firmware emulation (:mod:`.firmware`), the firmware image built from
batwing_driver's ``firmware/batwing_fw`` runs in simavr (``firmware/simavr/bw_fil.c``, driven by
:mod:`batwing_rig.fil`) in lock-step with :class:`~.plant.RigPlant` in simulated time:
every ``step_us`` of simulated time the harness hands the plant the firmware's L298N drive and
takes back the two ADC inputs (the plant's ACS712 counts) and the crank hall level. The
firmware's USART is a pty; as with the Python rig, a stable symlink (``<dir>/ttyBATWING0``)
points at it, so driver_node opens it exactly like a board.

The ELF and the harness are built from the installed firmware tree
(:func:`batwing_rig.fil.firmware_dir`: ``share/batwing_driver/firmware``, or
``$BATWING_FIRMWARE_DIR``) once per source version into a cache (``$BATWING_FIL_CACHE`` or
``~/.cache/batwing/fil/<hash of the sources>``), under a file lock so that concurrent rigs
build once.

Control socket (``<dir>/control.sock``, one text line in, one JSON line out):

    state          harness, plant and drive state (JSON)
    unplug [S]     close the pty (the host's device gets EIO) and remove the link
    replug         a new pty, link back
    reset          MCU reset (the firmware reboots and sends Hello)

``--reset-on-open [BOOT_S]``: each open of the port by the host resets the MCU and keeps it
BOOT_S of simulated time in the bootloader (the harness's ``B``), as an Uno's DTR auto-reset.
    quit           exit

The Python emulation's line faults (garbage, noise, truncate, silent) are not offered: they
would need a relay between the harness's pty and the host.
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
import math
import os
from pathlib import Path
import select
import subprocess
import sys
import time
from typing import Any

from batwing_common import limits
from batwing_rig import fil
from batwing_rig.backend import (Backend, Command, answer_pending, link_port, register,
                                 replug_if_due, unlink_port)
from batwing_rig.control import ParentWatch, PortOpenWatch, listen_control
from batwing_rig.plant import PlantConfig, RigPlant, wing_events


class FilBackendError(RuntimeError):
    """The firmware-in-the-loop rig could not be built or started."""


def source_hash(firmware: Path | None = None) -> str:
    """Hash of everything the ELF and the harness are built from."""
    fw = firmware or fil.firmware_dir()
    h = hashlib.sha256()
    files = sorted(p for p in (fw / 'batwing_fw').iterdir()
                   if p.is_file() and not p.name.startswith('.'))
    files += [fw / 'build.sh', fw / 'simavr' / 'bw_fil.c', fw / 'simavr' / 'build.sh']
    for p in files:
        h.update(p.name.encode() + b'\0' + p.read_bytes() + b'\0')
    h.update(os.environ.get('BW_EXTRA_CPPFLAGS', '').encode())
    return h.hexdigest()[:16]


def ensure_images(cache: str | None = None) -> tuple[Path, Path, bool]:
    """The firmware ELF and bw_fil for the current sources: (elf, harness, built_now)."""
    root = Path(cache or os.environ.get('BATWING_FIL_CACHE') or
                Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache')) / 'batwing'
                / 'fil')
    fw = fil.firmware_dir()
    out = root / source_hash(fw)
    elf, harness = out / 'fw' / 'batwing_fw.elf', out / 'fil' / 'bw_fil'
    out.mkdir(parents=True, exist_ok=True)
    with open(out / '.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)       # one build per version, concurrent rigs wait
        if elf.is_file() and harness.is_file():
            return elf, harness, False
        for cmd in ([str(fw / 'build.sh'), str(out / 'fw')],
                    [str(fw / 'simavr' / 'build.sh'), str(out / 'fil')]):
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            if r.returncode != 0:
                raise FilBackendError(f'{" ".join(cmd)} failed ({r.returncode}):\n'
                                      f'{r.stderr[-2000:]}')
        return elf, harness, True


class PlantBridge:
    """The lock-step plant callback: firmware drive in, ADC counts and hall level out.

    Both motors get the same drive from the firmware; the plant takes their mean duty. The hall
    output is low for one step when the crank passes theta = 0 (the magnet). Runs in the
    harness reader's thread; the attributes read by ``state`` are plain values."""

    def __init__(self, plant: RigPlant) -> None:
        self.plant = plant
        self.prev_theta = 0.0
        self.pulses = 0
        self.pulse_us: list[int] = []           # sim times of the latest hall pulses
        self.sim_us = 0
        self.drive = (0, 0)
        self.driving_since_us: int | None = None
        self.stopped_at_us: int | None = None   # sim time the drive last went to zero

    def __call__(self, sim_us: int, up_permille: int, down_permille: int) -> tuple[int, int,
                                                                                   bool]:
        duty = 0.5 * (up_permille + down_permille) / 1000.0
        enabled = up_permille != 0 or down_permille != 0
        if enabled and self.driving_since_us is None:
            self.driving_since_us = sim_us
        elif not enabled and self.driving_since_us is not None:
            self.driving_since_us = None
            self.stopped_at_us = sim_us
        self.sim_us = sim_us
        self.drive = (up_permille, down_permille)
        out = self.plant.step_to(sim_us / 1e6, None, duty, enabled)
        theta = out.phase_rad
        wrapped = theta < self.prev_theta - math.pi   # passed 2 pi -> 0 going forward
        self.prev_theta = theta
        if wrapped:
            self.pulses += 1
            self.pulse_us = self.pulse_us[-7:] + [sim_us]
        return out.adc_up, out.adc_down, not wrapped


class FilRigServer:
    """The control loop of the firmware-in-the-loop rig (the harness runs in its own process)."""

    def __init__(self, directory: str, link_name: str, plant_config: PlantConfig,
                 elf: Path, harness: Path, step_us: int = 2000,
                 reset_on_open_s: float | None = None) -> None:
        """``reset_on_open_s``: each open of the port by the host resets the MCU and keeps it
        that long (simulated time) in the bootloader before the firmware starts (None: off)."""
        self.directory = directory
        self.reset_on_open_s = reset_on_open_s
        self.open_watch: PortOpenWatch | None = None
        self.link_path = os.path.join(directory, link_name)
        self.control_path = os.path.join(directory, 'control.sock')
        self.plant = RigPlant(config=plant_config)
        self.plant.warm_up()     # before simulated time starts (the hello comes then)
        self.bridge = PlantBridge(self.plant)
        self.sim = fil.FirmwareInTheLoop(elf, harness, plant=self.bridge, step_us=step_us,
                                         start_timeout_s=20.0)
        self.elf, self.harness, self.step_us = elf, harness, step_us
        self.running = True
        self.reset_requested = False
        self.parent = ParentWatch()      # exit when the driver is gone
        self.replug_at: float | None = None
        self.plugged = False
        self.counters = {'unplugs': 0, 'replugs': 0, 'resets': 0, 'open_resets': 0}
        self.t_start = time.monotonic()
        self.ctl = listen_control(self.control_path)
        try:
            self.sim.start()
        except Exception:
            self.ctl.close()
            os.unlink(self.control_path)
            raise
        self._link()

    # ------------------------------------------------------------------ link
    def _link(self) -> None:
        link_port(self.sim.port, self.link_path)
        self.plugged = True
        if self.reset_on_open_s is not None:
            self.open_watch = PortOpenWatch(self.sim.port)

    def _unlink(self) -> None:
        if self.open_watch is not None:
            self.open_watch.close()
            self.open_watch = None
        unlink_port(self.link_path)
        self.plugged = False

    def unplug(self) -> None:
        if self.plugged:
            self._unlink()
            self.sim.unplug()
            self.counters['unplugs'] += 1

    def replug(self) -> None:
        if not self.plugged:
            self.sim.replug()
            self._link()
            self.counters['replugs'] += 1

    def reset(self, now: float = 0.0) -> None:
        self.sim.reset()
        self.counters['resets'] += 1

    # ------------------------------------------------------------------ control
    def state(self, now: float = 0.0) -> dict[str, Any]:
        b, sim = self.bridge, self.sim
        sim_s, wall_s = sim.sim_wall[0] * 1e-6, sim.sim_wall[1] * 1e-6
        return {
            'backend': 'simavr', 'port': self.link_path, 'pts': sim.port if self.plugged
            else None, 'plugged': self.plugged, 'alive': sim.alive(),
            'elf': str(self.elf), 'step_us': self.step_us,
            'sim_time_s': b.sim_us * 1e-6, 'steps': sim.steps,
            'sim_per_wall': sim_s / wall_s if wall_s > 0 else None,
            'drive_permille': list(b.drive), 'driving': b.driving_since_us is not None,
            'driving_since_sim_s': None if b.driving_since_us is None
            else b.driving_since_us * 1e-6,
            'stopped_at_sim_s': None if b.stopped_at_us is None else b.stopped_at_us * 1e-6,
            'hall_pulses': b.pulses, 'pulse_times_s': [t * 1e-6 for t in b.pulse_us],
            'crank_frequency_hz': self.plant.crank_frequency_hz(),
            'current_up_a': self.plant.current_up_a,
            'current_down_a': self.plant.current_down_a,
            'boots': sim.boots,
            # the plant's wing: numerical resets and exits from the valid fold range
            # (driver_node's /diagnostics wing_resets, wing_domain_exits)
            **wing_events(self.plant),
            'counters': {**self.counters, 'tx_bytes': sim.tx_bytes,
                         'tx_dropped': sim.tx_dropped},
        }

    def commands(self) -> dict[str, Command]:
        """None beyond the common ones (backend.act): the line faults would need a relay."""
        return {}

    def info(self) -> dict[str, Any]:
        return {'elf': str(self.elf), 'harness_pid': self.sim.pid}

    def serve(self) -> int:
        """Run until quit, a signal, the harness's death or (with parent.pid) the parent's."""
        while self.running:
            now = time.monotonic()
            if self.reset_requested:
                self.reset_requested = False
                self.reset()
            if self.parent.outlived(now):
                break     # the firmware's watchdog has long stopped the motors
            replug_if_due(self, now)
            if not self.sim.alive():
                print(f'batwing-fake-rig: the simavr harness exited '
                      f'({self.sim.exit_reason or "?"})', file=sys.stderr)
                return 1
            with self.sim._lock:            # every drive change is logged: keep the tail
                if len(self.sim.drive_log) > 4096:
                    del self.sim.drive_log[:-1024]
            watch = self.open_watch
            try:
                readable, _, _ = select.select([self.ctl] + ([watch] if watch else []), [], [],
                                               0.05)
            except InterruptedError:
                continue
            if watch is not None and watch in readable and watch.opens():
                self.counters['open_resets'] += 1     # DTR: reset, bootloader, then hello
                self.sim.reset_on_open(int(round(float(self.reset_on_open_s or 0.0) * 1e6)))
            if self.ctl in readable:
                answer_pending(self, self.ctl, time.monotonic(), (RuntimeError,))
        return 0

    def close(self) -> None:
        self._unlink()
        self.sim.stop()
        try:
            self.ctl.close()
            os.unlink(self.control_path)
        except OSError:
            pass


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The simavr backend's options (``--firmware-in-the-loop``: ``--backend simavr``)."""
    fil_args = ap.add_argument_group('firmware in the loop (--backend simavr, '
                                     'batwing_rig/fil_backend.py)')
    fil_args.add_argument('--firmware-in-the-loop', dest='backend', action='store_const',
                          const='simavr', help='--backend simavr: run the real Uno firmware in '
                          'simavr on the plant instead of the Python emulation (builds or '
                          'reuses a cached ELF; control: state, unplug, replug, reset, quit)')
    fil_args.add_argument('--elf', default='', help='firmware ELF (default: built from the '
                          'installed share/batwing_driver/firmware or $BATWING_FIRMWARE_DIR '
                          'into the cache)')
    fil_args.add_argument('--harness', default='', help='bw_fil executable (default: built)')
    fil_args.add_argument('--fil-cache', default='', help='build cache directory (default: '
                          '$BATWING_FIL_CACHE or ~/.cache/batwing/fil)')
    fil_args.add_argument('--fil-step-us', type=int, default=2000,
                          help='lock-step period between simavr and the plant [us of sim time]')


def open_backend(args: argparse.Namespace, directory: str) -> FilRigServer:
    """The ``simavr`` backend of batwing-fake-rig's command line (ValueError, RuntimeError,
    OSError: a bad option, a build or a start that failed)."""
    ignored = [name for name, default in (('drift_ppm', 0.0), ('clock_start_us', 0),
                                          ('watchdog', limits.WATCHDOG_S),
                                          ('max_frequency', limits.MAX_FREQUENCY_HZ))
               if getattr(args, name) != default]
    if ignored:
        print(f'batwing-fake-rig: --firmware-in-the-loop runs the real firmware; its own '
              f'values replace {", ".join("--" + n.replace("_", "-") for n in ignored)}',
              file=sys.stderr)
    from batwing_rig import truth
    plant_cfg = truth.plant_of_args(args)
    if args.elf and args.harness:
        elf, harness = Path(args.elf), Path(args.harness)
    else:
        elf, harness, _ = ensure_images(args.fil_cache or None)
        elf = Path(args.elf) if args.elf else elf
        harness = Path(args.harness) if args.harness else harness
    return FilRigServer(directory, args.link_name, plant_cfg, elf, harness,
                        step_us=args.fil_step_us,
                        reset_on_open_s=getattr(args, 'reset_on_open', None))


register(Backend('simavr', 'the real Uno firmware image in simavr on the same plant '
                 '(--firmware-in-the-loop)', open_backend, add_arguments))


__all__ = ['FilBackendError', 'FilRigServer', 'PlantBridge', 'add_arguments', 'ensure_images',
           'open_backend', 'source_hash']
