"""batwing-fit reads its bags through batwing_analysis.bagio's one reader (issue #27 section 2:
record.py had re-implemented read_bag and called its private _check_path): the same samples
as batwing-analyze and batwing-twin-replay read, the same errors."""

from __future__ import annotations

import numpy as np
import pytest

from batwing_analysis.bagio import read_bag
from batwing_analysis.errors import BagNotFoundError, TruncatedBagError
from batwing_analysis.replay import read_drive
from batwing_analysis.synthetic import (drive_streams, flap_command_rows, write_currents_bag,
                                        write_drive_bag)
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, full
from batwing_fit.record import read_rig_bag

RIG, TWIN, CMD = full(MOTOR_CURRENTS), full(SIM_MOTOR_CURRENTS), full(FLAP_COMMAND)


@pytest.fixture(scope='module')
def streams():
    return drive_streams(2.0)


@pytest.fixture(params=['mcap', 'sqlite3'])
def bag(request, tmp_path, streams):
    return write_drive_bag(tmp_path / 'run', streams, request.param, CMD)


def test_the_three_readers_read_the_same_samples(bag, streams):
    """read_bag (batwing-analyze), read_rig_bag (batwing-fit) and read_drive
    (batwing-twin-replay) through the one reader: the same stamps, seq and currents."""
    data, rec, drive = read_bag(bag), read_rig_bag(bag), read_drive(bag)
    rig = streams['rig']
    assert np.array_equal(data.currents['rig'].t, rec.t_s)
    assert np.allclose(rec.t_s, rig['t'], atol=1e-9)
    assert np.array_equal(data.currents['rig'].upstroke, rec.up_a)
    assert [r.stamp_ns * 1e-9 for r in drive.rig] == pytest.approx(rec.t_s.tolist(), abs=1e-9)
    assert [r.seq for r in drive.rig] == data.currents['rig'].seq.tolist()
    assert len(drive.recorded[TWIN]) == streams['twin']['t'].size
    assert rec.commands[0].t_s == 100.5 and data.flap_commands[0] == (100.5, True, 2.0)


def test_a_truncated_bag_is_one_error_for_every_reader(tmp_path, streams):
    bag = write_currents_bag(tmp_path / 'cut', streams, 'mcap',
                             extra={CMD: flap_command_rows()},
                             extra_types={CMD: 'batwing_msgs/msg/FlapCommand'})
    f = next(bag.glob('*.mcap'))
    raw = f.read_bytes()
    f.write_bytes(raw[:len(raw) // 2])
    for read in (read_bag, read_rig_bag, read_drive):
        with pytest.raises(TruncatedBagError, match='truncated or corrupt.*batwing-bag-recover'):
            read(bag)


def test_a_path_that_is_not_a_bag_is_refused_by_every_reader(tmp_path):
    for read in (read_bag, read_rig_bag, read_drive):
        with pytest.raises(BagNotFoundError, match='does not exist'):
            read(tmp_path / 'nope')
