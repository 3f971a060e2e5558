"""player_node on a bag with a damaged chunk (issue #24 section 5).

Before: `playback stopped: ReaderError('Chunk checksum mismatch.')` and exit 0, after 3 of
20003 messages. Now the line says how far it got and what to do, and the exit status is 1.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest

from batwing_testing import executable, new_domain_id, ros_env

pytestmark = [pytest.mark.ros]


def _damaged_bag(tmp_path: Path) -> Path:
    from mcap.reader import SeekingReader
    from rosbags.typesys import Stores, get_typestore

    from batwing_bringup.msgdefs import MessageDefinitions
    from batwing_bringup.recorder import BagWriter, TopicSpec
    ts = get_typestore(Stores.ROS2_JAZZY)
    S = ts.types['std_msgs/msg/String']
    d, h = MessageDefinitions([Path(sys.prefix) / 'share']).get('std_msgs/msg/String')
    bag = tmp_path / 'bag'
    with BagWriter(bag, compression='none') as w:
        tid = w.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String', d, h))
        for i in range(600):
            w.write(tid, 10**9 + i * 10**6, bytes(ts.serialize_cdr(S(data=f'm{i}'),
                                                                   S.__msgtype__)))
            if i % 100 == 99:
                w.flush()
    path = next(bag.glob('*.mcap'))
    with path.open('rb') as f:
        chunks = sorted(SeekingReader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    data = bytearray(path.read_bytes())
    c = chunks[2]
    data[c.chunk_start_offset + c.chunk_length // 2] ^= 0x10
    path.write_bytes(bytes(data))
    return bag


@pytest.mark.slow
def test_a_damaged_chunk_stops_playback_with_a_non_zero_exit(tmp_path):
    bag = _damaged_bag(tmp_path)
    proc = subprocess.run([str(executable('batwing_bringup', 'player_node')), str(bag),
                           '--delay', '0', '--rate', '50'],
                          env=ros_env(new_domain_id()), capture_output=True, text=True,
                          timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert 'playback stopped after' in out and 'batwing-bag-recover' in out
