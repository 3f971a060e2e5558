"""with_depth: another history depth, every other policy of the profile kept."""

from __future__ import annotations

import pytest

from batwing_common.qos import COMMANDS, SAMPLES, STATUS, with_depth


@pytest.mark.parametrize('profile', [SAMPLES, COMMANDS, STATUS])
def test_with_depth_changes_the_depth_only(profile):
    deeper = with_depth(profile, profile.depth * 7 + 3)
    assert deeper.depth == profile.depth * 7 + 3
    assert (deeper.history, deeper.reliability, deeper.durability) == (
        profile.history, profile.reliability, profile.durability)
    assert profile.depth in (1000, 10)         # the shared profile itself untouched
