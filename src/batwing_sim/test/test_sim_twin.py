"""The twin: same trajectory as the batch integrator, sampling does not disturb it."""

import math

import numpy as np
import pytest

from batwing_sim import integrate, twin
from batwing_sim.params import load_params


def test_twin_matches_cosine_run_and_sampling_is_transparent():
    p = load_params()
    u0, ud0 = integrate.periodic_orbit(p)
    # the paper's path q1 = -A cos(omega t) + mean: a step to 2.5 Hz at t = 0, phase 0
    tw = twin.Twin(p, u0=u0, ud0=ud0)
    tw.command(True, p.frequency_hz, 0.0, 0.0)
    tw2 = twin.Twin(p, u0=u0, ud0=ud0)
    tw2.command(True, p.frequency_hz, 0.0, 0.0)
    ref = integrate.rk4_cosine(p, u0, ud0, 0.8, twin.DEFAULT_DT_S)
    samples = [tw.advance_to(t) for t in np.arange(1, 401) * 0.002]   # 500 Hz, off-grid
    last = tw2.advance_to(0.8)
    np.testing.assert_allclose(samples[-1].q, ref.q[-1], atol=1e-10)
    np.testing.assert_allclose(last.q, samples[-1].q, atol=1e-12)
    assert all(s.residual < 1e-9 for s in samples)
    assert samples[-1].seq == 400
    s = samples[100]
    assert s.frequency_hz == pytest.approx(2.5) and 0 <= s.phase_rad < 2 * math.pi
    assert np.all(np.isfinite([s.upstroke_current_a, s.downstroke_current_a]))


def test_twin_stops_and_refuses_bad_calls():
    p = load_params(overrides={'c_v_n_m_s': 2e-3})
    tw = twin.Twin(p)
    tw.command(True, 2.0, 0.5, 0.1)
    tw.advance_to(1.0)
    tw.command(False, 0.0, 0.5, 1.0)
    s = tw.advance_to(2.0)
    assert not s.running and s.frequency_hz == 0.0 and s.qd[0] == 0.0
    with pytest.raises(twin.TwinError, match='t_s'):
        tw.advance_to(1.5)
    with pytest.raises(ValueError, match='frequency_hz'):
        tw.command(True, float('nan'), 0.5, 2.0)
    with pytest.raises(twin.TwinError, match='dt_s'):
        twin.Twin(p, dt_s=0.0)


def test_compiled_full_solve_equals_model_solve():
    from batwing_sim import fast, model
    p = load_params()
    rng = np.random.default_rng(5)
    for _ in range(5):
        qq, qdq = rng.uniform(-1, 1, 4), rng.uniform(-10, 10, 4)
        path = (qq[0], qdq[0], rng.uniform(-300, 300))
        ref = model.solve(p, qq, qdq, path)
        qdd, lam, Qk, Qa, o = fast.solve_full(qq, qdq, path[2], float(np.sign(qdq[0])),
                                              p.vector())
        np.testing.assert_allclose(qdd, ref.qdd, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(lam, ref.lagrange, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(o[8:11], ref.tip, atol=1e-15)
        np.testing.assert_allclose(Qk, ref.membrane_generalized, atol=1e-15)


def test_reversal_on_a_step_end_is_handled():
    """Stroke reversals that land on the step grid (phase = k pi at t_k) need no split."""
    p = load_params()
    tw = twin.Twin(p, u0=0.06, ud0=0.0)
    tw.command(True, p.frequency_hz, 0.0, 0.0)
    s = tw.advance_to(4.0)            # 0.2 s half period = 80 steps of 2.5 ms exactly
    assert np.isfinite(s.q).all() and s.time_s == 4.0


def test_the_stable_step_range_up_to_max_frequency():
    from batwing_sim.twin import DEFAULT_DT_S, max_stable_dt_s, STABLE_DT_S
    assert max_stable_dt_s(10.0) == DEFAULT_DT_S     # the default is inside it, just
    assert max_stable_dt_s(10.0) < 0.05              # issue #10 item 8's step is not
    assert max_stable_dt_s(0.5) == 0.01 and max_stable_dt_s(0.1) == 0.01
    assert max_stable_dt_s(0.65) == 0.003            # 0.7 Hz, the next tabulated, counts too
    assert max_stable_dt_s(45.0) == 0.00025 == max_stable_dt_s(100.0)
    limits = [max_stable_dt_s(f) for f, _ in STABLE_DT_S]
    assert all(b <= a for a, b in zip(limits, limits[1:]))
    freqs = [f for f, _ in STABLE_DT_S]
    assert freqs == sorted(freqs) and freqs[-1] >= 100.0   # max_frequency_hz's whole range


def test_the_limiting_table_entry_holds():
    """0.8 Hz (STABLE_DT_S): from rest with a step, 2.5 ms stays the reference's motion and
    3 ms folds the wing through zero span (flap_cases' 'step start'; stable_dt_search)."""
    from batwing_sim.twin import flap_cases, flap_run
    p = load_params()
    commands, t_end = flap_cases(0.8)['step start']
    ref, why = flap_run(p, 1.25e-4, commands, t_end)
    assert why is None
    q, why = flap_run(p, 0.0025, commands, t_end)
    assert why is None and len(q) == len(ref)
    assert np.max(np.abs(q - ref)) < 0.5
    q, why = flap_run(p, 0.003, commands, t_end)
    assert why is not None and 'zero span' in why


def test_the_stage_array_is_the_schedules_shoulder_path():
    """Twin._stages (the RK4 stages' shoulder path, written out for speed) gives exactly
    FlapSchedule.shoulder at a, the midpoint and b: before, in and after a ramp, with a phase
    offset (the rig follower's)."""
    p = load_params(None)
    tw = twin.Twin(p)
    tw.command(True, 3.0, 0.4, 0.1)
    tw.schedule.offset_rad = 0.37
    A, qm = p.amplitude_rad, p.q1_mean_rad
    for a in np.linspace(0.0, 1.0, 201):
        h = 0.0025
        b = a + h
        st = tw._stages(a, h, b).copy()
        for row, t in enumerate((a, a + 0.5 * h, b)):
            assert tuple(st[row]) == tw.schedule.shoulder(t, A, qm), (a, row)
