"""Client of the hardware-free rig (``batwing-fake-rig``, package batwing_rig) as a process.

driver_node with an empty ``port`` starts the rig through :class:`RigProcess` and opens the
pseudo-terminal it names; tests and benches use the same class and :class:`RigControl` (the
rig's control socket: fault injection and state). Only the executable's command line, banner
and control socket are shared with the rig: nothing of batwing_rig is imported, so the driver
for a real board stays free of the rig's physics (batwing_sim, numba).
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Sequence

FAKE_RIG = 'batwing-fake-rig'

#: The hardware-free rig backends driver_node offers (its ``rig_backend`` parameter; the first
#: is the default) and hands to the rig as ``--backend NAME``. The driver knows a backend by
#: its name only: the backends themselves are the rig's registry (``batwing_rig.backend``,
#: ``batwing-fake-rig --help``), which this package does not import. This tuple is the one
#: place the driver names them (config.PARAMS takes its choices from it); batwing_rig's
#: test_rig_backend fails if a name here is not registered there. A rig backend not named here
#: still runs as ``batwing-fake-rig --backend NAME`` (or driver_node's
#: ``fake_rig_args:='--backend NAME'``, which comes later on the command line and wins).
RIG_BACKENDS: tuple[str, ...] = ('python', 'simavr')


class RigControlError(RuntimeError):
    """The rig refused a control command or did not answer."""


def fake_rig_command() -> list[str]:
    """The command line that starts the installed ``batwing-fake-rig`` with this interpreter.

    Found through the ament index (``lib/batwing_rig/batwing-fake-rig``, where ``ros2 run``
    looks); raises RigControlError naming what is missing when batwing_rig is not installed."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix('batwing_rig')
    except (PackageNotFoundError, ValueError):
        raise RigControlError(f'the hardware-free rig ({FAKE_RIG}) needs the batwing_rig '
                              f'package, which is not installed: build the workspace, or '
                              f'give the serial device of a board (port)') from None
    script = os.path.join(prefix, 'lib', 'batwing_rig', FAKE_RIG)
    if not os.path.isfile(script):
        raise RigControlError(f'{script} does not exist (batwing_rig installed without its '
                              f'{FAKE_RIG} executable)')
    return [sys.executable, script]


class RigControl:
    """Send one command per connection to ``control.sock``; return the decoded JSON reply."""

    def __init__(self, path: str, timeout_s: float = 2.0) -> None:
        self.path = path
        self.timeout_s = timeout_s

    def command(self, line: str) -> dict[str, Any]:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(self.timeout_s)
            try:
                sock.connect(self.path)
                sock.sendall(line.encode() + b'\n')
                buf = b''
                while not buf.endswith(b'\n'):
                    chunk = sock.recv(65536)
                    if not chunk:
                        break
                    buf += chunk
            except OSError as exc:
                raise RigControlError(f'rig control {self.path}: {line!r}: {exc}') from None
        try:
            reply = json.loads(buf)
        except json.JSONDecodeError:
            raise RigControlError(f'rig control {self.path}: {line!r}: reply {buf!r}') from None
        if not reply.get('ok'):
            raise RigControlError(f'rig control {line!r}: {reply.get("error")}')
        return reply

    def state(self) -> dict[str, Any]:
        return self.command('state')


def fake_rig_args(sample_rate_hz: int, max_duty: float, extra: Sequence[str] = (),
                  plant_sets: Sequence[str] = (), backend: str = RIG_BACKENDS[0],
                  max_rate_hz: int = 0) -> list[str]:
    """driver_node's command line for the hardware-free rig: the backend (one of
    :data:`RIG_BACKENDS`), its rate, the duty limit, exit with the driver, boot on connect (as
    an Uno resets), the user's extra arguments and plant overrides (``--plant-set``,
    repeatable)."""
    return ['--backend', backend, '--rate', str(sample_rate_hz), '--exit-with-parent',
            '--boot-on-connect', '--max-rate', str(max(max_rate_hz, sample_rate_hz)),
            '--max-duty', str(max_duty), *extra,
            *(a for e in plant_sets if e for a in ('--plant-set', e))]


class RigProcess:
    """``batwing-fake-rig`` started as a child process; ``port`` and ``control`` once ready."""

    def __init__(self, args: Sequence[str] = (), directory: str | None = None,
                 executable: Sequence[str] | None = None, timeout_s: float = 10.0,
                 env: dict[str, str] | None = None, temp_directory: bool = False,
                 cancelled: Callable[[], bool] | None = None) -> None:
        """``temp_directory``: the rig's files (its pty link, control socket) in a new
        temporary directory of its own, removed again by :meth:`stop`. ``cancelled()``: polled
        while waiting for the banner (every 0.05 s); True stops the rig and raises
        RigControlError (a stop signal during driver_node's configure)."""
        cmd = list(executable) if executable else fake_rig_command()
        self._own_dir = tempfile.mkdtemp(prefix='batwing-rig-') if temp_directory else None
        directory = directory or self._own_dir
        if directory:
            cmd += ['--dir', directory]
        cmd += list(args)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=None, text=True,
                                     env=env)
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        line = ''
        while time.monotonic() < deadline:
            if cancelled is not None:
                ready, _, _ = select.select([self.proc.stdout], [], [], 0.05)
                if not ready:
                    if cancelled():
                        self.proc.kill()
                        self.proc.wait()
                        self._remove_own_dir()
                        raise RigControlError('cancelled while the fake rig was starting')
                    continue
            line = self.proc.stdout.readline()
            if line.startswith('BATWING_RIG ') or not line:
                break
        if not line.startswith('BATWING_RIG '):
            self.proc.kill()
            self.proc.wait()
            self._remove_own_dir()
            raise RigControlError(f'fake rig did not start: {cmd}: {line!r}')
        fields = dict(item.split('=', 1) for item in line.split()[1:])
        self.port = fields['port']
        self.control_path = fields['control']
        self.pid = int(fields['pid'])
        self.realtime = fields.get('realtime', 'off')
        self.control = RigControl(self.control_path)

    def command(self, line: str) -> dict[str, Any]:
        return self.control.command(line)

    def state(self) -> dict[str, Any]:
        return self.control.state()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._remove_own_dir()
        return self.proc.returncode

    def _remove_own_dir(self) -> None:
        if self._own_dir is not None:
            try:
                os.rmdir(self._own_dir)   # empty once the rig has gone (it removes its files)
            except OSError:
                pass

    def __enter__(self) -> RigProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


__all__ = ['FAKE_RIG', 'RIG_BACKENDS', 'RigControl', 'RigControlError', 'RigProcess',
           'fake_rig_args', 'fake_rig_command']
