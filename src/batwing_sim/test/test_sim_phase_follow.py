"""The twin following the rig's crank phase (batwing_sim.phase_follow, Twin.follow_phase)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from batwing_sim.params import load_params
from batwing_sim.phase_follow import PhaseFollower, wrap_pi
from batwing_sim.twin import Twin


def test_wrap_pi():
    assert wrap_pi(0.0) == 0.0
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_pi(math.pi) == pytest.approx(-math.pi)
    assert wrap_pi(4 * math.pi + 0.25) == pytest.approx(0.25)


@pytest.mark.parametrize('rate_hz', [100.0, 500.0, 1000.0])
def test_first_order_whatever_the_sample_rate(rate_hz):
    """A constant phase error decays as exp(-t / tau), exactly, at any sample rate."""
    tau, e0 = 0.4, 0.9
    f = PhaseFollower(tau_s=tau)
    offset = 0.0
    n = int(rate_hz)            # 1 s of samples
    for k in range(n + 1):
        offset += f.step(k / rate_hz, e0, offset)   # rig at e0, twin at its offset
    assert offset == pytest.approx(e0 * (1 - math.exp(-1.0 / tau)), rel=1e-12)
    assert f.updates == n


def test_bad_and_missing_phases_change_nothing():
    f = PhaseFollower()
    assert f.step(0.0, 0.3, 0.0) == 0.0           # the first sample only starts the clock
    assert f.step(0.1, math.nan, 0.0) == 0.0       # the rig reports no phase
    assert f.step(0.2, 0.3, 0.0) > 0.0
    assert f.step(0.15, 0.3, 0.0) == 0.0           # out of order
    with pytest.raises(ValueError, match='tau_s'):
        PhaseFollower(tau_s=0.0)


def _rig_and_twin(follow: bool, lag_s: float = 0.08, f_hz: float = 2.5, seconds: float = 8.0):
    p = load_params()
    rig, twin = Twin(p), Twin(p)
    twin.command(True, f_hz, 1.0, 0.0)        # the twin starts its schedule at once, the rig
    follower = PhaseFollower(tau_s=0.5)       # lag_s later
    out = []
    for k in range(1, int(seconds * 500) + 1):
        t = k / 500.0
        if abs(t - lag_s) < 1e-9:
            rig.command(True, f_hz, 1.0, t)
        r = rig.advance_to(t)
        if follow:
            twin.follow_phase(follower, t, r.phase_rad)
        s = twin.advance_to(t)
        out.append((t, r.phase_rad, s.phase_rad, r.q[0], s.q[0], r.q[1], s.q[1]))
    return np.array(out)


def test_the_twin_locks_onto_a_lagging_rig():
    """A rig 80 ms behind (its crank's lag): followed, the twin turns at the rig's crank angle
    and its wing settles on the rig's motion; unfollowed it stays 80 ms ahead for good."""
    lone = _rig_and_twin(follow=False)
    tail = lone[:, 0] > 6.0
    lone_err = np.abs([wrap_pi(a - b) for a, b in zip(lone[tail, 1], lone[tail, 2])])
    assert lone_err.min() == pytest.approx(2 * math.pi * 2.5 * 0.08, rel=1e-6)
    run = _rig_and_twin(follow=True)
    err = np.abs([wrap_pi(a - b) for a, b in zip(run[tail, 1], run[tail, 2])])
    assert err.max() < 1e-3                      # phase: locked
    assert np.abs(run[tail, 3] - run[tail, 4]).max() < 2e-3     # shoulder angle [rad]
    late = run[:, 0] > 7.5                       # the passive fold q2 [rad] settles on the
    assert np.abs(run[late, 5] - run[late, 6]).max() < 2e-3     # rig's (small damping: slowly)
    assert np.abs(lone[tail, 3] - lone[tail, 4]).max() > 0.5


def test_a_stopped_rig_resets_the_follower():
    p = load_params()
    twin = Twin(p)
    follower = PhaseFollower()
    assert twin.follow_phase(follower, 0.1, 1.0) == 0.0     # the twin is not flapping
    twin.command(True, 2.0, 0.0, 0.2)
    rig = lambda t: twin.schedule.phase(t) + 0.5           # noqa: E731 (at the twin's rate)
    assert twin.follow_phase(follower, 0.3, rig(0.3)) == 0.0     # first usable sample
    assert twin.follow_phase(follower, 0.31, rig(0.31)) > 0.0
    assert twin.follow_phase(follower, 0.32, math.nan) == 0.0    # no phase: no change


def test_no_steering_while_the_rig_turns_at_another_frequency():
    """A saturated drive (the rig's crank at 3.38 Hz for a 3.5 Hz command) or a ramp: the
    follower holds the offset, so the twin's path keeps one frequency for phase and velocity."""
    p = load_params()
    rig, twin = Twin(p), Twin(p)
    rig.command(True, 3.38, 1.0, 0.0)
    twin.command(True, 3.5, 1.0, 0.0)
    follower = PhaseFollower(tau_s=0.5)
    for k in range(1, 3001):
        t = k / 500.0
        twin.follow_phase(follower, t, rig.advance_to(t).phase_rad)
        twin.advance_to(t)
    assert twin.schedule.offset_rad == 0.0
    assert follower.held > 2500 and follower.updates < 10
    assert follower.rig_frequency_hz == pytest.approx(3.38, rel=1e-3)
