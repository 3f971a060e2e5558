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


def _stalling(timeout=TIMEOUT):
    return DriveSwitch(True, timeout, RIG_WAIT, started=100.0, topic=full(MOTOR_CURRENTS),
                       stall_s=0.25)


def _checks(sw, g, t0, t1, every=0.05):
    """check() every ``every`` s from t0 to t1 (sim_node's publisher thread); the decisions."""
    out, k = [], 0
    while t0 + k * every <= t1 + 1e-12:
        out.append(sw.check(t0 + k * every, g))
        k += 1
    return out


def test_a_stall_of_the_process_is_no_silence_of_the_rig():
    """2 s without a check (the machine stalled): the rig's samples of those 2 s wait in the
    queue, so the measured drive stays; the same 2 s of real checks without a crank angle
    fall back."""
    sw, g = _stalling(), Graph(1)
    sw.rig_sample(100.0)
    sw.measured_sample(100.0)
    assert all(d.rig_drives for d in _checks(sw, g, 100.0, 100.2))
    d = sw.check(102.2, g)                       # woke 2 s later: a stall
    assert d.rig_drives and d.why is None and sw.measured_on
    assert sw.stalls == 1 and sw.longest_stall_s == pytest.approx(2.0)
    sw.measured_sample(102.21)                  # the queued samples come
    assert all(d.rig_drives for d in _checks(sw, g, 102.25, 102.21 + TIMEOUT - 0.01))
    # awake and without a crank angle for phase_timeout_s: the fallback, at its time
    ds = _checks(sw, g, 102.25, 103.0)
    first = next(i for i, d in enumerate(ds) if not d.rig_drives)
    assert 102.25 + 0.05 * first == pytest.approx(102.21 + TIMEOUT, abs=0.051)
    assert ds[first].fallback and sw.fallbacks == 1 and sw.stalls == 1


def test_checks_just_inside_stall_s_count_as_time_awake():
    sw, g = _stalling(), Graph(1)
    sw.rig_sample(100.0)
    sw.measured_sample(100.0)
    ds = _checks(sw, g, 100.0, 101.0, every=0.24)
    assert sw.stalls == 0 and sw.fallbacks == 1
    assert [d.rig_drives for d in ds].count(False) >= 1


def test_a_stall_while_waiting_for_the_rig_extends_the_wait():
    sw, g = _stalling(), Graph(0)
    assert all(d.rig_drives for d in _checks(sw, g, 100.0, 105.0))
    assert sw.check(111.0, g).rig_drives         # 6 s stalled: only 5 s of the 10 s waited
    ds = _checks(sw, g, 111.05, 117.0)
    first = next(i for i, d in enumerate(ds) if not d.rig_drives)
    assert 111.05 + 0.05 * first == pytest.approx(116.0, abs=0.051)
    assert 'no rig publishes' in ds[first].why and sw.stalls == 1
