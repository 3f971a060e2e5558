"""batwing_common.topics: the graph's names, relative as the nodes create them."""

from __future__ import annotations

import pytest

from batwing_common import topics


def test_full_puts_a_relative_name_into_the_namespace() -> None:
    assert topics.NAMESPACE == '/batwing'
    assert topics.NAMESPACE_ARGS == ('-r', '__ns:=/batwing')
    assert topics.full(topics.MOTOR_CURRENTS) == '/batwing/motor_currents'
    assert topics.full(topics.SIM_JOINT_STATES) == '/batwing/sim/joint_states'
    assert topics.full(topics.STOP) == '/batwing/stop'
    assert topics.full('sim/tip', '/lab/') == '/lab/sim/tip'
    assert topics.full(topics.DIAGNOSTICS) == '/diagnostics'     # absolute stays absolute


def test_relative_undoes_full() -> None:
    for name in topics.RELATIVE:
        assert topics.relative(topics.full(name)) == name
    with pytest.raises(ValueError, match='not in the namespace'):
        topics.relative('/elsewhere/motor_currents')


@pytest.mark.parametrize('bad', ['', 'sim//tip', 'sim/'])
def test_full_refuses_a_malformed_name(bad: str) -> None:
    with pytest.raises(ValueError, match='not a relative ROS name'):
        topics.full(bad)


def test_full_refuses_a_relative_namespace() -> None:
    with pytest.raises(ValueError, match='must be absolute'):
        topics.full('motor_currents', 'batwing')


def test_the_name_lists_are_whole_and_distinct() -> None:
    assert all(not n.startswith('/') for n in topics.RELATIVE)
    assert all(n.startswith('/') for n in topics.ABSOLUTE)
    assert len(set(topics.RELATIVE)) == len(topics.RELATIVE)
    assert set(topics.CURRENTS.values()) | set(topics.LOWPASS.values()) <= set(topics.RELATIVE)
    consts = {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str)}
    assert consts - {topics.NAMESPACE} == set(topics.RELATIVE) | set(topics.ABSOLUTE)
