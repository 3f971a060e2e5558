"""MotorCurrents' source: the ``source`` field, or ``header.frame_id`` in older bags.

``tests/data/legacy_source_in_frame_id`` is the reference bag ref_low as recorded on 2026-12-13,
kept when bags/ was re-recorded: it predates MotorCurrents' ``source`` (the source was then in
``header.frame_id``). Read with its embedded definitions, by batwing-analyze's and
batwing-fit's readers, they still say rig and twin, and their currents are those the bag's own
definition decodes. A bag of the present definition says its source in the field, with an
empty frame_id. Plain rosbags, no ROS runtime.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from batwing_common.topics import MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, full
from batwing_common.stamps import stamp_s

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / 'tests' / 'data' / 'legacy_source_in_frame_id'


def _embedded(path: Path, topic: str) -> list:
    """The messages of ``topic``, decoded with the bag's own definitions only."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.EMPTY)
    with Reader(path) as reader:
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        conns = [c for c in reader.connections if c.topic == topic]
        return [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in
                reader.messages(connections=conns)]


@pytest.fixture(scope='module')
def ref():
    if not (REF / 'metadata.yaml').is_file():
        pytest.fail(f'{REF} missing (a file of the repository)')
    return REF


@pytest.mark.slow
def test_reference_bags_predate_the_field_and_read_their_source_from_frame_id(ref) -> None:
    from batwing_analysis.bagio import message_source, read_bag
    old = _embedded(ref, full(MOTOR_CURRENTS))
    assert not hasattr(old[0], 'source') and old[0].header.frame_id == 'rig'
    assert message_source(old[0]) == 'rig'
    data = read_bag(ref)
    assert {s: c.source for s, c in data.currents.items()} == {'rig': 'rig', 'twin': 'twin'}
    # read with the bag's definitions, not the installed one (one more field after header)
    np.testing.assert_array_equal(data.currents['rig'].seq[:50],
                                  sorted(m.seq for m in old)[:50])


def test_batwing_fit_reads_a_reference_bag_with_its_own_definitions(ref) -> None:
    from batwing_fit.record import read_rig_bag
    rec = read_rig_bag(ref)
    old = sorted(_embedded(ref, full(MOTOR_CURRENTS)),
                 key=lambda m: stamp_s(m.header.stamp))
    np.testing.assert_array_equal(rec.up_a, [m.upstroke_raw_a for m in old])
    np.testing.assert_array_equal(rec.duty, np.array([m.motor_duty for m in old], dtype=float))


def test_a_bag_of_the_present_definition_says_its_source_in_the_field(tmp_path) -> None:
    from batwing_analysis.bagio import message_source, read_bag
    from batwing_analysis.synthetic import settling_currents, write_currents_bag
    streams = {s: settling_currents(1.0, seed=i) for i, s in enumerate(('rig', 'twin'))}
    bag = write_currents_bag(tmp_path / 'bag', streams)
    new = _embedded(bag, full(SIM_MOTOR_CURRENTS))
    assert (new[0].source, new[0].header.frame_id, message_source(new[0])) == ('twin', '', 'twin')
    data = read_bag(bag)
    assert {s: c.source for s, c in data.currents.items()} == {'rig': 'rig', 'twin': 'twin'}
