"""A failed write (full disk) closes the bag as of its last flush, readable, with metadata.yaml.

On a real full file system: a small tmpfs mounted for the test (needs root; skipped otherwise).
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest
import yaml

from batwing_bringup.msgdefs import MessageDefinitions
from batwing_bringup.recorder import BagError, BagWriteError, BagWriter, SplitPolicy, TopicSpec
from batwing_bringup.recover import mcap_is_complete

pytestmark = pytest.mark.process   # a file-size limit (RLIMIT_FSIZE) in a child

SHARE_DIRS = [Path(sys.prefix) / 'share']


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs at tmp_path/disk (root; skipped otherwise)."""
    from batwing_testing import small_tmpfs   # here: a child process imports this module
    with small_tmpfs(tmp_path / 'disk', '1m') as disk:
        yield disk

def _fill(bag: Path, storage: str,
          split: SplitPolicy | None = None) -> tuple[BagWriter, BagWriteError, int]:
    """Write incompressible 8 kB messages, a flush every 10, until a write fails."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    S = ts.types['std_msgs/msg/String']
    d, h = MessageDefinitions(SHARE_DIRS).get('std_msgs/msg/String')
    w = BagWriter(bag, storage=storage, compression='none', split=split).open()
    tid = w.add_topic(TopicSpec('/big', 'std_msgs/msg/String', d, h))
    w.update_custom_data({'batwing.firmware_version': 'fw-1'})
    flushed = 0
    for i in range(10_000):
        data = bytes(ts.serialize_cdr(S(data=f'{i:06d}' + os.urandom(4000).hex()),
                                      S.__msgtype__))
        try:
            w.write(tid, 10**9 + i * 10**6, data)
            if i % 10 == 9:
                w.flush()
                flushed = i + 1
        except BagWriteError as exc:
            return w, exc, flushed
    raise AssertionError('1 MiB never filled')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_full_disk_keeps_the_bag_up_to_the_last_flush(small_disk, storage) -> None:
    from rosbags.rosbag2 import Reader
    bag = small_disk / 'bag'
    w, exc, flushed = _fill(bag, storage)
    assert flushed > 0
    assert str(exc).startswith('write failed: ENOSPC' if storage == 'mcap'
                               else 'write failed: '), exc
    assert str(bag) in str(exc) and 'last flush' in exc.outcome, (exc, exc.outcome)
    assert w.error is exc
    with pytest.raises(BagError, match='write failed'):
        w.write(1, 5 * 10**9, b'')
    w.close()  # a no-op now

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    kept = meta['message_count']
    # everything flushed; sqlite3 also the rows of a commit whose checkpoint then failed
    assert kept == flushed if storage == 'mcap' else flushed <= kept <= flushed + 10
    assert meta['custom_data'] == {'batwing.firmware_version': 'fw-1'}
    if storage == 'mcap':
        assert mcap_is_complete(bag / 'bag_0.mcap')
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        heads = [ts.deserialize_cdr(raw, c.msgtype).data[:6] for c, _, raw in reader.messages()]
    assert heads == [f'{i:06d}' for i in range(kept)]


def test_full_disk_mcap_reads_with_the_mcap_library(small_disk) -> None:
    from mcap.reader import make_reader
    bag = small_disk / 'bag'
    _, _, flushed = _fill(bag, 'mcap')
    with (bag / 'bag_0.mcap').open('rb') as f:
        reader = make_reader(f)
        assert sum(1 for _ in reader.iter_messages()) == flushed
        meta = {m.name for m in reader.iter_metadata()}
    assert 'rosbag2' in meta


def test_full_disk_after_splits_keeps_every_file(small_disk) -> None:
    from rosbags.rosbag2 import Reader
    bag = small_disk / 'bag'
    _, exc, flushed = _fill(bag, 'mcap', SplitPolicy(max_bytes=150_000))
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    files = sorted(bag.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))
    assert len(files) >= 3 and [f['path'] for f in meta['files']] == [p.name for p in files]
    assert files[-1].name in str(exc)
    assert all(mcap_is_complete(p) for p in files)
    assert meta['message_count'] == flushed == sum(f['message_count'] for f in meta['files'])
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == flushed


def test_a_bag_ended_at_a_write_failure_gets_its_index_from_the_recovery(small_disk,
                                                                          tmp_path) -> None:
    import shutil

    from batwing_bringup.recover import mcap_has_index, recover_bag
    _, _, flushed = _fill(small_disk / 'bag', 'mcap')
    bag = tmp_path / 'copied'
    shutil.copytree(small_disk / 'bag', bag)  # somewhere with room
    assert not mcap_has_index(bag / 'bag_0.mcap')
    info = recover_bag(bag)
    assert mcap_has_index(bag / 'bag_0.mcap')
    assert info['message_count'] == flushed
    assert info['custom_data'] == {'batwing.firmware_version': 'fw-1'}


FILE_SIZE_LIMITED = textwrap.dedent('''
    import json, resource, signal, sys
    sys.path.insert(0, sys.argv[2])
    from test_bringup_write_errors import _fill
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit: EFBIG, no signal
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (600_000, hard))
    w, exc, flushed = _fill(__import__('pathlib').Path(sys.argv[1]), 'mcap')
    print(json.dumps({'error': str(exc), 'outcome': exc.outcome, 'flushed': flushed}))
''')


@pytest.mark.slow
def test_any_os_error_closes_the_bag_too(tmp_path) -> None:
    """EFBIG (a file size limit, no root needed): the same as a full disk."""
    import json

    from rosbags.rosbag2 import Reader
    bag = tmp_path / 'bag'
    out = subprocess.run([sys.executable, '-c', FILE_SIZE_LIMITED, str(bag),
                          str(Path(__file__).parent)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got['error'].startswith('write failed: EFBIG (File too large): '), got
    assert got['error'].endswith('bag_0.mcap') and 'last flush' in got['outcome'], got
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == got['flushed'] > 0
    assert mcap_is_complete(bag / 'bag_0.mcap')
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == got['flushed']
