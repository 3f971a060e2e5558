"""batwing-sim-efficiency: the batch kernel's work against the full-state integrator, variants."""

import json
import math

import numpy as np
import pytest
from scipy.integrate import simpson

from batwing_sim import distributed, efficiency, fast, integrate, model
from batwing_sim.params import load_params


def _run(wings):
    return dict(distributed.evaluate_batch(wings))


@pytest.mark.slow
def test_upstroke_work_equals_full_state_quadrature():
    """Kernel (reduced RK4, trapezoid of lambda_1 q1_dot at 400 steps/cycle) against the
    full-state RK4 with projection and model.solve's KKT multiplier, Simpson on 2000 points."""
    p = load_params()
    settle = 30
    w = efficiency.variant_wings(p, 2.5, 400, settle, ('folding',))['folding']
    w = distributed.Wing(**{**w.__dict__, 'keep_path': True})
    res = _run([w])[w.key]
    period = 2 * math.pi / p.omega_rad_s
    t0 = settle * period
    path = integrate.cosine_path_fn(p)
    q0, qd0 = model.on_manifold(p, res['u_rad'][0], res['ud_rad_s'][0], path(t0))
    n = 2000
    tr = integrate.rk4_full(p, q0, qd0, t0, t0 + period / 2, period / 2 / n, path,
                            integrate.cosine_breaks(p))
    lam1 = np.array([model.solve(p, q, qd, path(t), sign_qd1=1.0).lagrange[0]
                     for t, q, qd in zip(tr.t, tr.q, tr.qd)])
    power = lam1 * tr.qd[:, 0]
    work = simpson(np.maximum(power, 0.0), x=tr.t)
    assert work > 0.1
    assert abs(res['upstroke_work_j'] - work) < 2e-4 * work, (res['upstroke_work_j'], work)
    # the full-state orbit is the kernel's: q2 at the top of the stroke agrees
    assert abs(tr.q[-1, 1] - res['u_rad'][200]) < 1e-6


def test_held_extended_wing_does_not_fold_and_sits_at_the_largest_span():
    p = load_params()
    wings = efficiency.variant_wings(p, 4.0, 100, 3, ('folding', 'held_extended'))
    res = _run(list(wings.values()))
    held = efficiency.figures(res[wings['held_extended'].key])
    fold = efficiency.figures(res[wings['folding'].key])
    assert held['fold_deg'] == 0.0
    assert held['span_min_m'] == held['span_max_m']
    assert fold['fold_deg'] > 1.0
    assert fold['span_max_m'] <= held['span_max_m'] + 1e-12   # extended = the largest span


def test_chord_distribution_term_equals_quadrature_of_eq6():
    """n^T Q_k from the closed form (uniform: the generated eq. 6; linear k(x): direct
    quadrature of eq. 6's integrand with the weighted stiffness)."""
    p = load_params()
    pv = p.vector()
    kw, l0, cr, ct, xlr, xlt = pv[17:23]
    n = model.free_direction(p)
    xs, wq = np.polynomial.legendre.leggauss(8)
    x = -(cr - xlr) + (xs + 1) * cr / 2
    wq = wq * cr / 2
    for u, q1 in ((0.05, 0.3), (-0.02, -1.0), (0.2, 0.9)):
        q = np.array([q1, u, p.ratio_3 * u, p.ratio_3 * p.ratio_4 * u - p.q4_offset_rad])
        _, _, Qk, _ = model.mass_and_rhs(p, q, np.zeros(4), 1.0)
        rx, ry, drx, dry = fast.tip_wing_and_slope(u, pv)
        tip = model.solve(p, q, np.zeros(4), (q1, 0.0, 0.0), 1.0).tip_wing
        assert np.allclose([rx, ry], tip[:2], atol=1e-15)
        lam = (rx - (ct - xlt) + (ct / cr) * (x + (cr - xlr)) - x) / ry
        integrand = -(ry - l0) * (lam * drx + dry)
        assert math.isclose(np.sum(wq * kw * integrand), n @ Qk, rel_tol=1e-12)
        for beta in (1.0, -1.0, 0.3):
            k = kw * (1 + beta * (x - (xlr - cr / 2)) / (cr / 2))
            extra = np.sum(wq * k * integrand) - n @ Qk
            assert math.isclose(fast.chord_distribution_force(u, beta, pv), extra,
                                rel_tol=1e-9, abs_tol=1e-15)


@pytest.mark.slow
def test_cli_writes_json_with_the_issue_keys(tmp_path):
    out = tmp_path / 'eff'
    assert efficiency.main(['--out', str(out), '--freqs', '1.5,4', '--steps', '100',
                            '--settle', '4', '--workers', '0']) == 0
    data = json.loads((out / 'efficiency.json').read_text())
    assert set(data['variants']) == set(efficiency.VARIANTS)
    for row in data['by_frequency'].values():
        for v in efficiency.VARIANTS:
            for key in ('upstroke_work_j', 'cycle_work_j', 'upstroke_drag_impulse_n_s',
                        'fold_deg', 'mean_lift_n', 'upstroke_saving'):
                assert key in row[v]
        assert row['held_extended']['upstroke_saving'] == 0.0
    assert 'conclusion' in data and (out / 'efficiency.png').stat().st_size > 5000


def test_threshold_frequency():
    f = [1, 2, 3, 4]
    assert efficiency.threshold_frequency(f, [0.2, 0.01, 0.06, 0.1]) == 3
    assert efficiency.threshold_frequency(f, [0.2, 0.1, 0.06, 0.01]) is None
    assert efficiency.threshold_frequency(f, [0.2, 0.1, None, 0.1]) == 4
