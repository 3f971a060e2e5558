"""The ROS-free bag writer, definitions and recovery: bags read back by rosbags and by mcap."""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys
import textwrap

import pytest
import yaml

from batwing_bringup.msgdefs import DefinitionError, MessageDefinitions, dependencies
from batwing_bringup.recorder import (BagError, BagWriter, SplitPolicy, TopicSpec,
                                      default_qos_dict)
from batwing_bringup.recover import mcap_is_complete, recover_bag

pytestmark = pytest.mark.process   # a writer killed mid-bag

SRC = Path(__file__).resolve().parents[2]
SHARE_DIRS = [Path(sys.prefix) / 'share']
MSG_SRC = SRC / 'batwing_msgs' / 'msg'


@pytest.fixture(scope='module')
def typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope='module')
def defs() -> MessageDefinitions:
    return MessageDefinitions(SHARE_DIRS)


def _string_spec(defs: MessageDefinitions, name: str = '/chatter') -> TopicSpec:
    definition, rihs01 = defs.get('std_msgs/msg/String')
    return TopicSpec(name, 'std_msgs/msg/String', definition, rihs01,
                     (default_qos_dict('best_effort', 'transient_local', 7),))


def _cdr(typestore, text: str) -> bytes:
    msg = typestore.types['std_msgs/msg/String'](data=text)
    return bytes(typestore.serialize_cdr(msg, 'std_msgs/msg/String'))


def test_dependencies_of_a_message_text() -> None:
    text = (MSG_SRC / 'ReturnMap.msg').read_text()
    assert dependencies('batwing_msgs/msg/ReturnMap', text) == [
        'std_msgs/msg/Header', 'builtin_interfaces/msg/Time']
    assert dependencies('a/msg/B', 'uint8 X=3\nFoo[] f\nstring<=5 s\n') == ['a/msg/Foo']


def test_definitions_match_rosbags_jazzy_hashes(defs, typestore) -> None:
    for typ in ('sensor_msgs/msg/JointState', 'diagnostic_msgs/msg/DiagnosticArray',
                'geometry_msgs/msg/WrenchStamped', 'rosgraph_msgs/msg/Clock'):
        definition, rihs01 = defs.get(typ)
        assert rihs01 == typestore.hash_rihs01(typ), typ
    definition, _ = defs.get('sensor_msgs/msg/JointState')
    assert 'MSG: std_msgs/Header' in definition and 'MSG: builtin_interfaces/Time' in definition


def test_unknown_type_names_the_file_searched(tmp_path) -> None:
    with pytest.raises(DefinitionError, match='nope_msgs/msg/Nothing.msg'):
        MessageDefinitions([tmp_path]).get('nope_msgs/msg/Nothing')
    with pytest.raises(DefinitionError, match='not a message type'):
        MessageDefinitions([tmp_path]).get('bad name')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_roundtrip_split_and_metadata(tmp_path, defs, typestore, storage) -> None:
    from rosbags.rosbag2 import Reader
    bag = tmp_path / 'bag'
    with BagWriter(bag, storage=storage, split=SplitPolicy(max_duration_s=0.5)) as w:
        tid = w.add_topic(_string_spec(defs))
        w.update_custom_data({'batwing.git_revision': 'abc123'})
        for i in range(300):
            w.write(tid, 1_000_000_000 + i * 10_000_000, _cdr(typestore, f'm{i}'))
            if i % 20 == 19:
                w.flush()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == storage
    assert meta['message_count'] == 300
    assert len(meta['files']) >= 5  # 3 s of messages split every 0.5 s
    assert sum(f['message_count'] for f in meta['files']) == 300
    topic = meta['topics_with_message_count'][0]['topic_metadata']
    assert topic['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    assert topic['offered_qos_profiles'][0]['depth'] == 7
    assert meta['custom_data'] == {'batwing.git_revision': 'abc123'}
    with Reader(bag) as reader:
        texts = [typestore.deserialize_cdr(raw, c.msgtype).data
                 for c, _, raw in reader.messages()]
        assert reader.connections[0].ext.offered_qos_profiles[0].depth == 7
    assert texts == [f'm{i}' for i in range(300)]


def test_mcap_files_decode_with_embedded_definitions_only(tmp_path, defs, typestore) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        tid = w.add_topic(_string_spec(defs))
        for i in range(10):
            w.write(tid, 5 + i, _cdr(typestore, f'x{i}'))
    with (bag / 'bag_0.mcap').open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        got = [(ch.topic, m.log_time, dec.data) for _, ch, m, dec in
               reader.iter_decoded_messages()]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert got == [('/chatter', 5 + i, f'x{i}') for i in range(10)]
    assert 'serialized_metadata' in meta['rosbag2']


def test_writer_refuses_existing_path_and_bad_values(tmp_path, defs) -> None:
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'exists')
    with pytest.raises(BagError, match="storage 'ros1'"):
        BagWriter(tmp_path / 'b', storage='ros1')
    with pytest.raises(BagError, match='max_bytes'):
        SplitPolicy(max_bytes=-1)
    w = BagWriter(tmp_path / 'c').open()
    w.add_topic(_string_spec(defs))
    with pytest.raises(BagError, match='already recorded as std_msgs/msg/String'):
        w.add_topic(TopicSpec('/chatter', 'std_msgs/msg/Bool', '', ''))
    w.close()


KILLED_WRITER = textwrap.dedent('''
    import os, signal, sys
    from batwing_bringup.msgdefs import MessageDefinitions
    from batwing_bringup.recorder import BagWriter, TopicSpec
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    bag, storage, share = sys.argv[1], sys.argv[2], sys.argv[3]
    d, h = MessageDefinitions([share]).get('std_msgs/msg/String')
    w = BagWriter(bag, storage=storage).open()
    tid = w.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String', d, h))
    w.update_custom_data({'batwing.firmware_version': 'fw-1.2'})
    S = ts.types['std_msgs/msg/String']
    for i in range(5000):
        w.write(tid, 10**9 + i * 10**6, bytes(ts.serialize_cdr(S(data=f'm{i}'), S.__msgtype__)))
        if i == 2999:
            w.flush()
    print('flushed 3000', flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
''')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_recovery_after_sigkill_keeps_everything_flushed(tmp_path, typestore, storage) -> None:
    from rosbags.rosbag2 import Reader
    bag = tmp_path / 'killed'
    proc = subprocess.run([sys.executable, '-c', KILLED_WRITER, str(bag), storage,
                           str(SHARE_DIRS[0])], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert 'flushed 3000' in proc.stdout
    assert not (bag / 'metadata.yaml').exists()
    if storage == 'mcap':
        assert not mcap_is_complete(bag / 'killed_0.mcap')
    info = recover_bag(bag)
    assert info['message_count'] >= 3000
    assert info['custom_data'] == {'batwing.firmware_version': 'fw-1.2'}
    with Reader(bag) as reader:
        texts = [typestore.deserialize_cdr(raw, c.msgtype).data
                 for c, _, raw in reader.messages()]
    assert texts[:3000] == [f'm{i}' for i in range(3000)]
    assert texts == [f'm{i}' for i in range(len(texts))]  # a prefix, nothing reordered
    if storage == 'mcap':
        assert mcap_is_complete(bag / 'killed_0.mcap')
    again = recover_bag(bag)  # idempotent on a complete bag
    assert again['message_count'] == info['message_count']


def test_log_time_order_releases_sorted_up_to_the_watermark() -> None:
    import random

    from batwing_bringup.recorder import LogTimeOrder
    rng = random.Random(3)
    order = LogTimeOrder()
    times = sorted(rng.randrange(10**6) for _ in range(2000))
    # pushed out of order within a bounded window (as one pass over several queues does)
    shuffled = [t for _, t in sorted((t + rng.randrange(5000), t) for t in times)]
    out: list[int] = []
    for i, t in enumerate(shuffled):
        order.push(t, i)
        if i % 50 == 49:
            out += [ns for ns, _ in order.release(t - 5000)]
    out += [ns for ns, _ in order.release()]
    assert out == times and order.late == 0 and len(order) == 0


def test_log_time_order_restamps_and_counts_a_late_message() -> None:
    from batwing_bringup.recorder import LogTimeOrder
    order = LogTimeOrder()
    for t in (10, 30, 20):
        order.push(t, str(t))
    assert order.release(25) == [(10, '10'), (20, '20')]
    order.push(15, 'late')  # below the last time released
    assert order.release() == [(20, 'late'), (30, '30')]
    assert order.late == 1


def test_drain_pass_writes_interleaved_queues_in_order() -> None:
    """Three queues filled at once at uneven rates, drained in turn, 4 messages each a pass:
    the busy queue falls behind, and what the others hold must wait for its backlog."""
    import random
    from collections import deque

    from batwing_bringup.recorder import LogTimeOrder, drain_pass
    rng = random.Random(7)
    now = [0]
    queues: list[deque] = [deque(), deque(), deque()]

    def taker(q: deque):
        return lambda: q.popleft() if q else None
    takes = [(taker(q), tid) for tid, q in enumerate(queues)]
    order = LogTimeOrder()
    out: list[int] = []
    stamp = 0
    for _ in range(30):
        for _ in range(10):  # ~6 a pass to the first queue: more than it gives per pass
            stamp += 1
            q = rng.choices(queues, weights=(0.6, 0.2, 0.2))[0]
            q.append((b'', {'received_timestamp': stamp, 'source_timestamp': stamp - 1}))
        now[0] = stamp
        got, watermark = drain_pass(takes, order, window_ns=2, batch=4, clock_ns=lambda: now[0])
        assert watermark <= now[0] - 2
        out += [t for t, _ in order.release(watermark)]
    assert len(queues[0]) > 10  # the backlog this test is about
    while any(queues):
        drain_pass(takes, order, window_ns=0, batch=4, clock_ns=lambda: now[0])
    out += [t for t, _ in order.release()]
    assert order.late == 0
    assert out == list(range(1, stamp + 1))
