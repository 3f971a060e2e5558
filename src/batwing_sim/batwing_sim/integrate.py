"""Integrators: fixed-step RK4 (the paper's method) and an adaptive scipy cross-check.

Two RK4 forms of the same equations:

* :func:`rk4_full` integrates the full state (q, qd) of eq. 3 with the KKT solve at every stage
  (pure numpy; :func:`batwing_sim.model.accelerations`) and applies **coordinate projection**
  after each step: q and qd are projected orthogonally onto c(q) = 0 and dc/dt = 0. The
  constraints are linear in q, so the projection is exact in one step and costs a 3x3 solve; it
  removes the O(h^5) drift of the rheonomic q1 row without Baumgarte's extra stiff dynamics or
  tuning (Baumgarte gains remain available in ``model.accelerations``). The other two rows are
  linear invariants that every Runge-Kutta method preserves to round-off anyway.
* :func:`rk4_reduced` integrates only the free coordinate u = q2 (numba, :mod:`batwing_sim.fast`)
  for any shoulder path, so the constraints hold by construction.

Both split a step at each zero of q1_dot (the sign switch of eq. 9's normal force) and at the
path's own breakpoints (ends of frequency ramps), so every RK4 stage sees a smooth right-hand
side. :func:`adaptive` runs scipy's DOP853 on the full state between the same breakpoints.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from batwing_sim import fast, model
from batwing_sim.params import WingParams

#: q1_path(t) -> (q1, q1_dot, q1_ddot)
PathFn = Callable[[float], Sequence[float]]
#: breakpoints(t0, t1) -> sorted times strictly inside (t0, t1) where the path is not smooth
BreakFn = Callable[[float, float], Sequence[float]]


@dataclass
class Trajectory:
    """States at the recorded times."""

    t: np.ndarray      # [s]
    q: np.ndarray      # (n, 4) [rad]
    qd: np.ndarray     # (n, 4) [rad/s]


def cosine_path_fn(p: WingParams) -> PathFn:
    """The paper's shoulder path as a function of time."""
    return lambda t: model.cosine_path(p, t)


def cosine_breaks(p: WingParams) -> BreakFn:
    """Zeros of q1_dot of the cosine path inside (t0, t1): omega t = k pi."""
    def breaks(t0: float, t1: float) -> list[float]:
        if p.omega_rad_s == 0.0 or p.amplitude_rad == 0.0:
            return []
        k0 = math.floor(p.omega_rad_s * t0 / math.pi + 1e-12) + 1
        out = []
        k = k0
        while True:
            tk = k * math.pi / p.omega_rad_s
            if tk >= t1 - 1e-12 * max(1.0, abs(t1)):
                break
            if tk > t0 + 1e-12 * max(1.0, abs(t0)):
                out.append(tk)
            k += 1
        return out
    return breaks


def qd1_zeros(path: PathFn, t0: float, t1: float, n_probe: int = 4) -> list[float]:
    """Zeros of q1_dot in (t0, t1) for a general path (sampled sign changes, then brentq)."""
    ts = np.linspace(t0, t1, n_probe + 1)
    vals = [path(t)[1] for t in ts]
    out = []
    for a, b, va, vb in zip(ts[:-1], ts[1:], vals[:-1], vals[1:]):
        if va == 0.0 or vb == 0.0 or (va > 0) == (vb > 0):
            continue
        out.append(brentq(lambda t: path(t)[1], a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps))
    return out


def _split_points(t0: float, t1: float, path: PathFn, breaks: BreakFn | None) -> list[float]:
    pts = list(breaks(t0, t1)) if breaks is not None else qd1_zeros(path, t0, t1)
    tol = 1e-9 * (t1 - t0)
    return [t for t in sorted(pts) if t0 + tol < t < t1 - tol]


def sign_at(path: PathFn, t: float) -> float:
    """sign(q1_dot) at t."""
    return float(np.sign(path(t)[1]))


def project(p: WingParams, q: np.ndarray, qd: np.ndarray,
            q1_path: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Orthogonal projection of (q, qd) onto c = 0, dc/dt = 0 (exact: c is linear in q)."""
    Tcn = model.constraint_jacobian(p)
    G = Tcn @ Tcn.T
    c = model.constraint(p, q, q1_path[0])
    q = q - Tcn.T @ np.linalg.solve(G, c)
    cd = Tcn @ qd - np.array([q1_path[1], 0.0, 0.0])
    qd = qd - Tcn.T @ np.linalg.solve(G, cd)
    return q, qd


def rk4_full(p: WingParams, q0: Sequence[float], qd0: Sequence[float], t0: float, t1: float,
             dt: float, path: PathFn, breaks: BreakFn | None = None, record_every: int = 1,
             projection: bool = True) -> Trajectory:
    """Full-state RK4 of eq. 3 with projection onto the constraints after every step."""
    pv = p.vector()
    n = int(round((t1 - t0) / dt))
    q, qd = np.asarray(q0, float).copy(), np.asarray(qd0, float).copy()

    def f(t: float, q: np.ndarray, qd: np.ndarray, s: float) -> np.ndarray:
        return model.accelerations(p, q, qd, path(t), s, pv=pv)[0]

    ts, qs, qds = [t0], [q.copy()], [qd.copy()]
    for i in range(n):
        ta, tb = t0 + i * dt, t0 + (i + 1) * dt
        edges = [ta] + _split_points(ta, tb, path, breaks) + [tb]
        for a, b in zip(edges[:-1], edges[1:]):
            h = b - a
            s = sign_at(path, 0.5 * (a + b))
            a1 = f(a, q, qd, s)
            q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
            a2 = f(a + 0.5 * h, q2, v2, s)
            q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
            a3 = f(a + 0.5 * h, q3, v3, s)
            q4, v4 = q + h * v3, qd + h * a3
            a4 = f(b, q4, v4, s)
            q = q + h * (qd + 2 * v2 + 2 * v3 + v4) / 6.0
            qd = qd + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6.0
            if projection:
                q, qd = project(p, q, qd, path(b))
        if (i + 1) % record_every == 0:
            ts.append(tb)
            qs.append(q.copy())
            qds.append(qd.copy())
    return Trajectory(np.array(ts), np.array(qs), np.array(qds))


def rk4_reduced(p: WingParams, u0: float, ud0: float, t0: float, t1: float, dt: float,
                path: PathFn, breaks: BreakFn | None = None,
                record_every: int = 1) -> Trajectory:
    """RK4 on the free coordinate u = q2 for any shoulder path (compiled step)."""
    pv = p.vector()
    n = int(round((t1 - t0) / dt))
    u, ud = float(u0), float(ud0)
    stage = np.empty((3, 3))
    ts, us, uds = [t0], [u], [ud]
    for i in range(n):
        ta, tb = t0 + i * dt, t0 + (i + 1) * dt
        edges = [ta] + _split_points(ta, tb, path, breaks) + [tb]
        for a, b in zip(edges[:-1], edges[1:]):
            h = b - a
            stage[0], stage[1], stage[2] = path(a), path(a + 0.5 * h), path(b)
            s = float(np.sign(stage[1, 1]))
            u, ud = fast.rk4_step(pv, u, ud, h, stage, s)
        if (i + 1) % record_every == 0:
            ts.append(tb)
            us.append(u)
            uds.append(ud)
    return reduced_to_full(p, np.array(ts), np.array(us), np.array(uds), path)


def rk4_cosine(p: WingParams, u0: float, ud0: float, t_end: float, dt: float,
               record_every: int = 1) -> Trajectory:
    """The fast path on the paper's cosine path from t = 0 (the whole loop compiled)."""
    n = int(round(t_end / dt))
    us, uds = fast.cosine_run(p.vector(), p.amplitude_rad, p.omega_rad_s, p.q1_mean_rad,
                              float(u0), float(ud0), 0.0, float(dt), n, int(record_every))
    t = np.arange(len(us)) * dt * record_every
    return reduced_to_full(p, t, us, uds, cosine_path_fn(p))


def reduced_to_full(p: WingParams, t: np.ndarray, u: np.ndarray, ud: np.ndarray,
                    path: PathFn) -> Trajectory:
    """Expand (u, ud) to the four joints."""
    n = model.free_direction(p)
    pth = np.array([path(ti) for ti in t]).reshape(len(t), 3)
    q = np.outer(u, n)
    q[:, 0] = pth[:, 0]
    q[:, 3] -= p.q4_offset_rad
    qd = np.outer(ud, n)
    qd[:, 0] = pth[:, 1]
    return Trajectory(t, q, qd)


def adaptive(p: WingParams, q0: Sequence[float], qd0: Sequence[float], t_eval: np.ndarray,
             path: PathFn, breaks: BreakFn | None = None, rtol: float = 1e-11,
             atol: float = 1e-13, method: str = 'DOP853') -> Trajectory:
    """scipy's adaptive integrator on the full state, restarted at each breakpoint."""
    pv = p.vector()
    t_eval = np.asarray(t_eval, float)
    t0, t1 = float(t_eval[0]), float(t_eval[-1])
    edges = [t0] + _split_points(t0, t1, path, breaks) + [t1]
    y = np.concatenate([np.asarray(q0, float), np.asarray(qd0, float)])
    out_t, out_y = [], []
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        s = sign_at(path, 0.5 * (a + b))

        def rhs(t: float, y: np.ndarray, s: float = s) -> np.ndarray:
            qdd = model.accelerations(p, y[:4], y[4:], path(t), s, pv=pv)[0]
            return np.concatenate([y[4:], qdd])

        last = k == len(edges) - 2
        mask = (t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))
        sol = solve_ivp(rhs, (a, b), y, method=method, rtol=rtol, atol=atol,
                        t_eval=t_eval[mask], dense_output=False)
        if not sol.success:
            raise RuntimeError(f'adaptive integrator failed on [{a}, {b}]: {sol.message}')
        out_t.append(sol.t)
        out_y.append(sol.y.T)
        y = sol.y[:, -1] if sol.t.size and sol.t[-1] == b else _final(rhs, a, b, y, method,
                                                                       rtol, atol)
    ys = np.vstack(out_y)
    return Trajectory(np.concatenate(out_t), ys[:, :4], ys[:, 4:])


def _final(rhs, a, b, y, method, rtol, atol) -> np.ndarray:
    sol = solve_ivp(rhs, (a, b), y, method=method, rtol=rtol, atol=atol)
    return sol.y[:, -1]


def _period_map(p: WingParams, dt: float):
    """The state (u, ud) after one flapping period from (u, ud) at t = 0 (the Poincare map)."""
    period = 2 * math.pi / p.omega_rad_s
    n = max(1, int(round(period / dt)))
    h = period / n
    pv = p.vector()

    def flow(x: np.ndarray) -> np.ndarray:
        us, uds = fast.cosine_run(pv, p.amplitude_rad, p.omega_rad_s, p.q1_mean_rad,
                                  float(x[0]), float(x[1]), 0.0, h, n, n)
        return np.array([us[-1], uds[-1]])
    return flow


def _map_jacobian(flow, x: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    J = np.empty((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        J[:, j] = (flow(x + e) - flow(x - e)) / (2 * eps)
    return J


def periodic_orbit(p: WingParams, u_guess: float = 0.0, ud_guess: float = 0.0, dt: float = 1e-4,
                   tol: float = 1e-12, max_iter: int = 30) -> tuple[float, float]:
    """(u, ud) at t = 0 of the periodic solution of the cosine-driven wing (Newton shooting)."""
    if p.omega_rad_s <= 0.0:
        raise ValueError(f'periodic_orbit needs omega_rad_s > 0, got {p.omega_rad_s}')
    flow = _period_map(p, dt)
    x = np.array([u_guess, ud_guess], float)
    for _ in range(max_iter):
        r = flow(x) - x
        if np.max(np.abs(r)) < tol:
            return float(x[0]), float(x[1])
        x = x - np.linalg.solve(_map_jacobian(flow, x) - np.eye(2), r)
    raise RuntimeError(f'periodic orbit not found (residual {np.max(np.abs(r)):.3g})')


def floquet_multipliers(p: WingParams, u0: float, ud0: float, dt: float = 1e-4) -> np.ndarray:
    """Eigenvalues of the period map's Jacobian at (u0, ud0), largest modulus first.

    On a periodic orbit: all moduli < 1, an attractor; one > 1, a saddle; on the unit circle
    (no dissipation), elliptic: perturbations neither grow nor decay.
    """
    if p.omega_rad_s <= 0.0:
        raise ValueError(f'floquet_multipliers needs omega_rad_s > 0, got {p.omega_rad_s}')
    mult = np.linalg.eigvals(_map_jacobian(_period_map(p, dt), np.array([u0, ud0], float)))
    return mult[np.argsort(-np.abs(mult))]


def default_dt_search(p: WingParams, candidates: Sequence[float] = (
        2e-2, 1e-2, 6.25e-3, 5e-3, 4e-3, 2.5e-3, 2e-3, 1.25e-3, 1e-3, 5e-4),
        t_end: float | None = None, tol_rad: float = 1e-6,
        u0: float = 0.0, ud0: float = 0.0) -> tuple[float, dict[float, float]]:
    """Largest candidate dt whose RK4 stays within tol of a fine reference over two cycles.

    The error is the largest |q_i(t) - q_i_ref(t)| over all joints and over every step of the
    candidate run (the reference step, min(candidates) / 16, divides every candidate).
    """
    period = 2 * math.pi / p.omega_rad_s
    t_end = 2 * period if t_end is None else t_end
    fine = min(candidates) / 16
    ref = rk4_cosine(p, u0, ud0, t_end, fine)
    errors = {}
    for dt in candidates:
        ratio = int(round(dt / fine))
        if abs(ratio * fine - dt) > 1e-12 * dt:
            raise ValueError(f'candidate dt {dt} is not a multiple of the reference step {fine}')
        tr = rk4_cosine(p, u0, ud0, t_end, dt)
        k = min(len(tr.t), len(ref.t[::ratio]))
        errors[dt] = float(np.max(np.abs(tr.q[:k] - ref.q[::ratio][:k])))
    ok = [dt for dt in candidates if errors[dt] <= tol_rad]
    return (max(ok) if ok else min(candidates)), errors
