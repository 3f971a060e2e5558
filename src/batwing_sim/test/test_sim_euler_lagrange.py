"""M_bar and the whole right-hand side against an independent Euler-Lagrange derivation.

Independent of batwing_sim.derivation: the kinetic energy is written from rotation matrices
(body angular velocity from R^T dR/dt, not the paper's recursive formula), Lagrange's equations
are formed symbolically (M = d2L/dqd2, rhs = dL/dq - d2L/dqd dq qd), and the generalised forces
of the membrane (eq. 6) and the aerodynamics (eq. 9) come from quadrature of their integrands and
complex-step derivatives (round-off accurate) of the hand-tip and CoP positions.
"""

import numpy as np
import pytest
import sympy as sp

from batwing_sim import model
from batwing_sim.params import load_params

q = sp.symbols('a1:5', real=True)
qd = sp.symbols('b1:5', real=True)
t = sp.Symbol('t', real=True)


def _rx(a):
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def _rz(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def _lagrangian_terms(p):
    la, lf, lh = p.l_a_m, p.l_f_m, p.l_h_m
    fq = [sp.Function(f'f{i}')(t) for i in range(4)]
    Ra = _rx(fq[0]) * _rz(fq[1])
    Rf = Ra * _rz(fq[2])
    Rh = Rf * _rz(fq[3])
    of = Ra * sp.Matrix([0, la, 0])
    oh = of + Rf * sp.Matrix([0, lf, 0])
    rcs = [Ra * sp.Matrix([0, la / 2, 0]), of + Rf * sp.Matrix([0, lf / 2, 0]),
           oh + Rh * sp.Matrix([0, lh / 2, 0])]
    masses = [p.m_a_kg, p.m_f_kg, p.m_h_kg]
    inertias = [p.I_a_kg_m2, p.I_f_kg_m2, p.I_h_kg_m2]
    sub = {sp.Derivative(fq[i], t): qd[i] for i in range(4)}
    sub2 = {fq[i]: q[i] for i in range(4)}
    KE = 0
    V = 0
    for R, rc, m, I in zip((Ra, Rf, Rh), rcs, masses, inertias):
        v = rc.diff(t)
        W = R.T * R.diff(t)                      # skew(omega_body)
        w = sp.Matrix([W[2, 1], W[0, 2], W[1, 0]])
        KE += m * (v.T * v)[0] / 2 + sum(I[k] * w[k] ** 2 for k in range(3)) / 2
        V += p.g_m_s2 * m * (np.sin(p.alpha_a_rad) * rc[0] + np.cos(p.alpha_a_rad) * rc[2])
    KE = KE.subs(sub).subs(sub2)
    V = V.subs(sub2)
    L = KE - V
    qv, qdv = sp.Matrix(q), sp.Matrix(qd)
    pL = sp.Matrix([L]).jacobian(qdv).T
    M = pL.jacobian(qdv)
    rhs = sp.Matrix([L]).jacobian(qv).T - pL.jacobian(qv) * qdv
    return (sp.lambdify([q, qd], M, 'numpy'), sp.lambdify([q, qd], rhs, 'numpy'))


def _tip_wing(p, qq):
    """Hand tip in the wing frame (complex-safe numpy)."""
    a2, a3, a4 = qq[1], qq[1] + qq[2], qq[1] + qq[2] + qq[3]
    x = -(p.l_a_m * np.sin(a2) + p.l_f_m * np.sin(a3) + p.l_h_m * np.sin(a4))
    y = p.l_a_m * np.cos(a2) + p.l_f_m * np.cos(a3) + p.l_h_m * np.cos(a4)
    return x, y


def _membrane_q(p, qq):
    """Eq. 6 integrated by Gauss-Legendre over x, dr_tk/dq by complex step."""
    xs, ws = np.polynomial.legendre.leggauss(8)
    cr, ct = p.c_r_m, p.c_t_m
    xte, xlr = p.x_lr_m - cr, p.x_lr_m
    x = 0.5 * (xlr - xte) * xs + 0.5 * (xlr + xte)
    w = 0.5 * (xlr - xte) * ws
    eta = ct / cr
    rx, ry = _tip_wing(p, qq)
    b = 2 * ry
    lam = (rx - (ct - p.x_lt_m) + eta * (x - xte) - x) / (b / 2)   # spring sweep (geometric)
    Q = np.zeros(4)
    for j in range(1, 4):
        e = np.zeros(4, complex)
        e[j] = 1e-30j
        rxj, ryj = _tip_wing(p, np.asarray(qq, complex) + e)
        drx, dry = rxj.imag / 1e-30, ryj.imag / 1e-30
        # d rt_k / dq_j in the wing frame = (drx, dry, 0) for every x; f_k = -(lam, 1, 0)
        Q[j] = np.sum(w * p.membrane_weight_n_per_m2 * (ry - p.l0_m) * -(drx * lam + dry))
    return Q


def _aero_q(p, qq, qdq):
    """Eq. 7 by quadrature, eq. 9 with d rp/dq by complex step."""
    ys, wy = np.polynomial.legendre.leggauss(10)
    cr, ct = p.c_r_m, p.c_t_m
    eta = ct / cr
    w1 = qdq[0]
    s = np.sign(w1)

    def cop_and_force(qc):
        rx, ry = _tip_wing(p, qc)
        b = 2 * ry
        y = 0.25 * b * (ys + 1)
        wq = 0.25 * b * wy
        tl = 2 * (rx + p.x_lt_m - p.x_lr_m) / b
        cy = cr * (1 - 2 * y * (1 - eta) / b)
        dq = (y ** 2 * w1 ** 2 + p.v_inf_m_s ** 2) * cy / 2
        F = np.sum(wq * dq)
        X = np.sum(wq * (p.x_lr_m + y * tl - cy / 4) * dq) / F
        Y = np.sum(wq * y * dq) / F
        c, sn = np.cos(qc[0]), np.sin(qc[0])
        rp = np.array([X, c * Y, sn * Y])
        AR = 2 * b / (cr * (1 + eta))
        t25 = tl - (1 - eta) / (AR * (1 + eta))
        k = np.pi * AR * np.sqrt(1 + t25 ** 2) / p.a0_per_rad
        a = np.pi * AR / (1 + np.sqrt(1 + k ** 2))
        CL = a * p.alpha_a_rad
        CD = p.cd0 + CL ** 2 / (np.pi * AR * p.e_w)
        fn = p.rho_kg_m3 * (CL + CD * p.alpha_a_rad) * F
        ft = p.rho_kg_m3 * (CL * p.alpha_a_rad - CD) * F
        f = np.array([ft, sn * fn * s, -c * fn * s])          # R_x(q1) [ft, 0, -fn s]
        return rp, f

    _, f = cop_and_force(np.asarray(qq, float))
    Q = np.zeros(4)
    for j in range(4):
        e = np.zeros(4, complex)
        e[j] = 1e-30j
        rpj, _ = cop_and_force(np.asarray(qq, complex) + e)
        Q[j] = (rpj.imag / 1e-30) @ f.real
    return Q


@pytest.mark.slow
def test_mass_matrix_and_rhs_match_independent_lagrange():
    p = load_params(overrides={'c_v_n_m_s': 0.0, 'gyroscopic': True})
    Mf, rhsf = _lagrangian_terms(p)
    rng = np.random.default_rng(7)
    for _ in range(5):
        qq = rng.uniform(-1.0, 1.0, 4)
        qdq = rng.uniform(-10.0, 10.0, 4)
        M, d_eom, Qk, Qa = model.mass_and_rhs(p, qq, qdq)
        M_el = np.array(Mf(qq, qdq), float)
        rhs_el = np.array(rhsf(qq, qdq), float).ravel()
        scale_m = np.max(np.abs(M_el))
        assert np.max(np.abs(M - M_el)) < 1e-12 * scale_m
        Qk_ind = _membrane_q(p, qq)
        Qa_ind = _aero_q(p, qq, qdq)
        np.testing.assert_allclose(Qk, Qk_ind, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(Qa, Qa_ind, rtol=1e-9, atol=1e-14)
        full = rhs_el + Qk_ind + Qa_ind
        assert np.max(np.abs(d_eom - full)) < 1e-11 * np.max(np.abs(full))
        # the paper's numeric T^T M T route gives the same numbers
        M2, d2 = model.tmt_mass_and_rhs(p, qq, qdq)
        assert np.max(np.abs(M2 - M)) < 1e-13 * scale_m
        assert np.max(np.abs(d2 - d_eom)) < 1e-12 * np.max(np.abs(full))


@pytest.mark.slow
def test_printed_convective_term_without_gyroscopic_torque_is_not_lagrange():
    """As printed (no omega x I omega) the rotational rows miss a term (MODEL.md)."""
    p = load_params(overrides={'gyroscopic': False, 'membrane': False, 'aero': False})
    _, rhsf = _lagrangian_terms(p)
    qq, qdq = np.array([0.3, 0.2, -0.4, 0.5]), np.array([8.0, 3.0, -2.0, 4.0])
    _, d_eom, _, _ = model.mass_and_rhs(p, qq, qdq)
    rhs_el = np.array(rhsf(qq, qdq), float).ravel()
    assert np.max(np.abs(d_eom - rhs_el)) > 1e-4 * np.max(np.abs(rhs_el))
