"""Real-time mode of sim_node and driver_node (batwing_common.realtime) in real processes.

Refused privileges (no CAP_SYS_NICE / CAP_IPC_LOCK, rtprio and memlock limits 0): one WARN
line and the node publishes on with normal scheduling. Granted (root or an rtprio limit): the
sample-paced thread runs at SCHED_FIFO at the priority asked, the main thread one below.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
import resource
import subprocess
import sys

import pytest

from batwing_testing import NAMESPACE_ARGS, executable, stop_process, wait_until
from batwing_common.topics import MOTOR_CURRENTS, SIM_JOINT_STATES, full

_PR_CAPBSET_DROP = 24
_CAP_IPC_LOCK, _CAP_SYS_NICE = 14, 23


def _unprivileged() -> None:
    """preexec_fn: no rtprio, no memlock; a root child loses the two capabilities at exec."""
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (_CAP_SYS_NICE, _CAP_IPC_LOCK):
        libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0)   # EPERM when not root: the limits do it


def _fifo_permitted() -> bool:
    code = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', code], capture_output=True).returncode == 0


def _threads(pid: int) -> dict[str, tuple[int, int]]:
    """comm -> (policy, rt priority) of the threads of pid (the last of a name wins)."""
    out = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            comm = Path(f'/proc/{pid}/task/{tid}/comm').read_text().strip()
            f = Path(f'/proc/{pid}/task/{tid}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        out['main' if int(tid) == pid else comm] = (int(f[38]), int(f[37]))
    return out


@pytest.fixture
def run_node(node_env, tmp_path):
    started = []

    def run(package: str, name: str, params: dict[str, str], unprivileged: bool):
        cmd = [str(executable(package, name)), '--ros-args', *NAMESPACE_ARGS]
        for k, v in params.items():
            cmd += ['-p', f'{k}:={v}']
        log = tmp_path / f'{name}.log'
        proc = subprocess.Popen(cmd, env=node_env, stdout=log.open('wb'),
                                stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=_unprivileged if unprivileged else None)
        started.append(proc)
        return proc, log
    yield run
    for proc in started:
        stop_process(proc, timeout_s=10.0)


def _count(rclpy_node, msg_type, topic: str) -> list[int]:
    from batwing_common.qos import SAMPLES
    n = [0]

    def on_msg(_m) -> None:
        n[0] += 1
    rclpy_node.create_subscription(msg_type, topic, on_msg, SAMPLES)
    return n


def _spin_until(rclpy_node, predicate, timeout_s: float, what: str) -> None:
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=rclpy_node.context)
    ex.add_node(rclpy_node)

    def step():
        ex.spin_once(timeout_sec=0.05)
        return predicate()
    try:
        wait_until(step, timeout_s, interval_s=0.0, what=what)
    finally:
        ex.remove_node(rclpy_node)
        ex.shutdown(0.5)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('package,name,topic,what', [
    ('batwing_sim', 'sim_node', full(SIM_JOINT_STATES), 'sim_node publisher thread'),
    ('batwing_driver', 'driver_node', full(MOTOR_CURRENTS), 'serial reader thread'),
])
def test_refused_privileges_one_warning_and_the_node_publishes_on(run_node, rclpy_node, package,
                                                                  name, topic, what):
    from batwing_msgs.msg import MotorCurrents
    from sensor_msgs.msg import JointState
    n = _count(rclpy_node, JointState if name == 'sim_node' else MotorCurrents, topic)
    proc, log = run_node(package, name, {'realtime_priority': '20'}, unprivileged=True)
    _spin_until(rclpy_node, lambda: n[0] > 200 or proc.poll() is not None, 90.0,
                f'{topic} from {name}')
    assert proc.poll() is None, log.read_text()[-3000:]
    lines = [ln for ln in log.read_text().splitlines() if 'real-time mode' in ln]
    assert len(lines) == 1, lines
    assert '[WARN]' in lines[0] and f'real-time mode of the {what}: SCHED_FIFO 20 refused' \
        in lines[0] and 'memory not locked' in lines[0], lines[0]
    if name == 'driver_node':   # the kernel's tty workers (kworker_priority -1: 20 + 5)
        kw = [ln for ln in log.read_text().splitlines() if 'kernel tty workers' in ln]
        assert len(kw) == 1 and '[WARN]' in kw[0] and 'not raised to SCHED_FIFO 25' in kw[0], kw
    policy, _ = _threads(proc.pid)['sim_publisher' if name == 'sim_node' else 'bw_reader']
    assert policy == os.SCHED_OTHER


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(not _fifo_permitted(), reason='SCHED_FIFO not permitted here')
def test_granted_privileges_put_the_paced_thread_at_sched_fifo(run_node, rclpy_node):
    from sensor_msgs.msg import JointState
    n = _count(rclpy_node, JointState, full(SIM_JOINT_STATES))
    proc, log = run_node('batwing_sim', 'sim_node', {'realtime_priority': '20',
                                                     'drive': 'command'},   # no rig here
                         unprivileged=False)
    _spin_until(rclpy_node, lambda: n[0] > 200 or proc.poll() is not None, 90.0,
                'joint states from sim_node')
    th = _threads(proc.pid)
    assert th['sim_publisher'] == (os.SCHED_FIFO, 20)
    assert th['main'] == (os.SCHED_FIFO, 19)      # the executor: it holds the GIL too
    text = log.read_text()
    assert 'sim_node publisher thread at SCHED_FIFO priority 20' in text
    assert '[WARN]' not in text


def test_batwing_run_realtime_gives_the_driver_its_priority_and_the_twin_one_below(tmp_path):
    from batwing_bringup.main_job import (build_children, JobConfig, parse_args,
                                          REALTIME_GRAPH_NICE, REALTIME_GRAPH_PRIORITY,
                                          REALTIME_PRIORITY)
    assert parse_args([]).realtime == 0
    assert parse_args(['--realtime']).realtime == REALTIME_PRIORITY
    assert parse_args(['--realtime', '60']).realtime == 60
    with pytest.raises(SystemExit):
        parse_args(['--realtime', '100'])

    def prio(realtime: int) -> dict[str, str | None]:
        out = {}
        for c in build_children(JobConfig.load(None), tmp_path, None,
                                realtime_priority=realtime):
            ps = [a for a in c.cmd if a.startswith('realtime_priority:=')]
            out[c.spec.name] = ps[0].split(':=')[1] if ps else None
        return out
    assert set(prio(0).values()) == {None}
    p = prio(40)
    assert (p['driver_node'], p['sim_node']) == ('40', '30')
    assert {k for k, v in p.items() if v} == {'driver_node', 'sim_node'}
    # the graph's other nodes: the recorder whole process at a low SCHED_FIFO priority (it
    # keeps up), the analysis and the profile niced (the kernel's tty workers come first)
    sched = {c.spec.name: (c.sched_fifo, c.nice) for c in build_children(
        JobConfig.load(None), tmp_path, None, realtime_priority=40)}
    assert sched == {'recorder_node': (REALTIME_GRAPH_PRIORITY, 0), 'driver_node': (0, 0),
                     'sim_node': (0, 0), 'analysis_node': (0, REALTIME_GRAPH_NICE),
                     'flap_profile': (0, REALTIME_GRAPH_NICE)}
    assert not any(c.sched_fifo or c.nice
                   for c in build_children(JobConfig.load(None), tmp_path, None))


def _threads_field_of_child(tmp_path, field: int, **child) -> str:
    """Start a two-thread Python child as batwing-run starts a node (Child(**child)); the set
    of /proc stat field ``field`` over its threads, as it printed it."""
    from batwing_bringup.main_job import Child, NodeSpec
    c = Child(NodeSpec('x', 'x', 'x'), [sys.executable, '-c', (
        'import os, threading, time; threading.Thread(target=time.sleep, args=(0.5,)).start();'
        'time.sleep(0.2); print(sorted({open(f"/proc/self/task/{t}/stat").read().rsplit(")", 1)'
        f'[1].split()[{field}] for t in os.listdir("/proc/self/task")}}))')], tmp_path / 'x.log',
        **child)
    c.start(dict(os.environ))
    assert c.proc.wait(30) == 0
    c.finish()
    return (tmp_path / 'x.log').read_text().strip()


@pytest.mark.slow
@pytest.mark.skipif(not _fifo_permitted(), reason='SCHED_FIFO not permitted here')
def test_a_graph_node_started_at_sched_fifo_has_every_thread_there(tmp_path):
    assert _threads_field_of_child(tmp_path, 38, sched_fifo=3) == "['1']"   # both SCHED_FIFO


@pytest.mark.slow
def test_a_graph_node_started_niced_has_every_thread_niced(tmp_path):
    want = os.getpriority(os.PRIO_PROCESS, 0) + 7
    assert _threads_field_of_child(tmp_path, 16, nice=7) == f"['{want}']"   # both niced


def _kworkers() -> dict[int, tuple[int, int]]:
    from batwing_common.kworkers import unbound_kworkers
    out = {}
    for p in unbound_kworkers():
        try:
            out[p] = (os.sched_getscheduler(p), os.sched_getparam(p).sched_priority)
        except OSError:
            pass
    return out


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(not _fifo_permitted(), reason='SCHED_FIFO not permitted here')
def test_driver_in_realtime_mode_raises_the_tty_workers_and_puts_them_back(run_node, rclpy_node):
    from batwing_msgs.msg import MotorCurrents
    if any(pol == os.SCHED_FIFO for pol, _ in _kworkers().values()):
        pytest.skip('kworkers already at SCHED_FIFO (a tuned machine, or a driver killed '
                    'without restoring them): the test could not tell raised from restored')
    n = _count(rclpy_node, MotorCurrents, full(MOTOR_CURRENTS))
    proc, log = run_node('batwing_driver', 'driver_node', {'realtime_priority': '20'},
                         unprivileged=False)
    _spin_until(rclpy_node, lambda: n[0] > 200 or proc.poll() is not None, 90.0,
                'motor currents from driver_node')
    # all of them (one the kernel started meanwhile is raised at the next rescan, <= 5 s)
    wait_until(lambda: all(v == (os.SCHED_FIFO, 25) for v in _kworkers().values()), 15.0,
               interval_s=0.5, what=f'every kworker/u* at SCHED_FIFO 25: {_kworkers()}')
    kw = [ln for ln in log.read_text().splitlines() if 'kernel tty workers' in ln]
    assert len(kw) == 1 and '[INFO]' in kw[0] and 'at SCHED_FIFO 25' in kw[0], kw
    stop_process(proc, timeout_s=10.0)
    after = _kworkers()
    assert not any(pol == os.SCHED_FIFO for pol, _ in after.values()), after
