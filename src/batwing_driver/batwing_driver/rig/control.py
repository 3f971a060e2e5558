"""Client of the fake rig's control socket (fault injection and state), for tests and benches."""

from __future__ import annotations

import json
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


def wait_for(predicate: Any, timeout_s: float, interval_s: float = 0.02,
             what: str = 'condition') -> Any:
    """Poll until predicate() is truthy; raise TimeoutError naming ``what`` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout_s:.1f} s waiting for {what}')
        time.sleep(interval_s)


__all__ = ['RigControl', 'RigControlError', 'RigProcess', 'wait_for']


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
