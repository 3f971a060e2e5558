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
from batwing_sim import shoulder as _shoulder
from batwing_sim.outputs import AERO_FORCE_Z, F_NW, F_TW, SIZE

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


#: batwing_sim.shoulder.shoulder_path compiled: the one shoulder path, inside the kernels
shoulder_path = _jit()(_shoulder.shoulder_path)


# --- end stops (MODEL.md, "The model's valid domain"): a built wing's elbow and wrist stop
# before the linkage folds through itself; modelled as one-sided spring-dampers on q2,
# stops = (q2_low, q2_high, stiffness [N m/rad], damping [N m s/rad]). They only push (the
# torque is clipped at 0: no pull on the way back). k = 0 switches them off.


@_jit()
def stop_torque(u, ud, stops):
    """The end stops' torque on q2 [N m] at (u, ud)."""
    lo, hi, k, c = stops[0], stops[1], stops[2], stops[3]
    if k == 0.0:
        return 0.0
    if u > hi:
        t = -k * (u - hi) - c * ud
        return t if t < 0.0 else 0.0
    if u < lo:
        t = -k * (u - lo) - c * ud
        return t if t > 0.0 else 0.0
    return 0.0


@_jit()
def stops_udd(P, u, ud, q1, qd1, qdd1, s, stops):
    """udd of the free coordinate with the end stops' torque added."""
    a = reduced(u, ud, q1, qd1, qdd1, s, P)[0]
    tq = stop_torque(u, ud, stops)
    if tq != 0.0:
        r3, r4, off = P[31], P[32], P[33]
        e = eom(q1, u, r3 * u, r3 * r4 * u - off, qd1, ud, r3 * ud, r3 * r4 * ud, s, P)
        a += tq / free_mass(e, P)
    return a


@_jit()
def rk4_step_stops(P, u, ud, h, path, s, stops):
    """rk4_step with the end stops (identical arithmetic while they do not touch)."""
    k1u = ud
    k1v = stops_udd(P, u, ud, path[0, 0], path[0, 1], path[0, 2], s, stops)
    k2u = ud + 0.5 * h * k1v
    k2v = stops_udd(P, u + 0.5 * h * k1u, k2u, path[1, 0], path[1, 1], path[1, 2], s, stops)
    k3u = ud + 0.5 * h * k2v
    k3v = stops_udd(P, u + 0.5 * h * k2u, k3u, path[1, 0], path[1, 1], path[1, 2], s, stops)
    k4u = ud + h * k3v
    k4v = stops_udd(P, u + h * k3u, k4u, path[2, 0], path[2, 1], path[2, 2], s, stops)
    return (u + h * (k1u + 2.0 * k2u + 2.0 * k3u + k4u) / 6.0,
            ud + h * (k1v + 2.0 * k2v + 2.0 * k3v + k4v) / 6.0)


# --- the crank-driven wing (batwing_sim.crank.CrankWing), compiled --------------------------
#
# CrankWing.advance and .solution in one call each: the same arithmetic, in the same order, as
# the Python they replace (the test pins them to it), so that a measured twin sample, a shadow's
# step and the virtual rig's plant step are one compiled call instead of ~40 interpreted ones:
# a sample paced at 500 Hz runs with cold caches, where each interpreted call costs several
# times its hot price (bench/README.md, "fourth session").

#: reversals of q1_dot kept per sub-step (a 2.5 ms sub-step sweeps well under one turn)
MAX_REVERSALS = 64


@_jit()
def _times_to_angle(d, omega0, alpha, h, out, n):
    """Append to out[n:] the t in (0, h) with omega0 t + alpha t^2 / 2 = d; the new n."""
    if abs(alpha) < 1e-12:
        if omega0 != 0.0:
            t = d / omega0
            if 0.0 < t < h:
                out[n] = t
                n += 1
        return n
    disc = omega0 * omega0 + 2.0 * alpha * d
    if disc < 0.0:
        return n
    r = math.sqrt(disc)
    t = (-omega0 + r) / alpha
    if 0.0 < t < h:
        out[n] = t
        n += 1
    t = (-omega0 - r) / alpha
    if 0.0 < t < h:
        out[n] = t
        n += 1
    return n


@_jit()
def reversal_times(theta0, omega0, alpha, h, out):
    """The times in (0, h) where q1_dot = A sin(theta) omega changes sign (theta crossing
    k pi, omega crossing 0), sorted, in out[:n]; n (crank._reversal_times, compiled)."""
    n = 0
    if alpha != 0.0:
        t_w = -omega0 / alpha
        if 0.0 < t_w < h:
            out[0] = t_w
            n = 1
    th1 = theta0 + omega0 * h + 0.5 * alpha * h * h
    lo, hi = min(theta0, th1), max(theta0, th1)
    if n:
        th_w = theta0 + omega0 * out[0] + 0.5 * alpha * out[0] ** 2
        lo, hi = min(lo, th_w), max(hi, th_w)
    k = math.floor(lo / math.pi) + 1
    while k * math.pi < hi:
        if n + 2 > len(out):
            raise ValueError('more reversals of q1_dot in one sub-step than MAX_REVERSALS')
        n = _times_to_angle(k * math.pi - theta0, omega0, alpha, h, out, n)
        k += 1
    for i in range(1, n):          # insertion sort: a handful of values
        v = out[i]
        j = i - 1
        while j >= 0 and out[j] > v:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = v
    return n


@_jit()
def _crank_row(st, row, A, qm, theta, omega, alpha):
    q1, qd1, qdd1 = shoulder_path(A, qm, theta, omega, alpha)
    st[row, 0] = q1
    st[row, 1] = qd1
    st[row, 2] = qdd1


@_jit()
def crank_rk4(P, u, ud, theta0, omega0, alpha, h, A, qm, stops, use_stops, st):
    """One RK4 step of (u, ud) over h along theta0 + omega0 t + alpha t^2 / 2, the sign of
    q1_dot taken at the step's midpoint (CrankWing._rk4)."""
    hh = 0.5 * h
    _crank_row(st, 0, A, qm, theta0, omega0, alpha)
    _crank_row(st, 1, A, qm, theta0 + omega0 * hh + 0.5 * alpha * hh * hh, omega0 + alpha * hh,
               alpha)
    _crank_row(st, 2, A, qm, theta0 + omega0 * h + 0.5 * alpha * h * h, omega0 + alpha * h,
               alpha)
    v = st[1, 1]
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    if use_stops:
        return rk4_step_stops(P, u, ud, h, st, s, stops)
    return rk4_step(P, u, ud, h, st, s)


@_jit()
def crank_advance(P, u, ud, theta0, omega0, alpha, h, max_step, A, qm, stops, use_stops, st):
    """(u, ud) after h [s] along theta0 + omega0 t + alpha t^2 / 2: sub-steps no longer than
    max_step, each split at the reversals of q1 (CrankWing.advance)."""
    if not h > 0.0:
        return u, ud
    n = max(1, math.ceil(h / max_step - 1e-9))
    dh = h / n
    rev = np.empty(MAX_REVERSALS)
    for i in range(n):
        t0 = i * dh
        th = theta0 + omega0 * t0 + 0.5 * alpha * t0 * t0
        w = omega0 + alpha * t0
        m = reversal_times(th, w, alpha, dh, rev)
        a = 0.0
        for j in range(m + 1):
            if j < m:
                b = rev[j]
                if not (1e-9 * dh < b < dh * (1.0 - 1e-9)):
                    continue
            else:
                b = dh
            u, ud = crank_rk4(P, u, ud, th + w * a + 0.5 * alpha * a * a, w + alpha * a, alpha,
                              b - a, A, qm, stops, use_stops, st)
            a = b
    return u, ud


@_jit()
def crank_solution(P, u, ud, theta, omega, alpha, A, qm):
    """The full KKT solution at the state (u, ud), the crank at (theta, omega, alpha):
    (q, qd, qdd, lambda, Q_k, outputs, (q1, qd1, qdd1)) (CrankWing.solution: on_manifold,
    then solve_full)."""
    q1, qd1, qdd1 = shoulder_path(A, qm, theta, omega, alpha)
    r3, r4, off = P[31], P[32], P[33]
    n3 = r3 * r4
    q = np.empty(4)
    qd = np.empty(4)
    q[0] = q1 + 0.0 * u
    q[1] = 0.0 + 1.0 * u
    q[2] = 0.0 + r3 * u
    q[3] = -off + n3 * u
    qd[0] = qd1 + 0.0 * ud
    qd[1] = 0.0 + 1.0 * ud
    qd[2] = 0.0 + r3 * ud
    qd[3] = 0.0 + n3 * ud
    s = 1.0 if qd1 > 0.0 else (-1.0 if qd1 < 0.0 else 0.0)
    qdd, lam, Qk, _, o = solve_full(q, qd, qdd1, s, P)
    return q, qd, qdd, lam, Qk, o, (q1, qd1, qdd1)


@_jit()
def _cos_path(A, w, qm, t, out, row):
    _crank_row(out, row, A, qm, w * t, w, 0.0)      # the crank at a constant rate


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
    out = np.empty(SIZE)
    for i in range(SIZE):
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
    rk4_step_stops(pv, 0.0, 0.0, 1e-3, np.zeros((3, 3)), 1.0, np.zeros(4))
    eom(0.0, 0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, pv)
    outputs(0.0, 0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, pv)
    solve_full(np.array([0.0, 0.1, 0.2, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 1.0, pv)
    st = np.zeros((3, 3))
    for use_stops in (False, True):
        crank_advance(pv, 0.1, 0.0, 0.0, 10.0, 0.0, 1e-3, 2.5e-3, p.amplitude_rad,
                      p.q1_mean_rad, np.zeros(4), use_stops, st)
    crank_solution(pv, 0.1, 0.0, 0.0, 10.0, 0.0, p.amplitude_rad, p.q1_mean_rad)


# --- batch kernels for many wings (efficiency, design exploration, sweep) --------------------
#
# One wing per row of Pm. Besides the paper's wing, two variants the model can express:
# ``hold`` = 1 holds the free coordinate at its initial value (the wing held at a fixed shape,
# q2 fixed: no fold), and ``beta`` != 0 distributes the spanwise spring stiffness linearly along
# the root chord, k(x) = k_w (1 + beta (x - x_c) / (c_r / 2)) about the chord's centre x_c (same
# total stiffness; beta = +1: all toward the leading edge, -1: toward the trailing edge). With
# eq. 6's l_k = b/2 and x-independent d rt_k / dq, Q_k depends on the distribution only through
# the total stiffness and its centroid, so beta adds (MODEL.md, "Membrane variants")
#   n^T dQ_k = -(r_y - l0) r_x' k_w c_r (eta - 1) (beta c_r / 6) / r_y
# to the free coordinate's generalized force (r = r_tw, ' = d/du). beta = 0, hold = 0 runs
# exactly the arithmetic of rk4_step/cosine_step.


@_jit()
def tip_wing_and_slope(u, P):
    """(r_x, r_y, dr_x/du, dr_y/du) of the hand tip r_tw in the wing frame at q2 = u."""
    la, lf, lh = P[3], P[4], P[5]
    r3, r4, off = P[31], P[32], P[33]
    ga, gf, gh = 1.0, 1.0 + r3, 1.0 + r3 + r3 * r4
    ta, tf, th = u, gf * u, gh * u - off
    rx = -(la * math.sin(ta) + lf * math.sin(tf) + lh * math.sin(th))
    ry = la * math.cos(ta) + lf * math.cos(tf) + lh * math.cos(th)
    drx = -(ga * la * math.cos(ta) + gf * lf * math.cos(tf) + gh * lh * math.cos(th))
    dry = -(ga * la * math.sin(ta) + gf * lf * math.sin(tf) + gh * lh * math.sin(th))
    return rx, ry, drx, dry


@_jit()
def chord_distribution_force(u, beta, P):
    """n^T dQ_k of a stiffness distribution beta along the chord (see the comment above)."""
    kw, l0, cr, ct = P[17], P[18], P[19], P[20]
    _, ry, drx, _ = tip_wing_and_slope(u, P)
    return -(ry - l0) * drx * kw * (ct - cr) * beta * cr / (6.0 * ry)


@_jit()
def free_mass(e, P):
    """n^T M_bar n from eom's upper triangle (n = [0, 1, r3, r3 r4])."""
    r3 = P[31]
    r34 = P[31] * P[32]
    return (e[4] + r3 * r3 * e[7] + r34 * r34 * e[9]
            + 2.0 * (r3 * e[5] + r34 * e[6] + r3 * r34 * e[8]))


@_jit()
def variant_udd(P, u, ud, q1, qd1, qdd1, s, beta, hold):
    """Acceleration of the free coordinate for a wing variant (0 when held)."""
    if hold != 0.0:
        return 0.0
    a = reduced(u, ud, q1, qd1, qdd1, s, P)[0]
    if beta != 0.0:
        r3, r4, off = P[31], P[32], P[33]
        e = eom(q1, u, r3 * u, r3 * r4 * u - off, qd1, ud, r3 * ud, r3 * r4 * ud, s, P)
        a += chord_distribution_force(u, beta, P) / free_mass(e, P)
    return a


@_jit()
def variant_rk4_step(P, u, ud, h, path, s, beta, hold):
    """rk4_step for a wing variant (identical arithmetic when beta = 0 and hold = 0)."""
    if hold != 0.0:
        return u, ud
    k1u = ud
    k1v = variant_udd(P, u, ud, path[0, 0], path[0, 1], path[0, 2], s, beta, hold)
    k2u = ud + 0.5 * h * k1v
    k2v = variant_udd(P, u + 0.5 * h * k1u, k2u, path[1, 0], path[1, 1], path[1, 2], s, beta,
                      hold)
    k3u = ud + 0.5 * h * k2v
    k3v = variant_udd(P, u + 0.5 * h * k2u, k3u, path[1, 0], path[1, 1], path[1, 2], s, beta,
                      hold)
    k4u = ud + h * k3v
    k4v = variant_udd(P, u + h * k3u, k4u, path[2, 0], path[2, 1], path[2, 2], s, beta, hold)
    return (u + h * (k1u + 2.0 * k2u + 2.0 * k3u + k4u) / 6.0,
            ud + h * (k1v + 2.0 * k2v + 2.0 * k3v + k4v) / 6.0)


@_jit()
def _variant_substep(P, A, w, qm, u, ud, t, h, path, beta, hold):
    _cos_path(A, w, qm, t, path, 0)
    _cos_path(A, w, qm, t + 0.5 * h, path, 1)
    _cos_path(A, w, qm, t + h, path, 2)
    s = 1.0 if path[1, 1] > 0.0 else (-1.0 if path[1, 1] < 0.0 else 0.0)
    return variant_rk4_step(P, u, ud, h, path, s, beta, hold)


@_jit()
def variant_cosine_step(P, A, w, qm, u, ud, t, h, path, beta, hold):
    """cosine_step for a wing variant: split at the zero of q1_dot inside the step."""
    if w > 0.0 and A != 0.0:
        k = math.floor(w * t / math.pi + 1e-12) + 1.0
        t_ev = k * math.pi / w
        if t_ev < t + h * (1.0 - 1e-9) and t_ev > t + h * 1e-9:
            u, ud = _variant_substep(P, A, w, qm, u, ud, t, t_ev - t, path, beta, hold)
            return _variant_substep(P, A, w, qm, u, ud, t_ev, t + h - t_ev, path, beta, hold)
    return _variant_substep(P, A, w, qm, u, ud, t, h, path, beta, hold)


@_jit()
def orbit_batch(Pm, A, w, qm, u0, ud0, beta, hold, steps, n_settle, n_record):
    """Many wings on the cosine path, one after the other (a dask task is one batch).

    Wing j steps at h_j = (2 pi / w_j) / steps from t = 0 for n_settle cycles, then records
    (u, ud) at every step of n_record cycles: arrays (n, n_record * steps + 1). Serial over the
    wings (the parallelism is one process per core, :mod:`batwing_sim.distributed`).
    """
    n = Pm.shape[0]
    m = n_record * steps + 1
    us = np.empty((n, m))
    uds = np.empty((n, m))
    path = np.empty((3, 3))
    first = n_settle * steps
    for j in range(n):
        P = Pm[j]
        h = 2.0 * math.pi / w[j] / steps
        u, ud = u0[j], ud0[j]
        if first == 0:
            us[j, 0] = u
            uds[j, 0] = ud
        for i in range(first + m - 1):
            u, ud = variant_cosine_step(P, A[j], w[j], qm[j], u, ud, i * h, h, path, beta[j],
                                        hold[j])
            if i + 1 >= first:
                us[j, i + 1 - first] = u
                uds[j, i + 1 - first] = ud
    return us, uds


#: columns of :func:`cycle_metrics`
METRICS = ('upstroke_work_j', 'cycle_work_j', 'cycle_net_work_j', 'upstroke_drag_impulse_n_s',
           'upstroke_normal_impulse_n_s', 'mean_lift_n', 'mean_normal_force_n',
           'peak_shoulder_torque_n_m', 'q2_min_rad', 'q2_max_rad', 'span_min_m', 'span_max_m',
           'downstroke_lift_impulse_n_s')


@_jit()
def _sample(P, A, w, qm, t, u, ud, s, beta, hold, path):
    """(shoulder power, drag, normal force, vertical force, |lambda_1|) at one instant."""
    _cos_path(A, w, qm, t, path, 0)
    q1, qd1, qdd1 = path[0, 0], path[0, 1], path[0, 2]
    r3, r4, off = P[31], P[32], P[33]
    udd = variant_udd(P, u, ud, q1, qd1, qdd1, s, beta, hold)
    q2, q3, q4 = u, r3 * u, r3 * r4 * u - off
    v2, v3, v4 = ud, r3 * ud, r3 * r4 * ud
    e = eom(q1, q2, q3, q4, qd1, v2, v3, v4, s, P)
    # KKT row 1: (M_bar qdd)_1 - lambda_1 = d_EOM,1 (T_cn's first column is e_1)
    mq = e[0] * qdd1 + (e[1] + r3 * e[2] + r3 * r4 * e[3]) * udd
    lam1 = mq - (e[10] + e[14] + e[18] - P[30] * qd1)
    o = outputs(q1, q2, q3, q4, qd1, v2, v3, v4, s, P)
    return lam1 * qd1, -o[F_TW], o[F_NW], o[AERO_FORCE_Z], abs(lam1)


@_jit()
def cycle_metrics(Pm, A, w, qm, us, uds, beta, hold, steps, t_first):
    """Figures of the last recorded cycle of each wing (columns: :data:`METRICS`).

    us[:, -steps-1:] is one cycle sampled every h = period / steps, starting at cycle number
    t_first (an integer number of periods). Every interval is integrated by the trapezoidal rule
    with both ends evaluated on the side of the stroke the interval lies in (the normal force
    jumps with sign(q1_dot) at the reversals). Upstroke: q1_dot > 0. Works are the positive
    part of lambda_1 q1_dot (the power the gearbox delivers); cycle_net_work_j is its integral.
    downstroke_lift_impulse_n_s: the integral of f_aero,z over the downstroke.
    """
    n = Pm.shape[0]
    out = np.zeros((n, 13))
    path = np.empty((3, 3))
    m = us.shape[1]
    for j in range(n):
        P = Pm[j]
        period = 2.0 * math.pi / w[j]
        h = period / steps
        t0 = t_first * period
        up_w = cyc_w = net_w = up_d = up_n = fz = fn = peak = down_z = 0.0
        for i in range(steps):
            k = m - steps - 1 + i
            ta, tb = t0 + i * h, t0 + (i + 1) * h
            s = 1.0 if math.sin(w[j] * (0.5 * (ta + tb))) > 0.0 else -1.0
            pa, da, na, za, la = _sample(P, A[j], w[j], qm[j], ta, us[j, k], uds[j, k], s,
                                         beta[j], hold[j], path)
            pb, db, nb, zb, lb = _sample(P, A[j], w[j], qm[j], tb, us[j, k + 1], uds[j, k + 1],
                                         s, beta[j], hold[j], path)
            pos = 0.5 * h * (max(pa, 0.0) + max(pb, 0.0))
            cyc_w += pos
            net_w += 0.5 * h * (pa + pb)
            fz += 0.5 * h * (za + zb)
            fn += 0.5 * h * (na + nb)
            peak = max(peak, la, lb)
            if s > 0.0:
                up_w += pos
                up_d += 0.5 * h * (da + db)
                up_n += 0.5 * h * (na + nb)
            else:
                down_z += 0.5 * h * (za + zb)
        last = us[j, m - steps - 1:]
        r = np.empty(4)
        span_min = 1e300
        span_max = -1e300
        for i in range(last.shape[0]):
            _, ry, _, _ = tip_wing_and_slope(last[i], P)
            span_min = min(span_min, ry)
            span_max = max(span_max, ry)
        r[0] = last.min()
        r[1] = last.max()
        out[j, 0] = up_w
        out[j, 1] = cyc_w
        out[j, 2] = net_w
        out[j, 3] = up_d
        out[j, 4] = up_n
        out[j, 5] = fz / period
        out[j, 6] = fn / period
        out[j, 7] = peak
        out[j, 8] = r[0]
        out[j, 9] = r[1]
        out[j, 10] = span_min
        out[j, 11] = span_max
        out[j, 12] = down_z
    return out


def warm_up_batch() -> None:
    """Compile (or load from the cache) the batch kernels once."""
    from batwing_sim.params import load_params
    p = load_params()
    Pm = p.vector()[None, :].copy()
    one = np.ones(1)
    args = (Pm, one * p.amplitude_rad, one * p.omega_rad_s, one * p.q1_mean_rad)
    us, uds = orbit_batch(*args, one * 0.0, one * 0.0, one * 0.0, one * 0.0, 8, 0, 1)
    cycle_metrics(*args, us, uds, one * 0.0, one * 0.0, 8, 0)
