"""Playback schedule (no ROS): order, timing, rate factor, start offset, topic selection."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from batwing_bringup.msgdefs import MessageDefinitions
from batwing_bringup.player import PlaybackError, bag_topics, iter_playback
from batwing_bringup.recorder import BagWriter, TopicSpec, default_qos_dict


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    S = ts.types['std_msgs/msg/String']
    d, h = MessageDefinitions([Path(sys.prefix) / 'share']).get('std_msgs/msg/String')
    path = tmp_path_factory.mktemp('play') / 'bag'
    with BagWriter(path, storage='sqlite3') as w:
        a = w.add_topic(TopicSpec('/a', 'std_msgs/msg/String', d, h, (default_qos_dict(),)))
        b = w.add_topic(TopicSpec('/b', 'std_msgs/msg/String', d, h,
                                  (default_qos_dict('best_effort', 'transient_local', 3),)))
        for i in range(100):  # /a at 100 Hz, /b at 10 Hz, from t = 1000 s
            t = 1000 * 10**9 + i * 10**7
            w.write(a, t, bytes(ts.serialize_cdr(S(data=f'a{i}'), S.__msgtype__)))
            if i % 10 == 0:
                w.write(b, t + 1, bytes(ts.serialize_cdr(S(data=f'b{i}'), S.__msgtype__)))
    return path


def test_topics_and_their_recorded_qos(bag) -> None:
    topics = bag_topics(bag)
    assert topics['/a'].count == 100 and topics['/b'].count == 10
    assert (topics['/b'].reliability, topics['/b'].durability) == ('best_effort',
                                                                  'transient_local')


def test_original_timing_in_order(bag) -> None:
    due = list(iter_playback(bag))
    assert len(due) == 110
    assert [d.bag_time_ns for d in due] == sorted(d.bag_time_ns for d in due)
    a = [d for d in due if d.topic == '/a']
    assert a[50].delay_s == pytest.approx(0.5, abs=1e-9)


def test_rate_offset_and_selection(bag) -> None:
    due = list(iter_playback(bag, topics=['/a'], rate=2.0, start_offset_s=0.25))
    assert {d.topic for d in due} == {'/a'}
    assert len(due) == 75
    assert due[0].delay_s == 0.0
    assert due[-1].delay_s == pytest.approx(74 * 0.01 / 2.0, abs=1e-9)


def test_bad_requests(bag) -> None:
    with pytest.raises(PlaybackError, match=r"\['/c'\] not in the bag"):
        list(iter_playback(bag, topics=['/c']))
    with pytest.raises(PlaybackError, match='rate must be > 0'):
        list(iter_playback(bag, rate=0.0))
