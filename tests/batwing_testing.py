"""Helpers for tests that run batwing nodes as real processes over DDS.

Every process started here gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the test's own
ROS_DOMAIN_ID, so concurrent graphs never see each other and nothing leaves the machine.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import time
from typing import Callable, Sequence

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'install'


def wait_until(predicate: Callable[[], object], timeout_s: float, interval_s: float = 0.02,
               what: str = 'condition') -> object:
    """Poll ``predicate`` until it returns a truthy value; raise TimeoutError after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout_s:.1f} s waiting for {what}')
        time.sleep(interval_s)


def executable(package: str, name: str) -> Path:
    """The installed executable, where ``ros2 run package name`` finds it."""
    path = INSTALL / package / 'lib' / package / name
    if not path.exists():
        raise FileNotFoundError(
            f'{path} is missing: build the workspace first (scripts/bootstrap.sh)')
    return path


def share(package: str) -> Path:
    """The package's installed share directory."""
    return INSTALL / package / 'share' / package


def ros_env(domain_id: int, extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a child process of a test graph."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    if extra:
        env.update(extra)
    return env


class NodeProcess:
    """An installed executable run as its own process, its output captured to a file."""

    def __init__(self, package: str, name: str, env: dict[str, str], log_dir: Path,
                 args: Sequence[str] = (), ros_args: Sequence[str] = (),
                 params: dict[str, object] | None = None) -> None:
        self.name = name
        cmd = [str(executable(package, name)), *args]
        rargs = list(ros_args)
        for key, value in (params or {}).items():
            rargs += ['-p', f'{key}:={_param_text(value)}']
        if rargs:
            cmd += ['--ros-args', *rargs]
        self.cmd = cmd
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f'{name}-{os.getpid()}-{time.monotonic_ns()}.log'
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def output(self) -> str:
        """Everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, pattern: str, timeout_s: float = 10.0) -> re.Match[str]:
        """Wait until the output matches ``pattern``."""
        rx = re.compile(pattern)

        def found() -> re.Match[str] | None:
            if self.proc.poll() is not None:
                match = rx.search(self.output())
                if match:
                    return match
                raise RuntimeError(f'{self.name} exited with {self.proc.returncode} before '
                                   f'printing /{pattern}/:\n{self.output()[-3000:]}')
            return rx.search(self.output())
        return wait_until(found, timeout_s, what=f'/{pattern}/ from {self.name}')  # type: ignore

    def alive(self) -> bool:
        return self.proc.poll() is None

    def send_signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 5.0) -> int:
        """Send ``sig`` and wait; SIGKILL the process group if it outlives ``timeout_s``."""
        self.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        finally:
            self._log.close()

    def kill(self) -> None:
        """SIGKILL the whole process group (the node and anything it started)."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=5)

    def __enter__(self) -> NodeProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.alive():
            try:
                self.stop(timeout_s=3.0)
            except subprocess.TimeoutExpired:
                pass
        if not self._log.closed:
            self._log.close()


def _param_text(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value) if not isinstance(value, (list, tuple)) else \
        '[' + ','.join(_param_text(v) for v in value) + ']'
