"""batwing_bringup.job_events on made-up RigStatus sequences (issue #24 §3)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from batwing_bringup.job_events import RigEvents
from batwing_bringup.job_report import rig_events

UP, DOWN, TIMEOUT = 2, 0, 3


def _st(frames, link=UP, latched=False, resets=0, error=''):
    return SimpleNamespace(link_state=link, frames_received=frames, stop_latched=latched,
                           device_resets=resets, last_error=error)


def _started(t0=0.0):
    """RigEvents of a run that started (graph ready) at t0."""
    ev = RigEvents()
    ev.started(t0)
    return ev


def _feed(ev, rows, t=0.0, dt=0.1):
    for row in rows:
        ev.status(t, row)
        t += dt
    return t


def test_a_steady_run_has_no_events():
    ev = _started()
    t = _feed(ev, [_st(100 * k) for k in range(100)])
    ev.finish(t)
    assert ev.events == [] and ev.progress_text(t) == ''
    problems, notes = [], []
    rig_events(ev, 0.0, problems, notes)
    assert problems == [] and notes == []


def test_a_freeze_is_a_link_loss_a_latch_and_a_stretch_without_data_with_its_length():
    ev = _started()
    t = _feed(ev, [_st(100 * k) for k in range(1, 11)])            # 0.0 .. 0.9 s, flowing
    t = _feed(ev, [_st(1000)] * 5, t)                              # standing still 0.5 s
    t = _feed(ev, [_st(1000, TIMEOUT, True, error='motors stopped: link lost')] * 15, t)
    assert 'NO RIG DATA for' in ev.progress_text(t) and 'STOP LATCHED' in ev.progress_text(t)
    t = _feed(ev, [_st(1000 + 100 * k, UP, True) for k in range(1, 6)], t)
    ev.finish(t)
    kinds = [e.kind for e in ev.events]
    assert sorted(kinds) == ['latch', 'link_lost', 'no_rig_data']
    gap = next(e for e in ev.events if e.kind == 'no_rig_data')
    assert abs(gap.length_s - 2.1) < 1e-6 and not gap.open   # 0.9 s -> 3.0 s
    lost = next(e for e in ev.events if e.kind == 'link_lost')
    assert abs(lost.length_s - 1.6) < 1e-6                    # last UP 1.4 s -> UP at 3.0 s
    problems = ev.problems(0.0)
    assert any(p.startswith('no rig data for 2.1 s from t = 0.9 s') for p in problems)
    assert any(p.startswith('motor stop latched at t = 1.5 s: motors stopped') for p in problems)
    d = ev.as_dict(0.0)
    assert d['counts'] == {'latch': 1, 'link_lost': 1, 'rig_restart': 0, 'no_rig_data': 1}
    assert d['no_rig_data_s'] == 2.1


def test_a_short_link_loss_is_a_note_and_a_board_reset_a_restart():
    ev = _started()
    t = _feed(ev, [_st(100 * k) for k in range(1, 5)])
    t = _feed(ev, [_st(450, TIMEOUT)], t)
    t = _feed(ev, [_st(500 + 100 * k, UP, resets=1) for k in range(1, 5)], t)
    ev.finish(t)
    assert [e.kind for e in ev.events] == ['rig_restart']
    assert ev.short_link_losses == 1 and 'shorter than the watchdog' in ev.notes()[0]


def test_data_that_never_comes_back_is_a_stretch_to_the_end():
    ev = _started()
    t = _feed(ev, [_st(100 * k) for k in range(1, 4)])
    ev.finish(t + 30.0)                 # the driver gone: no RigStatus for 30 s
    (e,) = ev.events
    assert e.kind == 'no_rig_data' and e.open and e.length_s > 30.0
    assert 'to the end of the run' in e.line(0.0) and 'no rig status either' in e.line(0.0)


def test_wing_events_are_a_note():
    ev = _started()
    ev.diagnostics({'wing_resets': '2', 'wing_domain_exits': '5', 'other': 'x'})
    ev.diagnostics({'wing_resets': 'bad'})
    assert ev.as_dict(0.0)['wing_resets'] == 2 and ev.as_dict(0.0)['wing_domain_exits'] == 5
    assert 'reset 2 time(s)' in ev.notes()[0] and '5 time(s)' in ev.notes()[0]


def test_a_stretch_before_the_run_starts_is_no_event_and_one_across_it_counts_from_it():
    """The driver configured, link UP, then inactive while batwing-run waits for the recorder:
    no RigStatus for 0.7 s before the graph is ready (CI, 25 December: a PROBLEM line then).
    Job times are monotonic seconds, far from 0."""
    ev = RigEvents()
    t = _feed(ev, [_st(0)], t=5000.0)                       # configured: UP, no frames yet
    t = _feed(ev, [_st(100 * k) for k in range(1, 5)], t + 0.7)     # active: frames flow
    ev.started(t)
    t = _feed(ev, [_st(500 + 100 * k) for k in range(20)], t)
    ev.finish(t)
    assert ev.events == []
    ev = RigEvents()                 # frames stand still from 5000.3 s, the run starts later
    _feed(ev, [_st(100 * k) for k in range(1, 5)], t=5000.0)     # 5000.0 .. 5000.3 s
    ev.started(5001.4)
    ev.status(5001.5, _st(400))
    ev.finish(5003.5)
    (e,) = ev.events
    assert e.kind == 'no_rig_data' and e.open
    assert e.t == pytest.approx(5001.4) and e.length_s == pytest.approx(2.1)   # from the start
