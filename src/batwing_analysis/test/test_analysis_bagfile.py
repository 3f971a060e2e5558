"""batwing_analysis.bagio.BagFile: the one bag reader of batwing-analyze, batwing-fit and
batwing-twin-replay (issue #27 section 2); batwing_fit/test/test_fit_one_reader.py checks
batwing-fit's reading against it. Bags written here with rosbags."""

from __future__ import annotations

import pytest

from batwing_analysis import bagio
from batwing_analysis.bagio import BagFile, read_bag, topic_rates
from batwing_analysis.errors import BagNotFoundError, MissingTopicError, TruncatedBagError, \
    WrongTypeError
from batwing_analysis.replay import read_drive
from batwing_analysis.synthetic import drive_streams, write_currents_bag, write_drive_bag
from batwing_common.stamps import stamp_s
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, full

RIG, TWIN, CMD = full(MOTOR_CURRENTS), full(SIM_MOTOR_CURRENTS), full(FLAP_COMMAND)


@pytest.fixture(scope='module')
def streams():
    return drive_streams(2.0)


@pytest.fixture(params=['mcap', 'sqlite3'])
def bag(request, tmp_path, streams):
    return write_drive_bag(tmp_path / 'run', streams, request.param, CMD)


def test_topics_messages_and_the_choice_of_decoding(bag, streams):
    n = streams['rig']['t'].size
    with BagFile(bag) as b:
        assert b.topics[RIG] == ('batwing_msgs/msg/MotorCurrents', n)
        assert b.topics[CMD] == ('batwing_msgs/msg/FlapCommand', 1)
        assert b.storage == bagio.storage_of(bag)
        rows = list(b.messages({RIG, CMD}, decode=[CMD]))
    assert {t for t, *_ in rows} == {RIG, CMD} and len(rows) == n + 1
    for topic, log_ns, raw, msg in rows:
        assert log_ns > 0
        assert isinstance(raw, (bytes, memoryview)) and len(raw) > 8
        assert (msg is None) == (topic == RIG)        # only the command decoded
    cmd = next(m for t, _, _, m in rows if t == CMD)
    assert stamp_s(cmd.header.stamp) == 100.5 and cmd.frequency_hz == 2.0


def test_check_types_and_require_name_the_topic(bag):
    with BagFile(bag) as b:
        b.check_types()       # the bag's types are the expected ones
        with pytest.raises(WrongTypeError, match='expected std_msgs/msg/String'):
            b.check_types({RIG: 'std_msgs/msg/String'})
        with pytest.raises(MissingTopicError, match=full('nothing')):
            b.require([RIG, full('nothing')])


def test_topic_rates_count_every_topic(bag, streams):
    rates = topic_rates(bag)
    n, rate = rates[RIG]
    assert n == streams['rig']['t'].size and rate == pytest.approx(500.0, rel=1e-6)
    assert rates[CMD] == (1, None)


def test_a_truncated_bag_is_one_error_for_the_readers_here(tmp_path, streams):
    bag = write_currents_bag(tmp_path / 'cut', streams, 'mcap')
    f = next(bag.glob('*.mcap'))
    raw = f.read_bytes()
    f.write_bytes(raw[:len(raw) // 2])
    for read in (read_bag, read_drive, topic_rates):
        with pytest.raises(TruncatedBagError, match='truncated or corrupt.*batwing-bag-recover'):
            read(bag)


def test_a_path_that_is_not_a_bag_is_refused(tmp_path):
    for read in (read_bag, read_drive, BagFile):
        with pytest.raises(BagNotFoundError, match='does not exist'):
            read(tmp_path / 'nope')
