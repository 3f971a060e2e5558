"""The ``python`` rig backend (the default): :class:`~batwing_rig.server.RigServer`, the
firmware emulation (:mod:`.firmware`) on the plant, with the line faults (garbage, noise,
truncate, silent) and the write log on the control socket (``batwing-fake-rig --help``)."""

from __future__ import annotations

import argparse
import os

from batwing_rig import truth
from batwing_rig.backend import Backend, register
from batwing_rig.firmware import FirmwareConfig
from batwing_rig.server import RigServer


def open_python(args: argparse.Namespace, directory: str) -> RigServer:
    """The ``python`` backend of batwing-fake-rig's command line (ValueError: a bad option)."""
    fw_cfg = FirmwareConfig(sample_rate_hz=args.rate, max_sample_rate_hz=args.max_rate,
                            max_frequency_hz=args.max_frequency,
                            max_duty=args.max_duty, watchdog_s=args.watchdog,
                            clock_drift=args.drift_ppm * 1e-6,
                            clock_start_us=args.clock_start_us)
    plant_cfg = truth.plant_of_args(args)
    if not 0.0 <= args.lead_us <= 5000.0:
        raise ValueError(f'--lead-us {args.lead_us:g}: expected 0..5000')
    if args.reset_on_open is not None and not 0.0 <= args.reset_on_open <= 10.0:
        raise ValueError(f'--reset-on-open {args.reset_on_open:g}: expected 0..10 s')
    realtime = 'off'
    if args.realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            realtime = 'SCHED_FIFO 10'
        except (OSError, AttributeError):
            try:
                os.nice(-10)
                realtime = 'nice -10'
            except OSError:
                realtime = 'refused'
    server = RigServer(directory, args.link_name, fw_cfg, plant_cfg, args.seed,
                       boot_on_connect=args.boot_on_connect, lead_s=args.lead_us * 1e-6,
                       reset_on_open_s=args.reset_on_open, realtime=realtime)
    # the rig stands for a board: no full collection of numba's objects (tens of ms with the
    # loop stopped) between two samples; BATWING_GC=default leaves the collector alone
    from batwing_common.node_main import apply_gc_mode, gc_mode
    apply_gc_mode(gc_mode())
    return server


register(Backend('python', 'the firmware emulation (batwing_rig/firmware.py) on the plant, '
                 'with the line faults (the default)', open_python))
