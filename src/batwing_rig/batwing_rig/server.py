"""``batwing-fake-rig``: the hardware-free rig as a process on a pseudo-terminal.

It creates a pty, sets its slave end raw and exposes it under a stable path, a symlink like the
``/dev/serial/by-id/...`` links of a real board (default ``<dir>/ttyBATWING0`` in a fresh temp
directory). An unplug closes the pty and removes the link; a replug opens a new pty (another
``/dev/pts/N``) and puts the link back. It then runs :class:`~.firmware.FakeFirmware` on
:class:`~.plant.RigPlant` in a single-threaded select loop that sends each sample at its
time, and serves a control socket (``<dir>/control.sock``: one text line in, one JSON line
out; :func:`.backend.act` and :meth:`RigServer.commands`) for fault injection:

    state                  firmware and link state (JSON)
    unplug [S]             close the pty and remove the link (replug after S seconds if given)
    replug                 new pty, link back
    reset                  reboot the firmware (clock and sequence from zero, motors off, Hello)
    garbage N              N random non-zero bytes, then a delimiter (line noise between frames)
    write_log              [seq, monotonic ns] of each sample since the last call, once write()
                           to the pty returned (cleared; bench/graph_timing.py)
    noise N                N random bytes, zeros included, no delimiter (corrupts what follows)
    truncate               send the next sample frame cut in half (the one after it merges)
    silent [S]             stop transmitting (for S seconds, or until 'talk')
    talk                   transmit again
    quit                   exit

``--backend NAME`` picks the rig behind the link (:mod:`.backend`: the ``RigBackend`` Protocol
and its registry; ``--help`` lists them): ``python``, this module's firmware emulation (the
default), or ``simavr`` (``--firmware-in-the-loop``), the real firmware image in simavr on the
same plant (:mod:`.fil_backend`: same link, same control socket, faults
state/unplug/replug/reset/quit).

``--reset-on-open [BOOT_S]`` emulates an Uno's auto-reset: each open of the port by the host
(seen by inotify on the pty) resets the firmware, whose bootloader then stays silent for
BOOT_S (1.0 s), dropping the host's bytes, before the sketch boots and sends its hello.

SIGUSR1 resets the firmware; SIGTERM / SIGINT exit cleanly (link, socket and info file removed).
The first line on stdout is ``BATWING_RIG port=<link> control=<socket> pid=<pid>
realtime=<how> backend=<name>`` (:func:`.control.run_rig_server`); the same, as JSON, goes to
``--info-file`` if given.
"""

from __future__ import annotations

import argparse
from collections import deque
import errno
import os
import random
import select
import sys
import tempfile
import time
import tty

from batwing_driver import protocol as proto
from batwing_rig.backend import (Backend, Command, DEFAULT_BACKEND, answer_pending, backends,
                                 link_port, replug_if_due, unlink_port)
from batwing_rig.control import (ParentWatch, PortOpenWatch, UNO_BOOTLOADER_S, listen_control,
                                 run_rig_server)
from batwing_rig.firmware import FakeFirmware, FirmwareConfig
from batwing_rig.plant import PlantConfig, RigPlant, wing_events

#: samples kept by the write log (65 s at 500 Hz)
WRITE_LOG_MAX = 1 << 15

TX_BUFFER_MAX = 16384     # bytes held for a reader that is not reading (then frames drop)
#: The frames of an instant (a sample, the watchdog's check, a status) are computed this long
#: before it and written at it, as a board's ADC sample leaves in microseconds: the plant's step
#: takes 0.1-0.3 ms of Python with cold caches, which would otherwise make every frame that
#: late (bench/graph_timing.py, rig_write_lateness). A command arriving in that lead acts from
#: the instant on, as if its bytes had come in just after it (a UART frame of a command takes
#: 0.1-1 ms on the wire anyway). The lead is at most one instant to the next: at 500 Hz and
#: 1 kHz the default computes the next sample as soon as the last one is written (one wake-up
#: per sample instead of two). ``--lead-us 0``: compute at the instant.
LEAD_S = 2e-3


class Pty:
    """One pseudo-terminal pair behind a symlink."""

    def __init__(self, link_path: str) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.slave_path = os.ttyname(self.slave)
        self.link_path = link_path
        link_port(self.slave_path, link_path)

    def close(self) -> None:
        unlink_port(self.link_path, self.slave_path)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class RigServer:
    """The fake rig's event loop: pty I/O, firmware timing, control socket (the ``python``
    :class:`~.backend.RigBackend`)."""

    def __init__(self, directory: str, link_name: str, fw_config: FirmwareConfig,
                 plant_config: PlantConfig, seed: int = 1, boot_on_connect: bool = False,
                 lead_s: float = LEAD_S, reset_on_open_s: float | None = None,
                 realtime: str = 'off') -> None:
        """``reset_on_open_s``: an Uno's auto-reset, emulated: each open of the port by the
        host resets the firmware, which then stays silent for that long (its bootloader,
        which reads and drops the host's bytes) before it boots and says hello (None: off).
        ``realtime``: the scheduling the process got (the banner's ``realtime=``)."""
        self.directory = directory
        self.realtime = realtime
        self.reset_on_open_s = reset_on_open_s
        self.open_watch: PortOpenWatch | None = None
        self.boot_until: float | None = None    # in the bootloader (reset on open) until then
        self.lead_s = lead_s
        #: the firmware's time: frames are computed up to it, possibly ahead of the clock
        #: (lead_s); nothing reaches the firmware stamped earlier, and nothing is written
        #: before it (frames computed ahead are held until their instant)
        self.fw_time = 0.0
        self.link_path = os.path.join(directory, link_name)
        self.control_path = os.path.join(directory, 'control.sock')
        self.plant = RigPlant(config=plant_config)
        self.plant.warm_up()     # before the firmware boots and the banner says ready
        self.fw = FakeFirmware(self.plant, fw_config)
        self._rng = random.Random(seed)
        self.decoder = proto.Decoder()
        self._decoded_errors = 0
        self.pty: Pty | None = None
        self.tx = bytearray()
        #: (seq, CLOCK_MONOTONIC ns once write() returned) of the last samples handed to the
        #: pty: the rig's own lateness (due -> written) apart from the link's hand-off
        #: (written -> read); the ``write_log`` command returns and clears it (graph_timing)
        self.write_log: deque[tuple[int, int]] = deque(maxlen=WRITE_LOG_MAX)
        self._unwritten: deque[tuple[int, int]] = deque()   # (end offset in tx, seq)
        self.running = True
        self.reset_requested = False    # set by SIGUSR1, acted on in the loop
        self.parent = ParentWatch(check_period_s=0.2)   # exit when the driver is gone
        self.silent_until: float | None = None   # inf: until 'talk'
        self.replug_at: float | None = None
        self.truncate_next = False
        self.corrupt_next = False
        self.counters = {'tx_bytes': 0, 'tx_frames': 0, 'tx_dropped_frames': 0,
                         'samples_sent': 0, 'samples_destroyed': 0, 'samples_unsent': 0,
                         'unplugs': 0, 'replugs': 0, 'resets': 0, 'garbage_bytes': 0,
                         'truncated_frames': 0, 'rx_frames': 0, 'open_resets': 0,
                         'bootloader_bytes': 0}
        self.t_boot_monotonic = time.monotonic()
        # boot_on_connect: powered but held in reset until the host's first frame, as an Uno
        # resets when its port is opened (DTR): the first connection sees seq 0 onwards.
        self.awaiting_host = boot_on_connect
        if not boot_on_connect:
            self.fw.boot(self.t_boot_monotonic)
        self.ctl = listen_control(self.control_path)
        self.plug()

    # ------------------------------------------------------------------ faults
    def plug(self) -> None:
        if self.pty is None:
            self.pty = Pty(self.link_path)
            self.decoder.reset()
            self.tx.clear()
            self._unwritten.clear()
            if self.reset_on_open_s is not None:
                self.open_watch = PortOpenWatch(self.pty.slave_path)

    def unplug(self) -> None:
        if self.open_watch is not None:
            self.open_watch.close()
            self.open_watch = None
        if self.pty is not None:
            self.pty.close()
            self.pty = None
            self.tx.clear()
            self._unwritten.clear()
            self.counters['unplugs'] += 1

    def replug(self) -> None:
        self.plug()
        self.counters['replugs'] += 1

    def reset_on_open(self, now: float) -> None:
        """The host opened the port: DTR resets the board; the bootloader runs (silent, the
        host's bytes dropped) for ``reset_on_open_s``, then the firmware boots (:meth:`reset`)."""
        self.counters['open_resets'] += 1
        self.awaiting_host = False
        self.boot_until = now + float(self.reset_on_open_s or 0.0)
        self.fw.boot(now)            # reset: the motors stop at once; its hello is not sent
        self.tx.clear()              # what the sketch had queued dies with the reset
        self._unwritten.clear()
        self.decoder.reset()

    def reset(self, now: float) -> None:
        self.counters['resets'] += 1
        self.awaiting_host = False
        self.boot_until = None
        self.t_boot_monotonic = now
        self.fw_time = now
        self.decoder.reset()
        if self.pty is not None:
            self.tx += b'\x00'   # the firmware flushes a half-received frame at boot
        self._queue(self.fw.boot(now), now)

    # ------------------------------------------------------------------ output
    def _queue(self, frames: list[proto.Frame], now: float) -> None:
        silent = self.silent_until is not None and now < self.silent_until
        for frame in frames:
            is_sample = isinstance(frame, proto.Sample)
            if silent or self.pty is None:
                if is_sample:
                    self.counters['samples_unsent'] += 1
                continue
            data = proto.encode(frame)
            if is_sample and self.truncate_next:
                self.truncate_next = False
                data = data[:max(1, len(data) // 2)]
                self.counters['truncated_frames'] += 1
                self.counters['samples_destroyed'] += 1
                self.corrupt_next = True
            elif self.corrupt_next:
                # This frame merges with the broken bytes before it: the host loses it.
                self.corrupt_next = False
                if is_sample:
                    self.counters['samples_destroyed'] += 1
            if len(self.tx) + len(data) > TX_BUFFER_MAX:
                self.counters['tx_dropped_frames'] += 1
                continue
            self.tx += data
            self.counters['tx_frames'] += 1
            if is_sample:
                self.counters['samples_sent'] += 1
                self._unwritten.append((len(self.tx), frame.seq))
        if self.silent_until is not None and now >= self.silent_until:
            self.silent_until = None

    def _flush(self) -> None:
        if self.pty is None or not self.tx or time.monotonic() < self.fw_time:
            return
        try:
            n = os.write(self.pty.master, self.tx)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                return
            raise
        t_ns = time.monotonic_ns()
        del self.tx[:n]
        self.counters['tx_bytes'] += n
        pend = self._unwritten
        while pend and pend[0][0] <= n:
            self.write_log.append((pend.popleft()[1], t_ns))
        if pend:
            self._unwritten = deque((end - n, seq) for end, seq in pend)

    def inject(self, data: bytes, destroys_next: bool) -> None:
        if self.pty is None:
            return
        self.tx += data
        self.counters['garbage_bytes'] += len(data)
        if destroys_next:
            self.corrupt_next = True

    # ------------------------------------------------------------------ input
    def _read_pty(self, now: float) -> None:
        assert self.pty is not None
        try:
            data = os.read(self.pty.master, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno == errno.EIO:   # nobody has the slave open: nothing to read
                return
            raise
        if self.boot_until is not None:      # the bootloader reads and drops them
            self.counters['bootloader_bytes'] += len(data)
            return
        for frame in self.decoder.feed(data, with_errors=True):
            if isinstance(frame, proto.DecodeError):   # NACKed or counted, as the firmware
                self._queue(self.fw.bad_frame(frame, now), now)
                continue
            self.counters['rx_frames'] += 1
            if self.awaiting_host:
                self.awaiting_host = False       # the host is here: boot (Hello, seq 0)
                self.t_boot_monotonic = self.fw_time = now
                self._queue(self.fw.boot(now), now)
            self._queue(self.fw.receive(frame, now), now)

    # ------------------------------------------------------------------ control
    def commands(self) -> dict[str, Command]:
        """The line faults and the write log, beyond the common commands (backend.act)."""
        return {'write_log': self._write_log, 'garbage': self._garbage, 'noise': self._noise,
                'truncate': self._truncate, 'silent': self._silent, 'talk': self._talk}

    def _write_log(self, args: list[str], now: float) -> dict[str, object]:
        log, self.write_log = list(self.write_log), deque(maxlen=WRITE_LOG_MAX)
        return {'ok': True, 'write_log': log}

    def _garbage(self, args: list[str], now: float) -> None:
        n = int(args[0]) if args else 32
        self.inject(bytes(self._rng.randrange(1, 256) for _ in range(n)) + b'\x00', False)

    def _noise(self, args: list[str], now: float) -> None:
        n = int(args[0]) if args else 32
        data = bytes(self._rng.randrange(0, 256) for _ in range(n))
        self.inject(data, not data.endswith(b'\x00'))

    def _truncate(self, args: list[str], now: float) -> None:
        self.truncate_next = True

    def _silent(self, args: list[str], now: float) -> None:
        self.silent_until = now + float(args[0]) if args else float('inf')

    def _talk(self, args: list[str], now: float) -> None:
        self.silent_until = None

    def info(self) -> dict[str, object]:
        return {'realtime': self.realtime}

    def state(self, now: float) -> dict[str, object]:
        return {
            'port': self.link_path, 'pts': self.pty.slave_path if self.pty else None,
            'plugged': self.pty is not None,
            'silent': self.silent_until is not None and now < self.silent_until,
            't_boot_monotonic': self.t_boot_monotonic,
            'clock_start_us': self.fw.config.clock_start_us,
            'clock_drift': self.fw.config.clock_drift,
            'firmware': self.fw.state(now), 'counters': dict(self.counters),
            'current_up_a': self.plant.current_up_a,
            'current_down_a': self.plant.current_down_a,
            # the plant's wing: numerical resets and exits from the valid fold range
            # (driver_node's /diagnostics wing_resets, wing_domain_exits)
            **wing_events(self.plant),
        }

    # ------------------------------------------------------------------ loop
    def serve(self) -> None:
        fw = self.fw
        while self.running:
            now = time.monotonic()
            if self.reset_requested:
                self.reset_requested = False
                self.reset(now)
            if self.parent.outlived(now):
                self.running = False     # the watchdog has long stopped the motors
            replug_if_due(self, now)
            if self.open_watch is not None and self.open_watch.opens():
                self.reset_on_open(now)
            if self.boot_until is not None and now >= self.boot_until:
                self.reset(now)                     # the sketch starts: 0x00, Hello
            if self.pty is not None:
                # A board's UART receives while its CPU is busy: host frames that arrived
                # while this process was descheduled count before the watchdog's check (it
                # tripped on heartbeats still in the pty buffer).
                self._read_pty(max(now, self.fw_time))
            if not self.awaiting_host and self.boot_until is None:
                self._flush()                       # what is due out before the next compute
                due = fw.next_due()
                # computed ahead, written at `due`; the next instant once this one is out
                if due - now <= self.lead_s and now >= self.fw_time:
                    t = max(now, due, self.fw_time)
                    self.fw_time = t
                    self._queue(fw.poll(t), t)
            self._flush()
            rlist: list[object] = [self.ctl]
            wlist: list[object] = []
            now = time.monotonic()
            holding = bool(self.tx) and now < self.fw_time
            if self.open_watch is not None:
                rlist.append(self.open_watch)
            if self.pty is not None:
                rlist.append(self.pty.master)
                if self.tx and not holding:
                    wlist.append(self.pty.master)
            if holding:
                wait = self.fw_time - now
            elif self.boot_until is not None:
                wait = self.boot_until - now
            elif self.awaiting_host:
                wait = 0.05
            else:
                wait = fw.next_due() - self.lead_s - now
            if self.replug_at is not None:
                wait = min(wait, self.replug_at - now)
            wait = min(max(wait, 0.0), 0.05)
            try:
                readable, _, _ = select.select(rlist, wlist, [], wait)
            except InterruptedError:
                continue
            now = time.monotonic()
            for r in readable:
                if r is self.ctl:
                    answer_pending(self, self.ctl, max(now, self.fw_time))
                elif r is self.open_watch:
                    continue                        # taken at the top of the loop
                elif self.pty is not None and r == self.pty.master:
                    self._read_pty(max(now, self.fw_time))

    def close(self) -> None:
        self.unplug()
        try:
            self.ctl.close()
            os.unlink(self.control_path)
        except OSError:
            pass


def build_parser(registry: dict[str, Backend] | None = None) -> argparse.ArgumentParser:
    """batwing-fake-rig's command line: the options every backend takes (the driver passes
    them to each), ``--backend`` with the registry's names, each backend's own options."""
    registry = backends() if registry is None else registry
    names = sorted(registry, key=lambda name: (name != DEFAULT_BACKEND, name))
    ap = argparse.ArgumentParser(prog='batwing-fake-rig', description=__doc__.split('\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog='backends (--backend NAME):\n' + '\n'.join(
                                     f'  {n:10s} {registry[n].summary}' for n in names))
    ap.add_argument('--backend', choices=names, default=DEFAULT_BACKEND,
                    help='the rig behind the link (default %(default)s; see below)')
    ap.add_argument('--dir', default='', help='directory for the link and the control socket '
                    '(default: a new temp directory)')
    ap.add_argument('--link-name', default='ttyBATWING0', help='name of the stable symlink')
    fw = FirmwareConfig()  # the defaults: the firmware's own (batwing_common.limits)
    ap.add_argument('--rate', type=int, default=fw.sample_rate_hz,
                    help='sample rate at boot [Hz]')
    ap.add_argument('--max-rate', type=int, default=fw.max_sample_rate_hz,
                    help='highest sample rate SetSampleRate accepts [Hz] (default: the '
                    'firmware\'s)')
    ap.add_argument('--max-frequency', type=float, default=fw.max_frequency_hz,
                    help='firmware limit on the flapping frequency [Hz]')
    ap.add_argument('--max-duty', type=float, default=fw.max_duty, help='PWM duty clamp (0, 1]')
    ap.add_argument('--watchdog', type=float, default=fw.watchdog_s,
                    help='heartbeat watchdog [s]')
    ap.add_argument('--realtime', action='store_true',
                    help='run at SCHED_FIFO priority 10 if permitted (a board does not share '
                    'the host CPU; benchmarks use this so that host load does not delay frames)')
    ap.add_argument('--lead-us', type=float, default=LEAD_S * 1e6,
                    help='compute each instant\'s frames this long before it and write them '
                    'at it [us] (default %(default)g; 0: at the instant)')
    ap.add_argument('--boot-on-connect', action='store_true',
                    help='boot the firmware at the host\'s first frame, not at start (as an '
                    'Uno resets when its port is opened): the first connection gets every '
                    'sample from seq 0 (driver_node starts its rig so)')
    ap.add_argument('--reset-on-open', nargs='?', type=float, const=UNO_BOOTLOADER_S,
                    default=None, metavar='BOOT_S',
                    help='emulate an Uno\'s auto-reset: each open of the port by the host '
                    'resets the firmware, whose bootloader then runs BOOT_S seconds (default '
                    f'{UNO_BOOTLOADER_S:g}), dropping what the host sends, before the sketch '
                    'boots and sends its hello')
    ap.add_argument('--exit-with-parent', action='store_true',
                    help='exit (after the watchdog would trip) when the parent process dies')
    ap.add_argument('--drift-ppm', type=float, default=0.0, help='device crystal error [ppm]')
    ap.add_argument('--clock-start-us', type=int, default=0,
                    help='device clock at boot [us] (near 2^32 to exercise the wrap)')
    ap.add_argument('--plant-dt', type=float, default=0.002, help='physics step [s]')
    ap.add_argument('--noise-counts', type=float, default=None,
                    help='sensor noise [counts] (default: the plant file\'s sensor.noise_counts)')
    ap.add_argument('--plant', default='', help='plant (truth) file (default: the installed '
                    'config/plant.yaml, PLANT.md)')
    ap.add_argument('--plant-set', action='append', default=[], metavar='KEY=VALUE',
                    help='override one plant value (repeatable; keys as in the plant file, '
                    'e.g. c_v_n_m_s, motor.efficiency); $BATWING_PLANT_SET adds more')
    ap.add_argument('--plant-preset', default='', metavar='NAME',
                    help='a named set of plant values applied before --plant-set (PLANT.md; '
                    'built-wing: the link lengths of the wing the paper built, its Fig. 5)')
    ap.add_argument('--no-wing', action='store_true', help='no wing load (motors only)')
    ap.add_argument('--seed', type=int, default=1, help='noise seed')
    ap.add_argument('--info-file', default='', help='write the port and socket here (JSON)')
    for backend in registry.values():
        if backend.add_arguments is not None:
            backend.add_arguments(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    registry = backends()
    args = build_parser(registry).parse_args(argv)
    directory = args.dir or tempfile.mkdtemp(prefix='batwing-rig-')
    os.makedirs(directory, exist_ok=True)
    backend = registry[args.backend]
    try:
        server = backend.open(args, directory)
    except (ValueError, RuntimeError, OSError) as exc:
        print(f'batwing-fake-rig: {exc}', file=sys.stderr)
        return 2
    return run_rig_server(server, directory, args.info_file, args.exit_with_parent,
                          backend=backend.name)


if __name__ == '__main__':
    from batwing_rig.server import main as _main   # the registered module, not a second copy
    sys.exit(_main())
