"""batwing-run under faults, as real processes (issue 10: items 1, 3, 4, 5, 9).

Each job runs on the hardware-free rig started separately (``batwing-fake-rig``, a child of the
test) and passed as ``--port``, so the rig outlives the job and its control socket tells whether
the motors are on. The twin and the live analysis are skipped (rig, driver, recorder, profile):
the faults are the job's, not theirs.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
import re
import select
import signal
import subprocess
import threading
import time
import warnings

import pytest
import yaml

from batwing_testing import executable, share, small_tmpfs, wait_until
from batwing_common.node_main import EXIT_DEADLINE_S, STOP_DEADLINE_S
from batwing_common.topics import MOTOR_CURRENTS, full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LIGHT = ['--skip', 'sim_node', 'analysis_node', '--no-report']
#: every node of a job killed by SIGKILL is gone this soon (a liveness bound: the lifeline
#: ends them within ~0.5 s here; a stalled machine may take longer; a node whose stop is stuck
#: ends itself at its STOP_DEADLINE_S, or EXIT_DEADLINE_S later if its exit is, and the
#: driver's rig 1 s after its driver)
GONE_S = 10.0
assert GONE_S > STOP_DEADLINE_S + EXIT_DEADLINE_S + 1.0


@pytest.fixture
def rig(tmp_path, node_env):
    from batwing_driver.rig_process import RigProcess
    with RigProcess(directory=str(tmp_path / 'rig'), timeout_s=30.0, env=node_env) as proc:
        yield proc


class Job:
    """batwing-run as a process; its output (stdout and stderr, or a pty) collected."""

    def __init__(self, args: list[str], env: dict[str, str], cwd: Path,
                 pty: bool = False) -> None:
        self.cmd = [str(executable('batwing_bringup', 'batwing-run')), *args]
        self.out = bytearray()
        self.err = bytearray()
        self._lock = threading.Lock()
        if pty:
            self.master, slave = os.openpty()
            self.proc = subprocess.Popen(self.cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                         stdout=slave, stderr=slave, start_new_session=True)
            os.close(slave)
            streams = [(self.master, self.out)]
        else:
            self.master = None
            self.proc = subprocess.Popen(self.cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                         start_new_session=True)
            streams = [(self.proc.stdout.fileno(), self.out),
                       (self.proc.stderr.fileno(), self.err)]
        self._hangup = threading.Event()
        self._reader = threading.Thread(target=self._read, args=(streams,), daemon=True)
        self._reader.start()

    def _read(self, streams) -> None:
        fds = dict(streams)
        while fds and not self._hangup.is_set():
            ready, _, _ = select.select(list(fds), [], [], 0.1)
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    data = b''
                if not data:
                    del fds[fd]
                    continue
                with self._lock:
                    fds[fd].extend(data)

    def stdout(self) -> str:
        with self._lock:
            return self.out.decode(errors='replace')

    def stderr(self) -> str:
        with self._lock:
            return self.err.decode(errors='replace')

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match[str]:
        rx = re.compile(pattern)

        def found():
            m = rx.search(self.stdout())
            if m is None and self.proc.poll() is not None:
                raise AssertionError(f'batwing-run exited {self.proc.returncode} before '
                                     f'/{pattern}/:\n{self.stdout()[-3000:]}{self.stderr()}')
            return m
        return wait_until(found, timeout_s, what=f'/{pattern}/ from batwing-run')

    def child_pids(self) -> dict[str, int]:
        return {m.group(1): int(m.group(2))
                for m in re.finditer(r'started (\w+) \(pid (\d+)\)', self.stdout())}

    def hang_up(self) -> None:
        """Close the terminal (the pty's master side): the job's writes then fail."""
        self._hangup.set()
        self._reader.join(2.0)
        os.close(self.master)

    def wait(self, timeout_s: float) -> int:
        rc = self.proc.wait(timeout=timeout_s)
        if self.master is None:
            self._reader.join(5.0)
        return rc

    def kill(self) -> None:
        for pid in [self.proc.pid, *self.child_pids().values()]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait(5)


@pytest.fixture
def jobs():
    started: list[Job] = []
    yield started
    for job in started:
        if job.proc.poll() is None or any(_alive(p) for p in job.child_pids().values()):
            job.kill()


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def _states(pids: dict[str, int]) -> dict[str, str]:
    """Each process's state, pending and caught signals and kernel wait channel (for a failure
    message: which of them is still there, and why)."""
    out = {}
    for name, pid in pids.items():
        try:
            status = Path(f'/proc/{pid}/status').read_text()
            wchan = Path(f'/proc/{pid}/wchan').read_text()
        except OSError as exc:
            out[name] = f'gone ({exc.__class__.__name__})'
            continue
        keep = [ln for ln in status.splitlines()
                if ln.split(':')[0] in ('State', 'PPid', 'SigPnd', 'ShdPnd', 'SigCgt', 'Threads')]
        out[name] = '; '.join(keep) + f'; wchan {wchan}'
    return out


def _stuck_stops(runs: Path) -> dict[str, str]:
    """The node logs of a run in which a node's stop or exit hit its deadline (run_node: every
    thread's stack under 'Timeout (0:00:05)!' or 'Timeout (0:00:03)!'), each from that line on."""
    found = {}
    for log in sorted(runs.glob('*/logs/*.log')):
        text = log.read_text(errors='replace')
        at = text.find('Timeout (0:')
        if at >= 0:
            found[log.name] = text[at:at + 4000]
    return found


def _say_stuck_stops(runs: Path) -> None:
    """The kill's claim held, but a node got there by its stop deadline, not its clean stop:
    a warning with the stacks (the CI summary shows it), which name where the stop hung."""
    for name, stacks in _stuck_stops(runs).items():
        warnings.warn(f'{name}: the stop or the exit hit its deadline:\n{stacks}',
                      stacklevel=2)


def _all_gone(pids: dict[str, int], runs: Path, what: str) -> None:
    """Wait (GONE_S, a liveness bound) until every process of ``pids`` is gone; if one stays,
    fail with each one's state and any stop-deadline stacks in the run's logs (CI saw one stay
    once); if they went by a deadline, warn with those stacks."""
    try:
        wait_until(lambda: not any(_alive(p) for p in pids.values()) or None, GONE_S, what=what)
    except TimeoutError as exc:
        raise AssertionError(f'{exc}: {_states(pids)} {_stuck_stops(runs)}') from None
    _say_stuck_stops(runs)


def _motors_on(rig) -> bool:
    return bool(rig.state()['firmware']['enabled'])


def _start(jobs, args, node_env, tmp_path, pty=False) -> Job:
    job = Job(args, node_env, tmp_path, pty=pty)
    jobs.append(job)
    return job


def _flapping(job: Job, rig) -> None:
    job.wait_for(r'graph ready after', 90.0)
    wait_until(lambda: _motors_on(rig), 15.0, what='the rig flapping (motors on)')


def test_sigkill_of_the_job_ends_every_node_and_the_motors_stop(jobs, rig, node_env, tmp_path):
    job = _start(jobs, ['--port', rig.port, '--duration', '60', '--out', str(tmp_path / 'runs'),
                        *LIGHT], node_env, tmp_path)
    _flapping(job, rig)
    # the profile started once the driver was active (wait_for_rig): its first step was not
    # refused (before, a job without the twin started at the link's UP, the driver still
    # inactive, and the rig flapped only at the resend a second later)
    driver_log = next((tmp_path / 'runs').glob('*/logs/driver_node.log')).read_text()
    assert 'refused' not in driver_log, driver_log
    pids = job.child_pids()
    assert set(pids) == {'recorder_node', 'driver_node', 'flap_profile'}
    assert all(_alive(p) for p in pids.values())
    os.kill(job.proc.pid, signal.SIGKILL)
    job.proc.wait(5)
    t_kill = time.monotonic()
    # a liveness bound, not a timing target (~0.5 s on a quiet machine; once in CI no node
    # had gone after 2 s, the machine stalled): the lifeline ends them, or never
    _all_gone(pids, tmp_path / 'runs', f'every node of the killed job gone ({pids})')
    gone_s = time.monotonic() - t_kill
    wait_until(lambda: not _motors_on(rig), max(0.1, GONE_S - gone_s),
               what='the rig reporting the motors off')
    print(f'\nnodes gone {gone_s:.2f} s, motors off {time.monotonic() - t_kill:.2f} s after '
          f'the kill')


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc/<pid>/task/<tid>/children)."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f'/proc/{p}/task').glob('*'):
            try:
                kids = {int(k) for k in (task / 'children').read_text().split()}
            except OSError:
                continue
            todo += list(kids - found)
            found |= kids
    return found


def test_sigkill_of_the_job_also_ends_the_drivers_own_rig(jobs, node_env, tmp_path):
    """Without --port the driver starts the hardware-free rig itself: it goes too (the driver
    first stops the motors, then its rig)."""
    job = _start(jobs, ['--duration', '60', '--out', str(tmp_path / 'runs'), *LIGHT],
                 node_env, tmp_path)
    job.wait_for(r'graph ready after', 120.0)
    tree = _descendants(job.proc.pid)
    driver = job.child_pids()['driver_node']
    assert _descendants(driver), 'the driver has no rig process'
    os.kill(job.proc.pid, signal.SIGKILL)
    job.proc.wait(5)
    _all_gone({str(p): p for p in tree}, tmp_path / 'runs',
              f'every process of the killed job gone ({sorted(tree)})')


def test_sighup_stops_the_graph_cleanly_with_the_terminal_gone(jobs, rig, node_env, tmp_path):
    job = _start(jobs, ['--port', rig.port, '--duration', '60', '--out', str(tmp_path / 'runs'),
                        *LIGHT], node_env, tmp_path, pty=True)
    _flapping(job, rig)
    job.wait_for(r'recorded \d{3,} msgs', 20.0)     # the recorder has the rig's samples
    pids = job.child_pids()
    run_dir = Path(job.wait_for(r'batwing-run: (\S+) \(ROS_DOMAIN_ID', 1.0).group(1))
    job.hang_up()                    # the terminal is closed ...
    os.kill(job.proc.pid, signal.SIGHUP)   # ... and its session told
    assert job.wait(30.0) == 0
    assert not any(_alive(p) for p in pids.values())
    assert not _motors_on(rig)
    summary = json.loads((run_dir / 'report' / 'summary.json').read_text())
    assert summary['stopped_by'] == 'SIGHUP'
    assert all(n['returncode'] == 0 and not n['killed'] for n in summary['nodes']), summary
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()     # the recorder closed the bag
    assert summary['bag']['topics'][full(MOTOR_CURRENTS)]['count'] > 0


def _config_with(tmp_path: Path, **job: object) -> Path:
    """The installed main_job.yaml with batwing_run's parameters ``job`` changed."""
    doc = yaml.safe_load((share('batwing_bringup') / 'config' / 'main_job.yaml').read_text())
    doc['batwing_run']['ros__parameters'].update(job)
    path = tmp_path / 'main_job.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize('probe', ['window', 'start'])
def test_a_second_job_on_the_domain_refuses_to_start(jobs, rig, node_env, domain_id, tmp_path,
                                                     probe):
    """``window``: the probe before anything starts sees the first job, and nothing of the
    second starts. ``start``: with no probe window (domain_probe_s 0: discovery slower than
    the window, as once in CI under load with the 2 s window of then), the second job sees it
    before its driver's first transition and stops, its driver never configured (so never on
    the port) nor activated. (Its flap_profile, already up, may have stopped the first job's
    rig on its way down: the same topic; the safe side, not asserted either way.)"""
    first = _start(jobs, ['--port', rig.port, '--duration', '60', '--out',
                          str(tmp_path / 'a'), *LIGHT], node_env, tmp_path)
    _flapping(first, rig)
    extra = ['--config', str(_config_with(tmp_path, domain_probe_s=0.0))] \
        if probe == 'start' else []
    second = _start(jobs, ['--port', rig.port, '--duration', '3', '--out',
                           str(tmp_path / 'b'), *LIGHT, *extra], node_env, tmp_path)
    rc = second.wait(60.0)
    err = second.stderr().strip().splitlines()
    out = second.stdout()
    assert rc != 0 and len(err) == 1, out + second.stderr()
    assert f'ROS_DOMAIN_ID={domain_id}' in err[0] and 'another batwing graph' in err[0]
    assert re.search(r'ROS_DOMAIN_ID=\d+ \./run\.sh', err[0]) and '--domain' in err[0]
    if probe == 'window':
        assert 'started' not in out
        assert not list((tmp_path / 'b').glob('*/logs'))    # nothing left of the refused job
    else:
        assert 'started driver_node' in out                 # the probe did not see it
        assert 'driver_node configured' not in out and 'driver_node active' not in out
        log = next((tmp_path / 'b').glob('*/logs/driver_node.log')).read_text()
        assert 'configure failed' not in log and 'active:' not in log, log
        assert f'PROBLEM: {err[0].removeprefix("batwing-run: ")}' in out
    assert first.proc.poll() is None
    if probe == 'window':
        assert _motors_on(rig)                                # the first job flaps on
    first.proc.send_signal(signal.SIGINT)
    rc_first = first.wait(30.0)
    if probe == 'window':
        assert rc_first == 0, first.stdout()[-3000:]          # nothing of the second ran
    else:
        # the second graph's nodes were on the domain for a while: the first job may have read
        # their status as its own or lost its motors (the safe side, above); it still stops
        # on Ctrl-C and says how it went
        assert rc_first in (0, 1) and re.search(r'batwing-run (complete|with problems): ',
                                                first.stdout()), first.stdout()[-3000:]
    wait_until(lambda: not _motors_on(rig), 10.0, what="the first job's motors off after it")


def test_domain_option_moves_the_job_and_its_nodes(jobs, rig, node_env, domain_id, tmp_path):
    """--domain N wins over $ROS_DOMAIN_ID (here not even a number) for the job and its nodes;
    a bad ROS_DOMAIN_ID without --domain is one line, exit 2."""
    env = dict(node_env, ROS_DOMAIN_ID='not-a-domain')
    exe = str(executable('batwing_bringup', 'batwing-run'))
    proc = subprocess.run([exe, '--duration', '1'], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "ROS_DOMAIN_ID='not-a-domain'" in proc.stderr
    job = _start(jobs, ['--port', rig.port, '--domain', str(domain_id), '--duration', '2',
                        '--out', str(tmp_path / 'runs'), *LIGHT], env, tmp_path)
    # complete: the job's node saw the profile's command and the driver's link UP, so the
    # nodes are on its domain
    assert job.wait(120.0) == 0, job.stdout()[-3000:] + job.stderr()
    assert f'ROS_DOMAIN_ID={domain_id},' in job.stdout()
    assert 'batwing-run complete' in job.stdout()


def _fast_config(tmp_path: Path) -> Path:
    """config/main_job.yaml with short start-up waits (the profile's link wait, the job's)."""
    doc = yaml.safe_load((share('batwing_bringup') / 'config' / 'main_job.yaml').read_text())
    from batwing_common.params_file import node_parameters
    node_parameters(doc, 'flap_profile')['wait_timeout_s'] = 3.0
    doc['batwing_run']['ros__parameters']['link_timeout_s'] = 20.0
    path = tmp_path / 'main_job.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_wrong_port_fails_with_one_problem_line(jobs, node_env, tmp_path):
    port = str(tmp_path / 'no-such-dir' / 'ttyACM9')
    job = _start(jobs, ['--port', port, '--duration', '120', '--config',
                        str(_fast_config(tmp_path)), '--out', str(tmp_path / 'runs'), *LIGHT],
                 node_env, tmp_path)
    rc = job.wait(60.0)
    out = job.stdout()
    problems = [ln for ln in out.splitlines() if 'PROBLEM' in ln]
    assert rc != 0 and len(problems) == 1, out[-3000:] + job.stderr()
    assert 'rig link never came up' in problems[0] and port in problems[0]
    assert 'Traceback' not in job.stderr()


def test_a_recorder_error_stops_the_job(jobs, rig, node_env, domain_id, tmp_path):
    """recorder_node's ERROR on /diagnostics (its write failed) stops the job at once."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    job = _start(jobs, ['--port', rig.port, '--duration', '120', '--out',
                        str(tmp_path / 'runs'), *LIGHT], node_env, tmp_path)
    _flapping(job, rig)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('fault_injector', context=context)
    try:
        # one node per name (issue 10, item 13: batwing-run passes no __node remap)
        wanted = {'batwing_run', 'recorder_node', 'driver_node', 'flap_profile'}
        names = wait_until(lambda: (lambda n: n if wanted <= set(n) else None)(
            node.get_node_names()), 10.0, what=f'{wanted} on the domain')
        assert sorted(n for n in names if names.count(n) > 1) == [], names
        pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        msg = DiagnosticArray()
        msg.status = [DiagnosticStatus(level=DiagnosticStatus.ERROR, name='recorder_node',
                                       message='write failed: [Errno 28] No space left')]

        def stopped():
            pub.publish(msg)
            return job.proc.poll() is not None
        wait_until(stopped, 30.0, interval_s=0.2, what='batwing-run stopping on the ERROR')
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    out = job.stdout()
    assert job.proc.returncode != 0
    assert re.search(r'PROBLEM: recorder_node reports ERROR: write failed: ', out), out[-3000:]
    assert 'batwing-run with problems' in out and not _motors_on(rig)


@pytest.fixture
def small_disk(tmp_path):
    """A 6 MB tmpfs (root; skipped otherwise)."""
    with small_tmpfs(tmp_path / 'disk', '6m') as disk:
        yield disk

def _fill(disk: Path) -> None:
    """Fill the file system to the last byte."""
    with open(disk / 'filler', 'wb', buffering=0) as fh:
        for size in (1 << 16, 1 << 12, 1):
            try:
                while True:
                    fh.write(b'\0' * size)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC, exc


def test_a_full_disk_stops_with_a_problem_and_a_summary(jobs, rig, node_env, small_disk,
                                                       tmp_path):
    job = _start(jobs, ['--port', rig.port, '--duration', '20', '--out',
                        str(small_disk / 'runs'), *LIGHT], node_env, tmp_path)
    _flapping(job, rig)
    _fill(small_disk)
    rc = job.wait(90.0)
    out = job.stdout()
    assert rc != 0, out[-3000:]
    assert 'Traceback' not in job.stderr(), job.stderr()[-3000:]
    assert 'batwing-run with problems' in out and 'PROBLEM:' in out
    # the summary is written where the recorder's freed reserve (256 KiB) leaves room, else
    # the job names the file it could not write; either way it never crashes on it
    summaries = list((small_disk / 'runs').glob('*/report/summary.json'))
    written = bool(summaries) and 'with problems' in summaries[0].read_text()
    assert written or re.search(r'could not write \S+summary\.(txt|json)', out), out[-3000:]
    assert 'write failed: ENOSPC' in out, out[-3000:]
    assert not _motors_on(rig)


def test_out_naming_a_file_or_a_read_only_place_is_one_line(tmp_path, node_env):
    exe = str(executable('batwing_bringup', 'batwing-run'))
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    ro = tmp_path / 'ro'
    ro.mkdir()
    mounted = False
    if os.geteuid() == 0:      # root writes through permission bits: a read-only mount
        mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'ro,size=1m', 'tmpfs',
                                  str(ro)], capture_output=True).returncode == 0
        if not mounted:
            pytest.skip('root and no read-only mount: nothing is read-only here')
    else:
        ro.chmod(0o555)
    try:
        for out_dir in (a_file, a_file / 'sub', ro, ro / 'deeper'):
            proc = subprocess.run([exe, '--out', str(out_dir), '--duration', '1'], env=node_env,
                                  capture_output=True, text=True, timeout=60)
            lines = proc.stderr.strip().splitlines()
            assert proc.returncode == 2 and len(lines) == 1, (out_dir, proc.stderr)
            assert str(out_dir) in lines[0] and 'Traceback' not in proc.stderr
            assert 'started' not in proc.stdout
    finally:
        if mounted:
            subprocess.run(['umount', '-l', str(ro)], capture_output=True)
