"""Client of the fake rig's control socket (fault injection and state), for tests and benches."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from typing import Any, Callable, Sequence


class RigControlError(RuntimeError):
    """The rig refused a control command or did not answer."""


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


class RigProcess:
    """``batwing-fake-rig`` started as a child process; ``port`` and ``control`` once ready."""

    def __init__(self, args: Sequence[str] = (), directory: str | None = None,
                 executable: Sequence[str] | None = None, timeout_s: float = 10.0,
                 env: dict[str, str] | None = None) -> None:
        cmd = list(executable) if executable else [sys.executable, '-m',
                                                   'batwing_driver.rig.server']
        if directory:
            cmd += ['--dir', directory]
        cmd += list(args)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=None, text=True,
                                     env=env)
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        line = ''
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if line.startswith('BATWING_RIG ') or not line:
                break
        if not line.startswith('BATWING_RIG '):
            self.proc.kill()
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
        return self.proc.returncode

    def __enter__(self) -> RigProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def run_rig_server(server: Any, directory: str, info_file: str | None, exit_with_parent: bool,
                   realtime: str = 'off', backend: str | None = None, **info_extra: Any) -> int:
    """Serve a rig backend as ``batwing-fake-rig`` does (both backends); its exit status.

    Signals (``install_rig_signals``), the info file (JSON, written atomically, removed at the
    end) and the one-line ``BATWING_RIG port=... control=...`` banner that RigProcess reads.
    """
    if exit_with_parent:
        server.parent_pid = os.getppid()
    install_rig_signals(server)
    info: dict[str, Any] = {'port': server.link_path, 'control': server.control_path,
                            'pid': os.getpid(), 'dir': directory, 'realtime': realtime}
    banner = (f'BATWING_RIG port={server.link_path} control={server.control_path} '
              f'pid={os.getpid()} realtime={realtime.replace(" ", "_")}')
    if backend is not None:
        info['backend'] = backend
        banner += f' backend={backend}'
    info.update(info_extra)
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


__all__ = ['RigControl', 'RigControlError', 'RigProcess', 'install_rig_signals', 'run_rig_server',
           'serve_control_client']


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


def install_rig_signals(server: Any) -> None:
    """SIGTERM/SIGINT end ``server``'s loop; SIGUSR1 asks it for a board reset (both backends)."""
    def stop(signum: int, frame: object) -> None:
        server.running = False

    def reset(signum: int, frame: object) -> None:
        server.reset_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGUSR1, reset)
