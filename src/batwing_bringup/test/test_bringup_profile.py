"""Flap-command profiles: validation, the schedule of commands, the target frequency."""

from __future__ import annotations

import math

import pytest

from batwing_bringup.profile import FlapProfile, ProfileError
from batwing_common.topics import ARM, full


def _profile(**kw) -> FlapProfile:
    return FlapProfile.from_lists([0.0, 5.0, 10.0], [1.5, 2.5, 3.5], [1.0, 1.0, 2.0], **kw)


def test_each_step_is_due_once_when_the_clock_passes_it() -> None:
    p = _profile(stop_after_s=14.0)
    ticks = [-1.0] + [i * 0.02 for i in range(0, 801)]  # 16 s in 20 ms steps
    sent = [s for a, b in zip(ticks, ticks[1:]) for s in p.due(a, b)]
    assert [(s.t_s, s.frequency_hz, s.enable) for s in sent] == [
        (0.0, 1.5, True), (5.0, 2.5, True), (10.0, 3.5, True), (14.0, 0.0, False)]


def test_target_frequency_follows_the_ramps() -> None:
    p = _profile()
    assert p.target_frequency_hz(-0.1) == 0.0
    assert math.isclose(p.target_frequency_hz(0.5), 0.75)
    assert p.target_frequency_hz(3.0) == 1.5
    assert math.isclose(p.target_frequency_hz(5.5), 2.0)
    assert math.isclose(p.target_frequency_hz(11.0), 3.0)
    assert p.target_frequency_hz(20.0) == 3.5
    assert p.length_s == 12.0
    assert p.current(7.0).frequency_hz == 2.5


@pytest.mark.parametrize(('lists', 'match'), [
    (([0.0, 1.0], [1.0], [1.0]), 'equal length'),
    (([0.0, 0.0], [1.0, 2.0], [1.0, 1.0]), 'not after the previous'),
    (([0.0], [math.nan], [1.0]), 'frequency_hz nan'),
    (([0.0], [-1.0], [1.0]), 'must be finite and >= 0'),
    (([0.0], [20.0], [1.0]), 'above the limit'),
])
def test_bad_profiles_are_refused_naming_the_step(lists, match) -> None:
    with pytest.raises(ProfileError, match=match):
        FlapProfile.from_lists(*lists)


def test_stop_must_follow_the_last_step() -> None:
    with pytest.raises(ProfileError, match='stop_after_s'):
        _profile(stop_after_s=8.0)


def test_the_latch_gate_says_each_change_once():
    from batwing_bringup.profile import LatchGate
    gate = LatchGate()
    assert not gate.latched and gate.update(False) is None
    line = gate.update(True)
    assert gate.latched and 'stop latched' in line and full(ARM) in line
    assert gate.update(True) is None and gate.update(1) is None     # said once
    assert 'cleared' in gate.update(False) and not gate.latched
