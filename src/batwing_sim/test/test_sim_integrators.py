"""Constraint residual, order of RK4, adaptive cross-check, default step size."""

import numpy as np
import pytest

from batwing_sim import integrate, model, twin
from batwing_sim.params import load_params


@pytest.fixture(scope='module')
def p():
    return load_params()


@pytest.fixture(scope='module')
def orbit(p):
    return integrate.periodic_orbit(p)


def test_constraint_residual_through_table1_run(p):
    path = integrate.cosine_path_fn(p)
    q0, qd0 = model.on_manifold(p, 0.04, 0.0, path(0.0))
    tr = integrate.rk4_full(p, q0, qd0, 0.0, 0.8, twin.DEFAULT_DT_S, path,
                            integrate.cosine_breaks(p))
    for ti, qq, qdq in zip(tr.t, tr.q, tr.qd):
        pth = path(ti)
        c = model.constraint(p, qq, pth[0])
        cd = model.constraint_jacobian(p) @ qdq - np.array([pth[1], 0, 0])
        assert np.linalg.norm(c) < 1e-6 and np.linalg.norm(cd) < 1e-6
        sol = model.solve(p, qq, qdq, pth)
        assert sol.residual < 1e-6
        # the accelerations satisfy the differentiated constraints: T_cn qdd = d_lambda
        np.testing.assert_allclose(model.constraint_jacobian(p) @ sol.qdd,
                                   [pth[2], 0, 0], atol=1e-9)
    # without projection the q1 row drifts at the RK4 quadrature error but stays small
    tr2 = integrate.rk4_full(p, q0, qd0, 0.0, 0.8, twin.DEFAULT_DT_S, path,
                             integrate.cosine_breaks(p), projection=False)
    r = [np.linalg.norm(model.constraint(p, qq, path(ti)[0])) for ti, qq in zip(tr2.t, tr2.q)]
    assert max(r) < 1e-6


def _err(p, orbit, dt, ref):
    tr = integrate.rk4_cosine(p, *orbit, 0.8, dt, record_every=int(round(0.02 / dt)))
    return np.max(np.abs(tr.q - ref.q))


def test_rk4_fourth_order(p, orbit):
    ref = integrate.rk4_cosine(p, *orbit, 0.8, 1e-4 / 4, record_every=800)
    e1 = _err(p, orbit, 4e-3, ref)
    e2 = _err(p, orbit, 2e-3, ref)
    e3 = _err(p, orbit, 1e-3, ref)
    assert 13.0 <= e1 / e2 <= 19.0, (e1, e2)
    assert 13.0 <= e2 / e3 <= 19.0, (e2, e3)


def test_full_state_rk4_fourth_order(p, orbit):
    path = integrate.cosine_path_fn(p)
    ref = integrate.rk4_cosine(p, *orbit, 0.4, 1e-4 / 4)
    q0, qd0 = model.on_manifold(p, *orbit, path(0.0))
    errs = []
    for dt in (8e-3, 4e-3):
        tr = integrate.rk4_full(p, q0, qd0, 0.0, 0.4, dt, path, integrate.cosine_breaks(p))
        errs.append(np.max(np.abs(tr.q[-1] - ref.q[-1])))
    assert 13.0 <= errs[0] / errs[1] <= 19.0, errs


def test_rk4_agrees_with_adaptive_over_two_cycles(p, orbit):
    dt = twin.DEFAULT_DT_S
    tr = integrate.rk4_cosine(p, *orbit, 0.8, dt, record_every=5)
    path = integrate.cosine_path_fn(p)
    q0, qd0 = model.on_manifold(p, *orbit, path(0.0))
    ad = integrate.adaptive(p, q0, qd0, tr.t, path, integrate.cosine_breaks(p))
    assert ad.t.shape == tr.t.shape
    assert np.max(np.abs(ad.q - tr.q)) < 1e-6


def test_default_dt_is_the_largest_within_tolerance(p, orbit):
    best, table = twin.default_dt_search(p, *orbit)
    assert best == twin.DEFAULT_DT_S
    orbit_err, start_err = table[best]
    assert orbit_err <= 1e-6 and start_err is not None and start_err <= 0.05
    larger = [dt for dt in table if dt > best]
    assert larger and all(table[dt][0] > 1e-6 or table[dt][1] > 0.05 for dt in larger)


def test_larger_steps_wind_the_wing_round_on_the_recorded_start_up(p):
    """5 ms passes the Table I accuracy test but not the start-up sim_node met (MODEL.md)."""
    u0, ud0 = integrate.periodic_orbit(p)
    _, errors = integrate.default_dt_search(p, u0=u0, ud0=ud0)
    assert errors[5e-3] <= 1e-6                           # accurate on the orbit ...
    assert twin.startup_error(p, 5e-3) > 0.5              # ... unstable on the way there
    assert twin.startup_error(p, twin.DEFAULT_DT_S) < 0.05
