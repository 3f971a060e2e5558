"""Fast path: RK4 on the single free coordinate u = q2, compiled with numba.

With q1 prescribed, the constraints of eq. 1 leave one degree of freedom:
q = [q1(t), u, r3 u, r3 r4 u - off4]. The generated ``reduced`` function (from the same sympy
derivation as the full system) gives udd = n^T (d_EOM - M_bar e1 q1dd) / (n^T M_bar n), n the
null space of T_cn. RK4 then needs no linear solve and keeps the constraints exactly. The full
outputs (all four qdd, the three multipliers) come from :func:`batwing_sim.model.solve` at the
instants they are wanted.

The aerodynamic normal force switches with sign(q1_dot) (eq. 9). A step that contains a zero
of q1_dot is split there and each part uses the sign at its midpoint, so the right-hand side is
smooth inside every RK4 stage and the method keeps its fourth order.

numba compiles these on first use (cached on disk). Without numba the same functions run as
plain Python (slow but identical).
"""

from __future__ import annotations

import math

import numpy as np

from batwing_sim import _generated as gen

try:  # pragma: no cover - exercised by whichever environment runs the tests
    import numba
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    numba = None
    HAVE_NUMBA = False


def _jit(parallel: bool = False):
    def wrap(fn):
        if not HAVE_NUMBA:
            return fn
        return numba.njit(cache=True, parallel=parallel, error_model='numpy')(fn)
    return wrap


def _prange(n):  # pragma: no cover - replaced by numba.prange under numba
    return range(n)


prange = numba.prange if HAVE_NUMBA else _prange
reduced = _jit()(gen.reduced)
#: compiled versions of the generated kernels, usable as ``model.solve(..., kernels=fast)``
eom = _jit()(gen.eom)
outputs = _jit()(gen.outputs)


@_jit()
def rk4_step(P, u, ud, h, path, s):
    """One RK4 step of (u, ud) over h; path[k] = (q1, qd1, qdd1) at t, t + h/2, t + h."""
    k1u = ud
    k1v = reduced(u, ud, path[0, 0], path[0, 1], path[0, 2], s, P)[0]
    k2u = ud + 0.5 * h * k1v
    k2v = reduced(u + 0.5 * h * k1u, k2u, path[1, 0], path[1, 1], path[1, 2], s, P)[0]
    k3u = ud + 0.5 * h * k2v
    k3v = reduced(u + 0.5 * h * k2u, k3u, path[1, 0], path[1, 1], path[1, 2], s, P)[0]
    k4u = ud + h * k3v
    k4v = reduced(u + h * k3u, k4u, path[2, 0], path[2, 1], path[2, 2], s, P)[0]
    return (u + h * (k1u + 2.0 * k2u + 2.0 * k3u + k4u) / 6.0,
            ud + h * (k1v + 2.0 * k2v + 2.0 * k3v + k4v) / 6.0)


@_jit()
def _cos_path(A, w, qm, t, out, row):
    c = math.cos(w * t)
    sn = math.sin(w * t)
    out[row, 0] = -A * c + qm
    out[row, 1] = A * w * sn
    out[row, 2] = A * w * w * c


@_jit()
def _cos_substep(P, A, w, qm, u, ud, t, h, path):
    _cos_path(A, w, qm, t, path, 0)
    _cos_path(A, w, qm, t + 0.5 * h, path, 1)
    _cos_path(A, w, qm, t + h, path, 2)
    s = 1.0 if path[1, 1] > 0.0 else (-1.0 if path[1, 1] < 0.0 else 0.0)
    return rk4_step(P, u, ud, h, path, s)


@_jit()
def cosine_step(P, A, w, qm, u, ud, t, h, path):
    """One step t -> t + h on the cosine path, split at the zero of q1_dot if it has one."""
    if w > 0.0 and A != 0.0:
        k = math.floor(w * t / math.pi + 1e-12) + 1.0
        t_ev = k * math.pi / w
        if t_ev < t + h * (1.0 - 1e-9) and t_ev > t + h * 1e-9:
            u, ud = _cos_substep(P, A, w, qm, u, ud, t, t_ev - t, path)
            return _cos_substep(P, A, w, qm, u, ud, t_ev, t + h - t_ev, path)
    return _cos_substep(P, A, w, qm, u, ud, t, h, path)


@_jit()
def cosine_run(P, A, w, qm, u0, ud0, t0, dt, n_steps, every):
    """Integrate n_steps of dt on the cosine path; record (u, ud) every ``every`` steps."""
    n_rec = n_steps // every + 1
    us = np.empty(n_rec)
    uds = np.empty(n_rec)
    path = np.empty((3, 3))
    u, ud = u0, ud0
    us[0] = u
    uds[0] = ud
    r = 1
    for i in range(n_steps):
        t = t0 + i * dt
        u, ud = cosine_step(P, A, w, qm, u, ud, t, dt, path)
        if (i + 1) % every == 0:
            us[r] = u
            uds[r] = ud
            r += 1
    return us, uds


@_jit(parallel=True)
def cosine_batch(Pm, A, w, qm, u0, ud0, dt, n_steps, every):
    """Many wings at once (one row of Pm per wing), in parallel over wings."""
    n = Pm.shape[0]
    n_rec = n_steps // every + 1
    us = np.empty((n, n_rec))
    uds = np.empty((n, n_rec))
    for j in prange(n):
        path = np.empty((3, 3))
        u, ud = u0[j], ud0[j]
        us[j, 0] = u
        uds[j, 0] = ud
        r = 1
        P = Pm[j]
        for i in range(n_steps):
            t = i * dt
            u, ud = cosine_step(P, A[j], w[j], qm[j], u, ud, t, dt, path)
            if (i + 1) % every == 0:
                us[j, r] = u
                uds[j, r] = ud
                r += 1
    return us, uds


@_jit()
def solve_full(q, qd, qdd1, s, P):
    """Eq. 3 (7x7 KKT) at one instant, compiled: (qdd, lambda, Q_k, Q_aero, outputs).

    The same system as :func:`batwing_sim.model.solve` (a test checks they agree).
    """
    e = eom(q[0], q[1], q[2], q[3], qd[0], qd[1], qd[2], qd[3], s, P)
    r3 = P[31]
    r4 = P[32]
    cv = P[30]
    K = np.zeros((7, 7))
    b = np.zeros(7)
    k = 0
    for i in range(4):
        for j in range(i, 4):
            K[i, j] = e[k]
            K[j, i] = e[k]
            k += 1
    Qk = np.empty(4)
    Qa = np.empty(4)
    for i in range(4):
        b[i] = e[10 + i] + e[14 + i] + e[18 + i] - cv * qd[i]
        Qk[i] = e[14 + i]
        Qa[i] = e[18 + i]
    T = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, -r3, 1.0, 0.0], [0.0, 0.0, -r4, 1.0]])
    for i in range(3):
        for j in range(4):
            K[j, 4 + i] = T[i, j]
            K[4 + i, j] = T[i, j]
    b[4] = qdd1
    x = np.linalg.solve(K, b)
    o = outputs(q[0], q[1], q[2], q[3], qd[0], qd[1], qd[2], qd[3], s, P)
    out = np.empty(17)
    for i in range(17):
        out[i] = o[i]
    return x[:4].copy(), -x[4:].copy(), Qk, Qa, out


def warm_up() -> None:
    """Compile (or load from the cache) every fast function once."""
    from batwing_sim.params import load_params
    p = load_params()
    pv = p.vector()
    cosine_run(pv, p.amplitude_rad, p.omega_rad_s, p.q1_mean_rad, 0.0, 0.0, 0.0, 1e-3, 4, 1)
    cosine_batch(pv[None, :].copy(), np.array([p.amplitude_rad]), np.array([p.omega_rad_s]),
                 np.array([p.q1_mean_rad]), np.zeros(1), np.zeros(1), 1e-3, 4, 1)
    rk4_step(pv, 0.0, 0.0, 1e-3, np.zeros((3, 3)), 1.0)
    eom(0.0, 0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, pv)
    outputs(0.0, 0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, pv)
    solve_full(np.array([0.0, 0.1, 0.2, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 1.0, pv)
