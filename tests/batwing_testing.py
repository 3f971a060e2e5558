"""Helpers for tests that run batwing nodes as real processes over DDS.

Every process started here gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the test's own
ROS_DOMAIN_ID, so concurrent graphs never see each other and nothing leaves the machine, and
every node the ``batwing`` namespace (``-r __ns:=/batwing``, as the launch file and batwing-run
set it), so its relative topic names are the graph's full names (/batwing/motor_currents, ...).

- :func:`new_domain_id`: the one ROS domain allocator of the tests (conftest.py's ``domain_id``
  fixture, module-scoped graphs): ``$BATWING_TEST_DOMAIN_BASE + n mod $BATWING_TEST_DOMAIN_SPAN``.
- :func:`period_bound_s`: a time bound derived from a node's configured period (heartbeat,
  watchdog, status or sample period) with slack, never a fixed number of seconds;
  ``$BATWING_TEST_SLACK`` stretches all of them on a slow machine.
- :func:`spec_default`: a node's configured default of one parameter (its ParamSpec).
- :func:`wait_until` waits on a named condition; :func:`hold` (time that passes on purpose: a
  recording, a fault's length), :func:`assert_throughout` (a condition over a window) and
  :class:`Pacer` (a source's rate) are the only other ways a test lets time pass.

Importable as ``batwing_testing`` by every test (pytest.ini: ``pythonpath = tests``), also under
``colcon test``: no ``sys.path`` edits.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from pathlib import Path
import re
import signal
import subprocess
import threading
import time
from typing import Any, Callable, Iterable, Iterator, Sequence

ROOT = Path(__file__).resolve().parents[1]
#: the values of batwing_common.topics.NAMESPACE / NAMESPACE_ARGS, kept here so that this
#: module imports without the workspace (tests/test_bringup_launch.py and
#: tests/test_one_source_names.py check that they agree)
NAMESPACE = '/batwing'
NAMESPACE_ARGS = ('-r', f'__ns:={NAMESPACE}')
INSTALL = ROOT / 'install'

DOMAIN_BASE = int(os.environ.get('BATWING_TEST_DOMAIN_BASE', '100'))
DOMAIN_SPAN = int(os.environ.get('BATWING_TEST_DOMAIN_SPAN', '100'))
_domains = itertools.count()
#: multiplies every period-derived bound (a loaded machine: 2, 3, ...)
SLACK = float(os.environ.get('BATWING_TEST_SLACK', '1'))


def _worker_slice(env: dict[str, str] | None = None) -> tuple[int, int]:
    """(first domain, domains) of this pytest process: the whole span, or under pytest-xdist
    (``-n N``) worker k's own slice of it, so that parallel workers never share a domain."""
    env = os.environ if env is None else env
    base, span = DOMAIN_BASE, DOMAIN_SPAN
    worker, count = env.get('PYTEST_XDIST_WORKER', ''), env.get('PYTEST_XDIST_WORKER_COUNT', '')
    if worker.startswith('gw') and count.isdigit() and int(count) > 1:
        n = int(count)
        if span < n:
            raise RuntimeError(f'BATWING_TEST_DOMAIN_SPAN {span} is smaller than the {n} '
                               'pytest-xdist workers')
        per = span // n
        return base + int(worker[2:]) * per, per
    return base, span


def new_domain_id() -> int:
    """A ROS_DOMAIN_ID for one test graph, none other in this run has it (until SPAN graphs
    later): BASE + n mod SPAN, n counting the domains handed out in this process (each
    pytest-xdist worker has its own slice of the span)."""
    first, span = _worker_slice()
    return first + next(_domains) % span


def period_bound_s(period_s: float, periods: float = 1.0, *, fixed_s: float = 0.0,
                   slack: float = 3.0, margin_s: float = 1.0) -> float:
    """The time allowed for what takes ``periods`` of a configured ``period_s`` (and
    ``fixed_s`` of its own): ``((periods * period_s + fixed_s) * slack + margin_s) * SLACK``.
    ``slack`` covers periods stretched by load, ``margin_s`` a process not scheduled for a
    while; a wait may be generous (it returns as soon as the condition holds), an asserted
    upper bound takes ``slack=1.0`` and a small margin."""
    if not period_s > 0 or periods < 0:
        raise ValueError(f'period_bound_s: period_s {period_s!r} must be > 0, periods '
                         f'{periods!r} >= 0')
    return ((periods * period_s + fixed_s) * slack + margin_s) * SLACK


def spec_default(specs: Iterable[Any], name: str) -> Any:
    """The default of parameter ``name`` among a node's ParamSpecs (its configured value when
    the test sets none)."""
    for spec in specs:
        if spec.name == name:
            return spec.default
    raise KeyError(f'no parameter {name!r} among {[s.name for s in specs]}')


def wait_until(predicate: Callable[[], object], timeout_s: float, interval_s: float = 0.02,
               what: str = 'condition') -> object:
    """Poll ``predicate`` until it returns a truthy value; raise TimeoutError after timeout_s.

    The test goes on as soon as the condition holds: ``timeout_s`` is only the deadline after
    which a wait counts as failed (stretched by ``$BATWING_TEST_SLACK`` like every bound here),
    never the time the test waits. ``what`` names the condition in the failure."""
    deadline = time.monotonic() + timeout_s * SLACK
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout_s * SLACK:.1f} s waiting for {what}')
        time.sleep(interval_s)


# The three other ways a test lets time pass, each named for what it is. No test body calls
# time.sleep (tests/test_test_rules.py holds that): a wait on a condition is wait_until, and
# time that passes on purpose is one of these.

def hold(seconds: float, why: str) -> None:
    """Let ``seconds`` pass on purpose: the length of a recording or a measurement window, or
    of a fault the test injects (a cable left unplugged, a process left frozen). Time here is
    the test's input, not a wait for something to happen; ``why`` says which."""
    if not seconds >= 0 or not why:
        raise ValueError(f'hold({seconds!r}, {why!r}): a duration >= 0 and a reason')
    time.sleep(seconds)


def assert_throughout(predicate: Callable[[], object], seconds: float, what: str,
                      interval_s: float = 0.02) -> None:
    """Assert that ``predicate`` holds at every poll for ``seconds`` (a thing that must not
    happen, e.g. the motors re-enabled without a command, checked over a window)."""
    deadline = time.monotonic() + seconds
    while True:
        assert predicate(), f'{what}: broken after {seconds - (deadline - time.monotonic()):.2f} s'
        if time.monotonic() >= deadline:
            return
        time.sleep(interval_s)


class Pacer:
    """A source's clock: ``tick()`` returns at ``start + k / rate_hz`` for the k-th call, as a
    device or a simulator publishing at that rate would (late calls do not wait, and do not
    push the schedule back)."""

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise ValueError(f'Pacer: rate_hz {rate_hz!r} must be > 0')
        self.period_s = 1.0 / rate_hz
        self.k = 0
        self.t0 = time.monotonic()

    def tick(self) -> None:
        self.k += 1
        ahead = self.t0 + self.k * self.period_s - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)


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


@contextlib.contextmanager
def small_tmpfs(directory: Path, size: str) -> Iterator[Path]:
    """A tmpfs of ``size`` (e.g. '2m') mounted at ``directory`` for a full-disk test; the test
    is skipped, with the reason, where it cannot be mounted (not root, no mount permission)."""
    import pytest
    if os.geteuid() != 0:
        pytest.skip('mounting a small tmpfs needs root')
    directory.mkdir(parents=True, exist_ok=True)
    out = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs',
                          str(directory)], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {out.stderr.strip()}')
    try:
        yield directory
    finally:
        subprocess.run(['umount', '-l', str(directory)], capture_output=True, check=False)


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout_s: float = 5.0) -> None:
    """Send ``sig`` to a plain child process and wait; SIGKILL it if it outlives timeout_s."""
    proc.send_signal(sig)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class NodeProcess:
    """An installed executable run as its own process, its output captured to a file."""

    def __init__(self, package: str, name: str, env: dict[str, str], log_dir: Path,
                 args: Sequence[str] = (), ros_args: Sequence[str] = (),
                 params: dict[str, object] | None = None,
                 namespace: str | None = NAMESPACE) -> None:
        self.name = name
        cmd = [str(executable(package, name)), *args]
        rargs = ['-r', f'__ns:={namespace}'] if namespace else []
        rargs += list(ros_args)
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


@contextlib.contextmanager
def spun_graph(domain_id: int) -> Iterator[tuple[Any, Callable[[Any], Any]]]:
    """(context, add): an rclpy context of the test process on ``domain_id`` (DDS on this
    machine) whose nodes, each given to ``add`` (which returns it), a thread spins; at the end
    each node's ``close()`` (if it has one) and ``destroy_node()``, then the context's
    shutdown. A node that shuts the context down (a failed work thread) ends the spin."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    ex = SingleThreadedExecutor(context=ctx)
    nodes: list[Any] = []
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set() and ctx.ok():
            try:
                ex.spin_once(timeout_sec=0.01)
            except ExternalShutdownException:
                return

    def add(node: Any) -> Any:
        nodes.append(node)
        ex.add_node(node)
        return node
    th = threading.Thread(target=spin, daemon=True)
    th.start()
    try:
        yield ctx, add
    finally:
        stop.set()
        th.join(2.0)
        for n in nodes:
            if hasattr(n, 'close'):
                n.close()
            n.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


class GraphProbe:
    """An rclpy node of the test process, in an rclpy context of its own on ``domain_id``.

    It keeps the latest /batwing/rig_status (``status``, under ``lock``) and publishes flap
    commands; ``subscribe_diagnostics`` adds the key/values of one /diagnostics status. A
    subclass adds its own subscriptions after ``__init__`` and then calls ``spin_in_thread()``
    (a SingleThreadedExecutor in a daemon thread); ``close()`` ends it all.
    """

    def __init__(self, domain_id: int, node_name: str) -> None:
        import rclpy

        from batwing_common.qos import COMMANDS, STATUS
        from batwing_common.topics import FLAP_COMMAND, RIG_STATUS, full
        from batwing_msgs.msg import FlapCommand, RigStatus

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.lock = threading.Lock()
        self.status: object = None
        self.diag: dict[str, str] = {}
        self.node.create_subscription(RigStatus, full(RIG_STATUS), self._on_status, STATUS)
        self.pub = self.node.create_publisher(FlapCommand, full(FLAP_COMMAND), COMMANDS)
        self._FlapCommand = FlapCommand
        self.executor: object = None
        self.thread: threading.Thread | None = None

    def subscribe_diagnostics(self, accept: Callable[[str], bool]) -> None:
        """Keep in ``diag`` the key/values of the last /diagnostics status whose name passes."""
        from diagnostic_msgs.msg import DiagnosticArray

        def on_diag(msg: object) -> None:
            for st in msg.status:  # type: ignore[attr-defined]
                if accept(st.name):
                    with self.lock:
                        self.diag = {kv.key: kv.value for kv in st.values}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)

    def spin_in_thread(self) -> None:
        """Spin the node in a daemon thread (call once every entity is created)."""
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()  # type: ignore[attr-defined]
        except Exception:  # noqa: BLE001 - shutdown races end the thread
            pass

    def _on_status(self, msg: object) -> None:
        with self.lock:
            self.status = msg
            self._record_status(msg)

    def _record_status(self, msg: object) -> None:
        """For subclasses: called with ``lock`` held for every RigStatus, after ``status``."""

    def latest(self):
        with self.lock:
            return self.status

    def diagnostics(self) -> dict[str, str]:
        with self.lock:
            return dict(self.diag)

    def wait_status(self, predicate: Callable, timeout_s: float, what: str):
        def check():
            st = self.latest()
            return st if st is not None and predicate(st) else None
        try:
            return wait_until(check, timeout_s, what=what)
        except TimeoutError as exc:
            raise TimeoutError(f'{exc}; last RigStatus: {self.latest()}') from None

    def wait_diag(self, predicate: Callable[[dict[str, str]], object], timeout_s: float,
                  what: str) -> dict[str, str]:
        def check():
            d = self.diagnostics()
            return d if d and predicate(d) else None
        try:
            return wait_until(check, timeout_s, what=what)  # type: ignore[return-value]
        except TimeoutError as exc:
            raise TimeoutError(f'{exc}; last diagnostics: {self.diagnostics()}') from None

    def command(self, enable: bool, frequency_hz: float, ramp_s: float) -> None:
        """Publish one FlapCommand once the driver subscribes to /batwing/flap_command."""
        msg = self._FlapCommand()
        msg.enable = enable
        msg.frequency_hz = frequency_hz
        msg.ramp_s = ramp_s
        wait_until(lambda: self.pub.get_subscription_count() > 0, 10.0,
                   what='driver subscribed to /batwing/flap_command')
        self.pub.publish(msg)

    def trigger(self, service: str, timeout_s: float = 10.0):
        """Call a std_srvs/Trigger service (e.g. /batwing/stop, /batwing/arm); its response."""
        from std_srvs.srv import Trigger
        clients = self.__dict__.setdefault('_trigger_clients', {})
        if service not in clients:
            clients[service] = self.node.create_client(Trigger, service)
        client = clients[service]
        assert client.wait_for_service(timeout_sec=timeout_s), f'{service} missing'
        future = client.call_async(Trigger.Request())
        wait_until(future.done, timeout_s, what=f'{service} reply')
        return future.result()

    def close(self) -> None:
        import rclpy
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)  # type: ignore[attr-defined]
        if self.thread is not None:
            self.thread.join(2.0)      # the spin thread off the node before it is destroyed
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        if self.thread is not None:
            self.thread.join(2.0)


def _param_text(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value) if not isinstance(value, (list, tuple)) else \
        '[' + ','.join(_param_text(v) for v in value) + ']'


def build_firmware_host_test(firmware_dir: Path, out_dir: Path) -> Path:
    """The firmware's host test program (``host_test/test_main.cpp`` with the controller and
    codec sources), built with g++ and the sanitizers into ``out_dir``; its path."""
    import shutil

    import pytest
    gxx = shutil.which('g++')
    if gxx is None:
        pytest.fail('g++ not found: install Debian package g++ (scripts/bootstrap.sh does)')
    exe = out_dir / 'test_main'
    srcs = [firmware_dir / 'host_test' / 'test_main.cpp',
            *sorted((firmware_dir / 'batwing_fw').glob('bw_*.cpp'))]
    cmd = [gxx, '-std=c++11', '-Wall', '-Wextra', '-Werror', '-O0', '-g',
           '-fsanitize=address,undefined', '-fno-sanitize-recover=all',
           f'-I{firmware_dir / "batwing_fw"}', *map(str, srcs), '-o', str(exe)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f'g++ failed:\n{" ".join(cmd)}\n{r.stderr}'
    return exe


def message_bits(msg: Any) -> tuple:
    """A ROS message as comparable values, field by field and recursively, with its type's
    name at each level; floats as their IEEE bits (so -0.0 != 0.0, and NaN == NaN)."""
    import struct

    def f(x: Any) -> Any:
        if isinstance(x, float):
            return 'nan' if x != x else struct.pack('<d', x)
        return x
    out = []
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if hasattr(v, 'get_fields_and_field_types'):
            out.append(message_bits(v))
        elif isinstance(v, (float, str, bytes, int, bool)):
            out.append(f(v))
        else:                                   # a sequence or array
            out.append(tuple(f(x.item() if hasattr(x, 'item') else x) for x in v))
    return (type(msg).__name__, tuple(out))
