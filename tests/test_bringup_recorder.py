"""recorder_node as a real process: clean close on SIGINT and SIGTERM, recovery after SIGKILL.

A publisher process offers a 500 Hz MotorCurrents stream (with sequence numbers), RigStatus
(transient local, with a firmware version), a topic that appears only later, and a topic
outside the selection. The bag is then read back with rosbags, no ROS runtime needed.
"""

from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import yaml

from batwing_bringup.recorder_node import SPECS as RECORDER_SPECS
from batwing_testing import (NodeProcess, executable, period_bound_s, ros_env, small_tmpfs,
                             spec_default, stop_process, wait_until)
from batwing_common.topics import RIG_STATUS, full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FLUSH_S = 0.2        # the recorders' flush_interval_s here: a SIGKILL loses at most that much
#: recorder_node's defaults the bounds derive from: reorder window, /diagnostics period
REORDER_S = spec_default(RECORDER_SPECS, 'reorder_window_s')
STATUS_S = spec_default(RECORDER_SPECS, 'status_period_s')

PUBLISHER = textwrap.dedent('''
    import time
    import rclpy
    from rclpy.node import Node
    from rclpy.executors import ExternalShutdownException
    from batwing_msgs.msg import MotorCurrents, RigStatus
    from std_msgs.msg import String
    from batwing_common.qos import SAMPLES, STATUS
    from batwing_common.topics import RIG_STATUS, full
    rclpy.init()
    node = Node('test_publisher')
    currents = node.create_publisher(MotorCurrents, full('test/motor_currents'), SAMPLES)
    status = node.create_publisher(RigStatus, full(RIG_STATUS), STATUS)
    other = node.create_publisher(String, '/other/not_recorded', 10)
    state = {'late': None, 'seq': 0}
    t0 = time.monotonic()

    def tick():
        now = time.monotonic() - t0
        for _ in range(int(now * 500) + 1 - state['seq']):
            seq = state['seq']
            currents.publish(MotorCurrents(seq=seq, device_time_s=seq / 500.0))
            state['seq'] = seq = seq + 1
            if seq % 50 == 0:
                status.publish(RigStatus(firmware_version='test-fw-9.9',
                                         link_state=RigStatus.LINK_UP))
                other.publish(String(data='x'))
                if state['late'] is not None:
                    state['late'].publish(String(data=f'late {seq}'))
        if state['late'] is None and now > 1.0:
            state['late'] = node.create_publisher(String, full('test/late'), 10)

    node.create_timer(0.002, tick)
    print('publishing', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


# round-robin bursts over several topics: one pass over the subscriptions takes each topic's
# burst in turn, so a later topic's first message was received before an earlier one's last
BURSTS = textwrap.dedent('''
    import sys
    import rclpy
    from rclpy.node import Node
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String
    rclpy.init()
    from batwing_common.topics import full
    node = Node('test_bursts')
    pubs = [node.create_publisher(String, full(f'test/burst_{k}'), 100) for k in range(4)]

    def tick():
        for i in range(4):
            for pub in pubs:
                pub.publish(String(data=str(i)))

    node.create_timer(0.005, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


@pytest.fixture
def graph(tmp_path, domain_id):
    env = ros_env(domain_id)
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, start_new_session=True)
    started: list[NodeProcess] = []

    def start(bag: Path, ros_args: tuple[str, ...] = (), **params: object) -> NodeProcess:
        rec = NodeProcess('batwing_bringup', 'recorder_node', env, tmp_path / 'logs',
                          ros_args=ros_args, params={
                              'output': str(bag), 'flush_interval_s': FLUSH_S,
                              'graph_scan_period_s': 0.2, 'metadata_nodes': ['/test_publisher'],
                              **params})
        started.append(rec)
        rec.wait_for_output(r'recording /batwing/test/late', timeout_s=30)
        rec.wait_for_output(r'parameters of /test_publisher recorded', timeout_s=30)
        return rec

    try:
        yield start, env, tmp_path
    finally:
        for rec in started:
            if rec.alive():
                rec.kill()
        stop_process(pub)


def _flushed_counts(bag: Path) -> dict[str, int]:
    """Messages per topic already flushed into the (still open) MCAP files."""
    from mcap.records import Channel, Message

    from batwing_bringup.recover import read_mcap_records
    counts: dict[str, int] = {}
    for path in bag.glob('*.mcap'):
        topics: dict[int, str] = {}
        for rec in read_mcap_records(path)[0]:
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message):
                name = topics.get(rec.channel_id, '?')
                counts[name] = counts.get(name, 0) + 1
    return counts


def _wait_for_data(bag: Path, min_currents: int = 500) -> None:
    def enough() -> bool:
        counts = _flushed_counts(bag)
        return counts.get(full('test/late'), 0) > 0 and \
            counts.get(full('test/motor_currents'), 0) >= min_currents
    wait_until(enough, 20, interval_s=0.1,
               what=f'{min_currents} currents and a late message flushed into {bag}')


def _read(bag: Path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        store = get_typestore(Stores.EMPTY)
        for conn in reader.connections:  # the definitions embedded in the bag, nothing else
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, store.deserialize_cdr(raw, conn.msgtype)))
        conns = {c.topic: c for c in reader.connections}
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    custom = meta.get('custom_data') or {}
    return out, conns, custom


def _assert_contiguous(msgs) -> None:
    seqs = [m.seq for _, m in msgs]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), 'sequence gaps in the bag'


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_clean_close_on_signal(graph, sig) -> None:
    start, _, tmp = graph
    bag = tmp / 'bag'
    rec = start(bag)
    _wait_for_data(bag)
    t_stop = time.monotonic()
    assert rec.stop(sig, timeout_s=10) == 0, rec.output()[-2000:]
    assert time.monotonic() - t_stop < 5.0
    assert 'bag closed' in rec.log_path.read_text()

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    msgs, conns, custom = _read(bag)
    assert {full('test/motor_currents'), full(RIG_STATUS),
            full('test/late')} <= set(msgs)
    assert '/other/not_recorded' not in conns
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert {k: len(v) for k, v in msgs.items()} == {k: v for k, v in counts.items() if v}
    assert len(msgs[full('test/motor_currents')]) > 250
    _assert_contiguous(msgs[full('test/motor_currents')])
    status_qos = conns[full(RIG_STATUS)].ext.offered_qos_profiles[0]
    assert status_qos.durability.name == 'TRANSIENT_LOCAL'
    assert custom['batwing.firmware_version'] == 'test-fw-9.9'
    assert 'batwing.git_revision' in custom
    assert 'batwing.parameters.test_publisher' in custom
    from batwing_bringup.recover import mcap_is_complete
    assert all(mcap_is_complete(f) for f in bag.glob('*.mcap'))


def test_recovery_after_sigkill(graph) -> None:
    start, env, tmp = graph
    bag = tmp / 'bag'
    rec = start(bag)
    _wait_for_data(bag, 1000)
    kill_ns = time.time_ns()
    rec.kill()
    assert rec.proc.returncode == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()

    out = subprocess.run([str(executable('batwing_bringup', 'batwing-bag-recover')), str(bag)],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 'metadata.yaml written' in out.stdout
    msgs, _, custom = _read(bag)
    currents = msgs[full('test/motor_currents')]
    _assert_contiguous(currents)
    last_ns = max(t for t, _ in currents)
    # everything up to the last flush (every FLUSH_S), less the reorder window still held
    lost_s = (kill_ns - last_ns) / 1e9
    bound_s = period_bound_s(FLUSH_S, fixed_s=REORDER_S, slack=2.0, margin_s=0.4)
    assert lost_s < bound_s, f'lost {lost_s:.2f} s before the kill (bound {bound_s:.2f} s)'
    assert custom['batwing.firmware_version'] == 'test-fw-9.9'


def test_one_node_per_name(graph, rclpy_node) -> None:
    """Started as the launch file starts it (``-r __node:=recorder_node``): no name twice."""
    from collections import Counter
    start, _, tmp = graph
    start(tmp / 'bag', ros_args=('-r', '__node:=recorder_node'))
    ours = {rclpy_node.get_name(), 'test_publisher'}

    def recorder_nodes() -> list[str]:
        return [f'{ns.rstrip("/")}/{n}' for n, ns in rclpy_node.get_node_names_and_namespaces()
                if n not in ours]
    # the recorder process has two nodes (the second drains the subscriptions)
    wait_until(lambda: len(recorder_nodes()) >= 2, 20, what='both nodes of the recorder')
    names = Counter(recorder_nodes())
    assert names[full('recorder_node')] == 1, names   # start_node's namespace
    assert all(n == 1 for n in names.values()), f'nodes sharing a name: {names}'


def _log_times_in_file_order(path: Path) -> list[int]:
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    with path.open('rb') as f:
        return [r.log_time for r in StreamReader(f).records if isinstance(r, Message)]


def test_each_file_is_in_log_time_order(graph) -> None:
    """Several publishers at once; every file's messages non-decreasing in log time (as
    `mcap doctor --strict-message-order` wants), split files included."""
    start, env, tmp = graph
    bursts = subprocess.Popen([sys.executable, '-c', BURSTS], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, start_new_session=True)
    try:
        bag = tmp / 'bag'
        rec = start(bag, max_bag_duration_s=1.0)
        rec.wait_for_output(f"recording {full('test/burst_3')}", timeout_s=30)

        def bursts_flushed() -> bool:
            counts = _flushed_counts(bag)
            return all(counts.get(full(f'test/burst_{k}'), 0) >= 1000 for k in range(4))
        wait_until(bursts_flushed, 30, interval_s=0.2, what='1000 messages of each burst topic')
        assert rec.stop(signal.SIGINT, timeout_s=10) == 0, rec.output()[-2000:]
    finally:
        stop_process(bursts)
    files = sorted(bag.glob('*.mcap'))
    assert len(files) >= 2, files  # split every second of messages
    previous_end = 0
    for path in files:
        times = _log_times_in_file_order(path)
        if not times:  # a split just before the stop may leave the last file empty
            continue
        disorder = sum(1 for a, b in zip(times, times[1:]) if b < a)
        assert disorder == 0, f'{path.name}: {disorder} of {len(times)} messages earlier ' \
            'than the one before'
        assert times[0] >= previous_end, f'{path.name} starts before the previous file ends'
        previous_end = times[-1]
    msgs, _, _ = _read(bag)
    _assert_contiguous(msgs[full('test/motor_currents')])  # nothing lost by the reordering


FILLER = textwrap.dedent('''
    import os
    import rclpy
    from rclpy.node import Node
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String
    rclpy.init()
    from batwing_common.topics import full
    node = Node('test_filler')
    pub = node.create_publisher(String, full('test/filler'), 10)
    node.create_timer(0.01, lambda: pub.publish(String(data=os.urandom(10000).hex())))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs at tmp_path/disk (root; skipped otherwise)."""
    with small_tmpfs(tmp_path / 'disk', '2m') as disk:
        yield disk

def test_full_disk_is_reported_and_the_bag_kept(graph, small_disk, rclpy_node) -> None:
    """The disk fills while recording: one ERROR line and /diagnostics ERROR at once, the bag
    closed as of the last flush with metadata.yaml, the node up; SIGINT then exits 1, cleanly."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor

    from batwing_bringup.recover import mcap_is_complete
    start, env, _ = graph
    errors: list = []
    rclpy_node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: errors.extend(s for s in m.status if s.name == 'recorder_node'
                                and s.level == DiagnosticStatus.ERROR), 50)
    executor = SingleThreadedExecutor(context=rclpy_node.context)
    executor.add_node(rclpy_node)

    def error_count(n: int):
        def check() -> bool:
            executor.spin_once(timeout_sec=0.05)
            return len(errors) >= n
        return check

    bag = small_disk / 'bag'
    rec = start(bag, compression='none')
    filler = subprocess.Popen([sys.executable, '-c', FILLER], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_until(error_count(1), 60, what='recorder_node status ERROR')
        first = errors[0]
        assert first.message.startswith('write failed: ENOSPC'), first.message
        assert str(bag) in first.message
        values = {kv.key: kv.value for kv in first.values}
        assert values['write_error'] == first.message
        wait_until(error_count(len(errors) + 1), period_bound_s(STATUS_S, 2),
                   what='a second ERROR status')
        assert rec.alive()  # stays up, reporting
        log = rec.output()
        assert len(re.findall(r'\[ERROR\].*write failed', log)) == 1, log[-3000:]
        assert (bag / 'metadata.yaml').exists()  # at the failure, not only at the exit
        code = rec.stop(signal.SIGINT, timeout_s=10)
    finally:
        executor.shutdown(timeout_sec=1.0)
        stop_process(filler)
    out = rec.output()
    assert code == 1, out[-3000:]
    assert 'Traceback' not in out, out[-3000:]
    assert all(mcap_is_complete(f) for f in bag.glob('*.mcap'))
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    msgs, _, custom = _read(bag)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert {k: len(v) for k, v in msgs.items()} == {k: v for k, v in counts.items() if v}
    assert len(msgs[full('test/filler')]) > 10
    _assert_contiguous(msgs[full('test/motor_currents')])
    assert custom['batwing.firmware_version'] == 'test-fw-9.9'


def test_an_output_that_cannot_be_created_is_one_line_exit_2(start_node, tmp_path) -> None:
    existing = tmp_path / 'exists'
    existing.mkdir()
    (existing / 'keep.txt').write_text('mine')
    rec = start_node('batwing_bringup', 'recorder_node', params={'output': str(existing)})
    assert rec.proc.wait(timeout=30) == 2
    out = rec.output()
    assert 'Traceback' not in out, out
    assert re.search(r"parameter 'output'.*exists already", out), out
    assert sorted(p.name for p in existing.iterdir()) == ['keep.txt']
