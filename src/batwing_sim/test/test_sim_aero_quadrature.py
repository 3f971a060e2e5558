"""Eq. 8's closed forms against eq. 7 integrated by quadrature (and the printed eq. 8)."""

import numpy as np
from scipy.integrate import quad

from batwing_sim import derivation
import sympy as sp


def _quadrature(b, tl, w, cr, ct, xlr, v):
    eta = ct / cr

    def cy(y):
        return cr * (1 - 2 * y * (1 - eta) / b)

    def dq(y):
        return (y ** 2 * w ** 2 + v ** 2) * cy(y) / 2    # y^2 qd1^2: squared blade speed

    F = quad(dq, 0, b / 2, epsabs=0, epsrel=1e-13)[0]
    Mx = quad(lambda y: y * dq(y), 0, b / 2, epsabs=0, epsrel=1e-13)[0]
    My = quad(lambda y: (xlr + y * tl - cy(y) / 4) * dq(y), 0, b / 2, epsabs=0, epsrel=1e-13)[0]
    return F, Mx, My


def test_closed_forms_equal_quadrature_and_printed_eq8_differences():
    ac = derivation.aero_closed_forms()
    P = derivation.P
    syms = [ac['b'], ac['tanL'], ac['w'], P['cr'], P['ct'], P['xlr'], P['vinf']]
    F = sp.lambdify(syms, ac['F'])
    Mx = sp.lambdify(syms, ac['Mx'])
    My = sp.lambdify(syms, ac['My'])
    rng = np.random.default_rng(3)
    for _ in range(20):
        b = rng.uniform(0.05, 0.4)
        tl, w = rng.uniform(-0.3, 0.3), rng.uniform(-25, 25)
        cr = rng.uniform(0.005, 0.08)
        ct = rng.uniform(0.1, 1.0) * cr
        xlr, v = 0.2 * cr, rng.uniform(0.0, 8.0)
        args = (b, tl, w, cr, ct, xlr, v)
        Fq, Mxq, Myq = _quadrature(*args)
        assert np.isclose(F(*args), Fq, rtol=1e-11)
        assert np.isclose(Mx(*args), Mxq, rtol=1e-11)
        assert np.isclose(My(*args), Myq, rtol=1e-10, atol=1e-14)
        eta = ct / cr
        # eq. 8 line 1 as printed, with qd1^4 -> qd1^2: equal
        f_nw_pr = cr * ((1 + 3 * eta) * b ** 3 * w ** 2 + 24 * v ** 2 * (1 + eta) * b) / 192
        assert np.isclose(2 * f_nw_pr, Fq * 2, rtol=1e-11)
        # m_x / f_nw as printed has 40 (1 + eta) where the integral gives 40 (1 + 2 eta)
        den = 10 * (1 + 3 * eta) * b ** 2 * w ** 2 + 240 * (1 + eta) * v ** 2
        mx_pr = (3 * (1 + 4 * eta) * b ** 3 * w ** 2 + 40 * (1 + eta) * v ** 2 * b) / den
        mx_fix = (3 * (1 + 4 * eta) * b ** 3 * w ** 2 + 40 * (1 + 2 * eta) * v ** 2 * b) / den
        assert np.isclose(mx_fix, Mxq / Fq, rtol=1e-10)
        if v > 0.5:
            assert not np.isclose(mx_pr, Mxq / Fq, rtol=1e-4)
        # m_y / f_nw as printed: (1 + eta) -> (1 + 2 eta) in the v^2 tan term, and + x_lr
        my_fix = (((3 * (1 + 4 * eta) * tl * b - (6 * eta ** 2 + 3 * eta + 1) * cr) * b ** 2
                   * w ** 2 + 40 * (2 * eta + 1) * tl * v ** 2 * b
                   - 40 * (eta ** 2 + eta + 1) * v ** 2 * cr) / den + xlr)
        assert np.isclose(my_fix, Myq / Fq, rtol=1e-9, atol=1e-12)
