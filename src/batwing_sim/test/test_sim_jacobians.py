"""Every Jacobian of the generated derivation against central finite differences."""

import numpy as np
import pytest

from batwing_sim import _generated as gen
from batwing_sim import outputs as ov
from batwing_sim import derivation, model
from batwing_sim.params import load_params


def _rot(p, qq):
    """Link rotations and COM positions written directly (numpy)."""
    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ra = rx(qq[0]) @ rz(qq[1])
    Rf = Ra @ rz(qq[2])
    Rh = Rf @ rz(qq[3])
    of = Ra @ [0, p.l_a_m, 0]
    oh = of + Rf @ [0, p.l_f_m, 0]
    rc = np.concatenate([Ra @ [0, p.l_a_m / 2, 0], of + Rf @ [0, p.l_f_m / 2, 0],
                         oh + Rh @ [0, p.l_h_m / 2, 0]])
    return (Ra, Rf, Rh), rc


def _fd(f, x, h=1e-6):
    x = np.asarray(x, float)
    cols = []
    for j in range(len(x)):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.fixture(scope='module')
def p():
    return load_params()


@pytest.fixture(scope='module', params=range(4))
def state(request):
    rng = np.random.default_rng(100 + request.param)
    return rng.uniform(-0.8, 0.8, 4), rng.uniform(-12, 12, 4)


def test_T_position_rows_and_omega_rows(p, state):
    qq, qdq = state
    pv = p.vector()
    out = gen.tmt(*qq, *qdq, pv)
    T = np.array(out[:72]).reshape(18, 4)
    J = _fd(lambda x: _rot(p, x)[1], qq)
    np.testing.assert_allclose(T[:9], J, atol=1e-8)
    # omega rows: body angular velocity from R^T dR/dt along qd (finite difference in time)
    h = 1e-6
    Rp, _ = _rot(p, qq + h * qdq)
    Rm, _ = _rot(p, qq - h * qdq)
    R0, _ = _rot(p, qq)
    for i in range(3):
        W = R0[i].T @ (Rp[i] - Rm[i]) / (2 * h)
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(T[9 + 3 * i: 12 + 3 * i] @ qdq, w, atol=1e-6)


def test_convective_term(p, state):
    qq, qdq = state
    pv = p.vector()
    gconv = np.array(gen.tmt(*qq, *qdq, pv)[72:90])

    def Tqd(x):
        return np.array(gen.tmt(*x, *qdq, pv)[:72]).reshape(18, 4) @ qdq
    fd = (Tqd(qq + 1e-6 * qdq) - Tqd(qq - 1e-6 * qdq)) / 2e-6
    np.testing.assert_allclose(gconv, fd, rtol=1e-6, atol=1e-6)


def test_constraint_jacobian(p, state):
    qq, _ = state
    J = _fd(lambda x: model.constraint(p, x, 0.3), qq)
    np.testing.assert_allclose(model.constraint_jacobian(p), J, atol=1e-9)
    np.testing.assert_allclose(model.constraint_jacobian(p) @ model.free_direction(p), 0,
                               atol=1e-15)


def test_tip_cop_and_generalized_forces(p, state):
    qq, qdq = state
    pv = p.vector()
    s = float(np.sign(qdq[0]))
    o = np.array(gen.outputs(*qq, *qdq, s, pv))
    # membrane: Q_k = -dV/dq of V = k_w c_r (b/2 - l0)^2 / 2 in the spanwise part, plus the sweep
    # term; check the whole of Q_k against the eq. 6 integrand with a finite-difference dr_tw/dq
    Jtw = _fd(lambda x: np.array(gen.outputs(*x, *qdq, s, pv)[ov.TIP_WING]), qq)
    Qk = np.array(gen.eom(*qq, *qdq, s, pv)[14:18])
    rx, ry = o[ov.TIP_WING_X], o[ov.TIP_WING_Y]
    cr, ct, xlr, xlt = p.c_r_m, p.c_t_m, p.x_lr_m, p.x_lt_m
    xs = np.linspace(xlr - cr, xlr, 2001)
    lam = (rx - (ct - xlt) + (ct / cr) * (xs - (xlr - cr)) - xs) / ry
    integ = np.trapezoid(lam, xs)
    w = p.membrane_weight_n_per_m2
    Qk_fd = -w * (ry - p.l0_m) * (Jtw[0] * integ + Jtw[1] * cr)
    np.testing.assert_allclose(Qk, Qk_fd, rtol=1e-6, atol=1e-12)
    # aero: Q_aero = (d rp / dq)^T f_aero with qd1 and the sign held
    Jrp = _fd(lambda x: np.array(gen.outputs(*x, *qdq, s, pv)[ov.CENTER_OF_PRESSURE]), qq)
    Qa = np.array(gen.eom(*qq, *qdq, s, pv)[18:22])
    np.testing.assert_allclose(Qa, Jrp.T @ o[ov.AERO_FORCE], rtol=1e-6, atol=1e-12)
    # kinetic energy Hessian is M_bar
    M, _, _, _ = model.mass_and_rhs(p, qq, qdq)
    ke = _fd(lambda v: _fd(lambda u: np.array(gen.outputs(*qq, *u, s, pv)[ov.KINETIC_ENERGY]),
                           v, 1e-3),
             qdq, 1e-3)
    np.testing.assert_allclose(ke, M, rtol=1e-6, atol=1e-10)


@pytest.mark.slow     # the whole sympy derivation and code generation, ~10 s of CPU
def test_generated_code_is_what_the_derivation_writes(tmp_path):
    """The committed _generated.py is up to date with derivation.py."""
    text = derivation.generate(str(tmp_path / 'gen.py'))
    with open(derivation.GENERATED_PATH, encoding='utf-8') as fh:
        assert fh.read() == text, 'run: python -m batwing_sim.derivation'
