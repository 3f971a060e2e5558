"""The rig side of ``batwing-fake-rig``'s process interface (every backend, :mod:`.backend`):
the signals, the info file and the ``BATWING_RIG ...`` banner, the control socket's
one-line-in/one-line-out.

The client side (start the rig as a child process, send control commands) is
:mod:`batwing_driver.rig_process`: driver_node uses it without importing this package.
"""

from __future__ import annotations

import json
import os
import signal
import socket
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:
    from batwing_rig.backend import RigBackend


def run_rig_server(server: RigBackend, directory: str, info_file: str | None,
                   exit_with_parent: bool, backend: str | None = None) -> int:
    """Serve a rig backend as ``batwing-fake-rig`` does (every backend); its exit status.

    Signals (``install_rig_signals``), the info file (JSON, written atomically, removed at the
    end: port, control, pid, dir, realtime, backend and the backend's ``info()``) and the
    one-line ``BATWING_RIG port=... control=... pid=... realtime=... backend=...`` banner that
    RigProcess reads.
    """
    if exit_with_parent:
        server.parent.pid = os.getppid()
    install_rig_signals(server)
    extra = dict(server.info())
    realtime = str(extra.pop('realtime', 'off'))
    info: dict[str, Any] = {'port': server.link_path, 'control': server.control_path,
                            'pid': os.getpid(), 'dir': directory, 'realtime': realtime}
    banner = (f'BATWING_RIG port={server.link_path} control={server.control_path} '
              f'pid={os.getpid()} realtime={realtime.replace(" ", "_")}')
    if backend is not None:
        info['backend'] = backend
        banner += f' backend={backend}'
    info.update(extra)
    if info_file:
        tmp = info_file + '.tmp'
        with open(tmp, 'w', encoding='utf-8') as fh:
            json.dump(info, fh)
        os.replace(tmp, info_file)
    print(banner, flush=True)
    try:
        rc = server.serve()
    finally:
        server.close()
        if info_file:
            try:
                os.unlink(info_file)
            except OSError:
                pass
    return int(rc or 0)


def listen_control(path: str) -> socket.socket:
    """The control socket of a rig backend at ``path`` (a stale one removed), non-blocking."""
    if os.path.exists(path):
        os.unlink(path)
    ctl = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    ctl.bind(path)
    ctl.listen(8)
    ctl.setblocking(False)
    return ctl


class ParentWatch:
    """``--exit-with-parent``: a rig backend outlives its parent (the driver, ``pid`` once set)
    by :data:`GRACE_S` at most (the firmware's watchdog has long stopped the motors by then);
    the parent is looked for at most every ``check_period_s``."""

    GRACE_S = 1.0

    def __init__(self, check_period_s: float = 0.0) -> None:
        self.pid: int | None = None
        self._period = check_period_s
        self._check_at = 0.0
        self._gone_at: float | None = None

    def outlived(self, now: float) -> bool:
        """The parent has been gone for longer than the grace (host time ``now``)."""
        if self.pid is None or now < self._check_at:
            return False
        self._check_at = now + self._period
        if self._gone_at is None and os.getppid() != self.pid:
            self._gone_at = now
        return self._gone_at is not None and now - self._gone_at > self.GRACE_S


#: An Uno's auto-reset (``--reset-on-open``): opening its port pulses DTR, which resets the
#: ATmega328P through a 100 nF capacitor; the bootloader then runs for "half a second or so"
#: (Arduino's Uno documentation), reading and dropping what the host sends, before the sketch
#: starts and says hello. The emulation takes the long end, 1.0 s (the STK500v2 bootloader's
#: timeout; Optiboot's watchdog timeout is 1 s too).
UNO_BOOTLOADER_S = 1.0


class PortOpenWatch:
    """Counts the opens of a pseudo-terminal's slave device by other processes (inotify
    ``IN_OPEN`` on ``/dev/pts/N``): the host opening the port, which resets an Uno (DTR).

    Linux only (ctypes on libc's inotify); the rig's own descriptors were opened before the
    watch. ``fileno()`` is readable when opens are waiting; :meth:`opens` takes them."""

    IN_OPEN = 0x20

    def __init__(self, path: str) -> None:
        import ctypes
        self._libc = ctypes.CDLL(None, use_errno=True)
        fd = self._libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if fd < 0:
            raise OSError(ctypes.get_errno(), f'inotify_init1 for {path}')
        if self._libc.inotify_add_watch(fd, os.fsencode(path), self.IN_OPEN) < 0:
            err = ctypes.get_errno()
            os.close(fd)
            raise OSError(err, f'inotify_add_watch {path}')
        self.fd = fd
        self.path = path

    def fileno(self) -> int:
        return self.fd

    def opens(self) -> int:
        """The opens seen since the last call (0 if none)."""
        import struct
        n = 0
        while True:
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                return n
            i = 0
            while i + 16 <= len(data):
                _, mask, _, length = struct.unpack_from('iIII', data, i)
                i += 16 + length
                n += bool(mask & self.IN_OPEN)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


__all__ = ['ParentWatch', 'PortOpenWatch', 'UNO_BOOTLOADER_S', 'install_rig_signals',
           'listen_control', 'run_rig_server', 'serve_control_client']


def serve_control_client(conn: socket.socket, handle: Callable[[str], dict[str, Any]]) -> None:
    """Rig side of the control socket: read one command line, answer with one JSON line, close.

    Shared by both rig backends (the Python firmware and the firmware in simavr)."""
    try:
        conn.settimeout(0.5)
        buf = b''
        while not buf.endswith(b'\n') and len(buf) < 4096:
            chunk = conn.recv(4096)
            if not chunk:
                break
            buf += chunk
        reply = handle(buf.decode('utf-8', 'replace').strip())
        conn.sendall((json.dumps(reply) + '\n').encode())
    except OSError:
        pass
    finally:
        conn.close()


def control_reply(line: str, act: Callable[[str, list[str]], dict[str, Any] | None],
                  state: Callable[[], dict[str, Any]],
                  failures: tuple[type[Exception], ...] = ()) -> dict[str, Any]:
    """The reply to one control line ``command [args...]`` (both rig backends).

    ``act(command, args)`` carries it out and returns its own reply, or None for the usual one,
    ``{'ok': True, **state()}``. An empty line, bad arguments (ValueError, IndexError) and the
    ``failures`` a backend names get ``{'ok': False, 'error': ...}``."""
    words = line.split()
    if not words:
        return {'ok': False, 'error': 'empty command'}
    cmd, args = words[0], words[1:]
    try:
        reply = act(cmd, args)
    except (ValueError, IndexError) as exc:
        return {'ok': False, 'error': f'bad arguments for {cmd!r}: {exc}'}
    except failures as exc:
        return {'ok': False, 'error': str(exc)}
    return {'ok': True, **state()} if reply is None else reply


def install_rig_signals(server: RigBackend) -> None:
    """SIGTERM/SIGINT end ``server``'s loop; SIGUSR1 asks it for a board reset (both backends)."""
    def stop(signum: int, frame: object) -> None:
        server.running = False

    def reset(signum: int, frame: object) -> None:
        server.reset_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGUSR1, reset)
