"""sim_node's drive hand-overs (batwing_sim.drive_switch), on a fake clock: waiting for the rig,
the measured drive, the fallback to the schedule and back, each reason said once."""

from __future__ import annotations

import pytest

from batwing_common.topics import MOTOR_CURRENTS, full
from batwing_sim.drive_switch import GRAPH_CHECK_S, DriveSwitch

TIMEOUT, RIG_WAIT = 0.5, 10.0


def _switch(measured=True):
    return DriveSwitch(measured, TIMEOUT, RIG_WAIT, started=100.0, topic=full(MOTOR_CURRENTS))


class Graph:
    """The rig topic's publisher count, and how often it was asked."""

    def __init__(self, n=0):
        self.n, self.asked = n, 0

    def __call__(self):
        self.asked += 1
        return self.n


def test_command_drive_never_waits_and_never_follows_the_rig():
    sw, g = _switch(measured=False), Graph(1)
    assert sw.now_label == 'command'
    assert sw.check(100.0, g).rig_drives is False and sw.check(200.0, g).why is None
    assert g.asked == 0


def test_without_a_rig_the_schedule_starts_after_rig_wait_s_once_with_its_reason():
    sw, g = _switch(), Graph(0)
    assert sw.now_label == 'waiting for the rig'
    for t in (100.0, 105.0, 100.0 + RIG_WAIT):
        d = sw.check(t, g)
        assert d.rig_drives and d.why is None
    d = sw.check(100.0 + RIG_WAIT + 0.01, g)
    assert not d.rig_drives and not d.fallback
    assert d.why == (f"no rig publishes {full(MOTOR_CURRENTS)} (10 s): the twin follows its "
                     "flap schedule until the rig's crank angles come")
    assert sw.now_label == 'command' and sw.check(200.0, g).why is None     # said once


def test_a_rig_that_publishes_keeps_it_waiting_and_one_that_went_away_times_out_sooner():
    sw, g = _switch(), Graph(1)
    for k in range(200):          # 20 s of a driver up but no sample yet: it waits
        assert sw.check(100.0 + 0.1 * k, g).rig_drives
    assert g.asked <= 200 * 0.1 / GRAPH_CHECK_S + 1
    g.n = 0                       # the driver went away: phase_timeout_s, not rig_wait_s
    t_gone = 100.0 + 0.1 * 199
    assert sw.check(t_gone + TIMEOUT - 0.05, g).rig_drives
    d = sw.check(t_gone + TIMEOUT + 0.2, g)
    assert not d.rig_drives and '(0.5 s)' in d.why


def test_the_graph_is_asked_at_most_every_graph_check_s():
    sw, g = _switch(), Graph(1)
    for k in range(1000):
        sw.check(100.0 + 0.001 * k, g)        # 1 s of checks at 1 kHz
    assert g.asked == pytest.approx(1.0 / GRAPH_CHECK_S, abs=1)


def test_samples_without_a_crank_angle_end_the_wait_after_phase_timeout_s():
    sw, g = _switch(), Graph(1)
    sw.rig_sample(101.0)
    sw.rig_sample(101.3)                      # the first one counts
    assert sw.check(101.0 + TIMEOUT, g).rig_drives
    d = sw.check(101.0 + TIMEOUT + 0.01, g)
    assert not d.rig_drives and 'flap_phase_rad NaN' in d.why and not d.fallback


def test_measured_then_fallback_then_back_each_said_once_and_counted():
    sw, g = _switch(), Graph(1)
    sw.rig_sample(101.0)
    assert sw.measured_sample(101.0) is True                 # the measured drive starts
    assert sw.measured_sample(101.002) is False
    assert sw.now_label == 'measured'
    assert sw.recheck_in(101.1, 0.002) == pytest.approx(101.002 + TIMEOUT - 101.1)
    assert sw.recheck_in(102.0, 0.002) == 0.002              # at least one period
    assert sw.check(101.002 + TIMEOUT, g).rig_drives
    d = sw.check(101.002 + TIMEOUT + 0.001, g)
    assert d.fallback and not d.rig_drives and sw.fallbacks == 1
    assert d.why.startswith('no rig crank angle for 0.5 s')
    assert sw.check(103.0, g).why is None and sw.now_label == 'command'
    assert sw.measured_sample(104.0) is True and sw.now_label == 'measured'
    assert sw.check(104.0 + TIMEOUT + 0.1, g).fallback and sw.fallbacks == 2
    assert g.asked == 0            # the graph is only asked while waiting
