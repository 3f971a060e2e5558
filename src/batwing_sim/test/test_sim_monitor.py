"""The twin's run-time monitors (batwing_sim.monitor): divergence and lag, without ROS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from batwing_sim import fast
from batwing_sim.monitor import (divergence, ERROR, half_span_m, LagMonitor, OK, sample_values,
                                 timing_values, twin_health, WARN)
from batwing_sim.params import load_params
from batwing_sim.twin import flap_run, Twin


@pytest.fixture(scope='module')
def p():
    return load_params()


def _on_manifold(p, q2):
    return np.array([0.2, q2, p.ratio_3 * q2, p.ratio_4 * p.ratio_3 * q2 - p.q4_offset_rad])


def test_half_span_is_the_models_tip_in_the_wing_frame(p):
    tw = Twin(p)
    tw.command(True, 3.0, 0.0, 0.0)
    for t in (0.05, 0.11, 0.2, 0.31):
        s = tw.advance_to(t)
        q1 = float(s.q[0])   # wing frame = R_x(q1) base: y_w = cos(q1) y + sin(q1) z
        y_wing = math.cos(q1) * s.tip[1] + math.sin(q1) * s.tip[2]
        assert half_span_m(p, s.q) == pytest.approx(y_wing, abs=1e-12)


def test_the_fold_stiffens_without_bound_towards_zero_span(p):
    """The physical argument for the bound: d(q2_ddot)/d(q2) near zero span is thousands of
    times that near the outstretched wing, so no fixed step is stable all the way there."""
    def stiffness(q2, e=1e-6):
        f = [fast.reduced(u, 0.0, 0.17, 0.0, 0.0, 1.0, p.vector())[0] for u in (q2 - e, q2 + e)]
        return abs(f[1] - f[0]) / (2 * e)
    edge = next(q2 for q2 in np.arange(0.0, 1.0, 1e-4)
                if half_span_m(p, _on_manifold(p, q2)) <= 0.0)
    assert 0.3 < edge < 0.45            # Table I's couplings: zero span at q2 ~ 0.371 rad
    assert half_span_m(p, _on_manifold(p, edge - 0.005)) < 0.004
    assert stiffness(edge - 0.005) > 500 * stiffness(0.0)               # 3.5 mm from it
    assert stiffness(edge - 0.0025) > 3 * stiffness(edge - 0.005)       # ~ 1/b^2


def test_divergence_flags_zero_span_and_non_finite_states(p):
    qd = np.zeros(4)
    assert divergence(p, _on_manifold(p, 0.0), qd) is None
    assert divergence(p, _on_manifold(p, 0.3), qd) is None
    assert 'zero span' in divergence(p, _on_manifold(p, 0.45), qd)
    assert 'zero span' in divergence(p, _on_manifold(p, -0.35), qd)
    assert 'not finite' in divergence(p, _on_manifold(p, 0.1), np.array([0, math.nan, 0, 0]))


def test_the_issues_case_diverges_and_the_default_step_does_not(p):
    """Issue #10 item 8: dt 50 ms at 10 Hz wound the wrist to 15.7 rad with status OK."""
    commands = [(0.0, True, 10.0, 0.0)]
    q, why = flap_run(p, 0.05, commands, 2.0)
    assert why is not None and 'zero span' in why
    q, why = flap_run(p, 0.0025, commands, 2.0)
    assert why is None and np.max(np.abs(q[:, 3])) < 1.5


def test_lag_ok_warn_then_error_and_back():
    mon = LagMonitor(100.0, period_s=0.002, warn_lag_s=0.1, error_after_s=3.0)
    t = 100.0
    for _ in range(500):          # on time: each sample begun 1 ms after its time
        t += 0.002
        mon.begin(t - 0.001, t)
    assert mon.evaluate(t) == (OK, '')
    levels = []
    for _ in range(5):            # behind in every window: WARN for 3 s, then ERROR
        mon.begin(t + 0.5, t + 0.8)
        t += 1.0
        levels.append(mon.evaluate(t)[0])
    assert levels == [WARN, WARN, ERROR, ERROR, ERROR]
    mon.begin(t + 0.998, t + 0.999)
    t += 1.0
    assert mon.evaluate(t)[0] == OK       # caught up
    mon.begin(t + 0.5, t + 0.501, skipped=40)    # skipping is falling behind too
    t += 1.0
    level, msg = mon.evaluate(t - 0.49)
    assert level == WARN and '40 samples skipped' in msg


def test_lag_counts_a_sample_due_and_not_begun():
    """A publisher stuck in one long step (or gone) is behind although it records nothing."""
    mon = LagMonitor(0.0, period_s=0.002, warn_lag_s=0.1, error_after_s=2.0)
    mon.begin(0.002, 0.0021)
    assert mon.evaluate(0.05)[0] == OK          # the next sample is due in 2 ms: not behind
    assert [mon.evaluate(t)[0] for t in (1.0, 2.0, 3.0)] == [WARN, WARN, ERROR]


def test_lag_monitor_refuses_bad_thresholds():
    with pytest.raises(ValueError, match='warn_lag_s 0.0'):
        LagMonitor(0.0, period_s=0.002, warn_lag_s=0.0)


def test_timing_values():
    v = timing_values([0.002] * 99 + [0.012], [0.001] * 100, 0.002)
    assert v['publish_jitter_max_ms'] == '10.000' and v['publish_delay_p50_ms'] == '1.000'
    assert timing_values([], [], 0.002) == {}


def test_twin_health_and_sample_values_of_real_samples(p):
    """The twin's /diagnostics level and figures: idle before a command, running after one,
    WARN for a sample whose constraint residual or state is broken."""
    from dataclasses import replace
    tw = Twin(p)
    idle = tw.advance_to(0.01)
    assert twin_health(None) == (OK, 'running') and sample_values(None) == {}
    assert twin_health(idle) == (OK, 'idle (no flap command)')
    tw.command(True, 2.0, 0.0, 0.01)
    s = tw.advance_to(0.2)
    assert twin_health(s) == (OK, 'running')
    vals = sample_values(s)
    assert float(vals['q2_rad']) == pytest.approx(float(s.q[1]), abs=1e-6)
    assert float(vals['frequency_hz']) == pytest.approx(s.frequency_hz, abs=1e-4)
    assert float(vals['constraint_residual']) == pytest.approx(s.residual, rel=1e-3)
    assert twin_health(replace(s, residual=1e-3))[0] == WARN
    q = np.array(s.q, dtype=float)
    q[1] = math.nan
    assert twin_health(replace(s, q=q))[0] == WARN
