"""The wing's settled orbits at one flapping frequency: the one orbit finder of the project.

:func:`orbits` (issue #26):

1. **Starts**: a grid of fold states and velocities at crank phase 0 (the bottom of the
   stroke, t = 0), q2 over the model's valid domain (:func:`batwing_sim.monitor.fold_range_rad`,
   -17.06..21.27 deg at Table I, ``margin`` inside it) and q2_dot over +-``ud_max``, plus the
   start a rig from rest makes (q2 at its static equilibrium, q2_dot = 0: MODEL.md's start).
2. **Settled in a batch** on the SIMD kernel (:mod:`batwing_sim.lanes`), ``settle`` cycles of
   ``steps`` RK4 steps, then the Poincare points (u, u_dot) at crank phase 0 of ``record``
   more cycles. A start that leaves the valid domain (or stops being finite) at any step is
   counted as ``left_domain``, not as an orbit; one whose last two Poincare points differ by
   more than ``settle_tol`` (scaled: u and u_dot / omega, rad) is ``unsettled`` (a slow
   transient, a longer period, chaos), and so is a cluster whose Newton refinement does not
   reach ``newton_tol``.
3. **Clustered** by the last Poincare point (greedy, ``cluster_tol``).
4. **Confirmed** by Newton shooting on the period map (the same kernel and steps; Jacobian by
   central differences): the residual |F(x) - x| at round-off, and the **Floquet
   multipliers** (eigenvalues of that Jacobian). Clusters that refine to the same point merge.
5. Per orbit: the **basin share** (the fraction of the grid's starts that reached it), and its
   figures over one cycle (``fast.cycle_metrics``: fold range, upstroke and cycle work, mean
   lift, ...). ``rest`` names the orbit the start from rest reaches.

Small API for other users (sim_node, the fit): :func:`nearest_orbit` (which orbit a state
(u, u_dot) at crank phase 0 is nearest, in the scaled Poincare coordinates) and
:func:`settle_to` (integrate a state forward and say which orbit it reaches).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from batwing_sim import fast, lanes, monitor
from batwing_sim.params import WingParams

#: the largest RK4 step an orbit is computed at (twin.DEFAULT_DT_S, the node's)
MAX_DT_S = 2.5e-3
MIN_STEPS = 400


def steps_per_cycle(frequency_hz: float, min_steps: int = MIN_STEPS,
                    max_dt_s: float = MAX_DT_S) -> int:
    """RK4 steps per cycle: at least ``min_steps`` and no step above ``max_dt_s`` (even)."""
    n = max(int(min_steps), int(math.ceil(1.0 / (frequency_hz * max_dt_s))))
    return n + (n % 2)


class _Wings:
    """The kernel's inputs for n copies of one wing at one frequency."""

    def __init__(self, p: WingParams, frequency_hz: float, steps: int) -> None:
        self.p = p
        self.f = float(frequency_hz)
        self.w = 2.0 * math.pi * self.f
        self.steps = int(steps)
        self.pv = p.vector()
        self.lo, self.hi = monitor.fold_range_rad(p)

    def rows(self, n: int):
        one = np.ones(n)
        return (np.tile(self.pv, (n, 1)), one * self.p.amplitude_rad, one * self.w,
                one * self.p.q1_mean_rad)

    def poincare(self, u0, ud0, cycles: int, record: int = 0, threads: int = 1):
        """Poincare points after cycles - record .. cycles cycles: (us, uds, exit_step)."""
        u0 = np.asarray(u0, float)
        n = len(u0)
        Pm, A, w, qm = self.rows(n)
        first = (cycles - record) * self.steps
        us = np.empty((n, record + 1))
        uds = np.empty((n, record + 1))
        ex = np.full(n, -1, np.int64)
        u = u0.copy()
        ud = np.array(ud0, float)
        lanes._run(threads, lanes._lanes_in(Pm), A, w, qm, np.zeros(n), np.zeros(n),
                   np.full(n, 2.0 * math.pi / self.w / self.steps), u, ud, np.full(n, self.lo),
                   np.full(n, self.hi), cycles * self.steps, first, self.steps, us, uds, ex)
        return us, uds, ex

    def period_map(self, x: np.ndarray) -> np.ndarray:
        """F(x) for rows x = (u, ud): the state one period later."""
        us, uds, _ = self.poincare(x[:, 0], x[:, 1], 1, 0)
        return np.stack([us[:, 0], uds[:, 0]], axis=1)

    def metrics(self, u: float, ud: float) -> dict[str, float]:
        Pm, A, w, qm = self.rows(1)
        z = np.zeros(1)
        us, uds = lanes.orbit_batch(Pm, A, w, qm, np.array([u]), np.array([ud]), z, z,
                                    self.steps, 0, 1)
        m = fast.cycle_metrics(Pm, A, w, qm, us, uds, z, z, self.steps, 0)
        out = {name: float(m[0, k]) for k, name in enumerate(fast.METRICS)}
        out['fold_deg'] = math.degrees(out['q2_max_rad'] - out['q2_min_rad'])
        return out


def _scaled(u, ud, w):
    return np.stack([np.asarray(u, float), np.asarray(ud, float) / w], axis=-1)


def refine(wings: _Wings, u: float, ud: float, tol: float = 1e-12, max_iter: int = 12
           ) -> tuple[np.ndarray, float, np.ndarray, int]:
    """Newton shooting from (u, ud): (x, residual, Floquet multipliers, iterations)."""
    x = np.array([u, ud], float)
    scale = np.array([1.0, wings.w])
    best = (x.copy(), math.inf)
    it = 0
    J = np.eye(2)
    for _ in range(max_iter):
        it += 1
        eps = 1e-6 * scale
        pts = np.array([x, x + [eps[0], 0], x - [eps[0], 0], x + [0, eps[1]], x - [0, eps[1]]])
        F = wings.period_map(pts)
        r = F[0] - x
        res = float(np.max(np.abs(r / scale)))
        J = np.column_stack([(F[1] - F[2]) / (2 * eps[0]), (F[3] - F[4]) / (2 * eps[1])])
        if not np.all(np.isfinite(F)):
            break
        if res < best[1]:
            best = (x.copy(), res)
        if res < tol:
            break
        try:
            x = x - np.linalg.solve(J - np.eye(2), r)
        except np.linalg.LinAlgError:
            break
    x, res = best
    mult = np.linalg.eigvals(J)
    return x, res, mult[np.argsort(-np.abs(mult))], it


def start_grid(p: WingParams, n_u: int, n_ud: int, ud_max: float, margin_rad: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """The grid of starts (u, ud) at crank phase 0, u inside the valid domain."""
    lo, hi = monitor.fold_range_rad(p)
    uu = np.linspace(lo + margin_rad, hi - margin_rad, n_u)
    vv = np.linspace(-ud_max, ud_max, n_ud) if n_ud > 1 else np.zeros(1)
    U, V = np.meshgrid(uu, vv, indexing='ij')
    return U.ravel(), V.ravel()


def orbits(p: WingParams, frequency_hz: float, n_u: int = 16, n_ud: int = 16,
           ud_max: float = 10.0, margin_deg: float = 1.0, settle: int = 60, record: int = 2,
           steps: int | None = None, settle_tol: float = 1e-4, cluster_tol: float = 1e-3,
           newton_tol: float = 1e-9,
           threads: int = 1, keep_labels: bool = False) -> dict[str, Any]:
    """The settled orbits at ``frequency_hz`` (see the module docstring).

    Returns {frequency_hz, steps, starts, left_domain_share, unsettled_share, orbits: [{u0_rad,
    ud0_rad_s, residual, multipliers, stable, basin_share, starts, from_rest, ...figures}],
    rest: index of the orbit the start from rest reaches (None: it reaches none), labels (per
    grid start: orbit index, -1 left the domain, -2 unsettled; with keep_labels)}.
    Orbits are sorted by basin share, largest first.
    """
    from batwing_sim.twin import static_equilibrium
    if not (frequency_hz > 0 and math.isfinite(frequency_hz)):
        raise ValueError(f'frequency_hz must be finite and > 0, got {frequency_hz!r}')
    steps = steps or steps_per_cycle(frequency_hz)
    wings = _Wings(p, frequency_hz, steps)
    U, V = start_grid(p, n_u, n_ud, ud_max, math.radians(margin_deg))
    u_rest = static_equilibrium(p, p.q1_mean_rad - p.amplitude_rad)
    U = np.append(U, u_rest)
    V = np.append(V, 0.0)
    us, uds, ex = wings.poincare(U, V, settle + record, record, threads)
    pts = _scaled(us[:, -1], uds[:, -1], wings.w)
    prev = _scaled(us[:, -2], uds[:, -2], wings.w)
    left = ex >= 0
    settled = ~left & np.all(np.isfinite(pts), axis=1) & (
        np.max(np.abs(pts - prev), axis=1) < settle_tol)
    labels = np.where(left, -1, -2)
    centres: list[np.ndarray] = []
    members: list[list[int]] = []
    for i in np.flatnonzero(settled):
        for c, cen in enumerate(centres):
            if np.max(np.abs(pts[i] - cen)) < cluster_tol:
                members[c].append(i)
                break
        else:
            centres.append(pts[i].copy())
            members.append([i])
    found: list[dict[str, Any]] = []
    for mem in members:
        i = mem[0]
        x, res, mult, it = refine(wings, us[i, -1], uds[i, -1])
        if not res < newton_tol:    # no periodic orbit there: a slow transient, not an orbit
            continue
        xs = _scaled(x[0], x[1], wings.w)
        for o in found:
            if np.max(np.abs(o['_x'] - xs)) < 1e-7:
                o['_members'] += mem
                break
        else:
            found.append({'_x': xs, '_members': list(mem), 'u0_rad': float(x[0]),
                          'ud0_rad_s': float(x[1]), 'residual': res, 'newton_iterations': it,
                          'multipliers': [[float(m.real), float(m.imag)] for m in mult],
                          'multiplier_moduli': [float(abs(m)) for m in mult],
                          'stable': bool(np.max(np.abs(mult)) < 1.0)})
    n_grid = len(U) - 1
    for o in found:
        mem = np.array(o.pop('_members'))
        o.pop('_x')
        grid = mem[mem < n_grid]
        o['starts'] = int(len(grid))
        o['basin_share'] = len(grid) / n_grid
        o['from_rest'] = bool(n_grid in mem)
        o.update(wings.metrics(o['u0_rad'], o['ud0_rad_s']))
        o['_mem'] = mem
    found.sort(key=lambda o: -o['basin_share'])
    rest = None
    for k, o in enumerate(found):
        labels[o.pop('_mem')] = k
        if o['from_rest']:
            rest = k
    out = {'frequency_hz': float(frequency_hz), 'steps_per_cycle': steps, 'settle_cycles': settle,
           'starts': n_grid, 'grid': {'n_u': n_u, 'n_ud': n_ud, 'ud_max_rad_s': ud_max,
                                      'margin_deg': margin_deg},
           'fold_range_rad': [wings.lo, wings.hi],
           'left_domain_share': float(np.mean(labels[:n_grid] == -1)),
           'unsettled_share': float(np.mean(labels[:n_grid] == -2)),
           'orbits': found, 'rest': rest,
           'rest_start': {'u_rad': float(u_rest), 'ud_rad_s': 0.0,
                          'left_domain': bool(labels[n_grid] == -1)}}
    if keep_labels:
        out['labels'] = [int(v) for v in labels[:n_grid]]
    return out


def nearest_orbit(found: dict[str, Any], u: float, ud: float) -> int | None:
    """Index (into found['orbits']) of the orbit whose Poincare point at crank phase 0 is
    nearest (u, ud) in the scaled coordinates (u, ud / omega); None if there is none."""
    if not found['orbits']:
        return None
    w = 2.0 * math.pi * found['frequency_hz']
    d = [math.hypot(u - o['u0_rad'], (ud - o['ud0_rad_s']) / w) for o in found['orbits']]
    return int(np.argmin(d))


def settle_to(p: WingParams, found: dict[str, Any], u: float, ud: float, cycles: int = 60,
              tol: float = 1e-4) -> int | None:
    """The orbit a state (u, ud) at crank phase 0 reaches after ``cycles`` (its index in
    found['orbits']); None if it leaves the domain or ends farther than tol from every one."""
    wings = _Wings(p, found['frequency_hz'], found['steps_per_cycle'])
    us, uds, ex = wings.poincare([u], [ud], cycles, 0)
    if ex[0] >= 0:
        return None
    return on_orbit(found, float(us[0, 0]), float(uds[0, 0]), tol)


def on_orbit(found: dict[str, Any], u: float, ud: float, tol: float) -> int | None:
    """The orbit (index into found['orbits']) whose phase-0 state is within ``tol`` of (u, ud)
    (scaled distance, as :func:`nearest_orbit`), or None."""
    k = nearest_orbit(found, u, ud)
    if k is None or not (math.isfinite(u) and math.isfinite(ud)):
        return None
    o = found['orbits'][k]
    w = 2.0 * math.pi * found['frequency_hz']
    d = math.hypot(u - o['u0_rad'], (ud - o['ud0_rad_s']) / w)
    return k if d < tol else None


#: the main job's ramp from rest to a frequency (batwing_bringup config/main_job.yaml ramp_s)
MAIN_JOB_RAMP_S = 1.0


def phase_zero_after_ramp(ramp_s: float, f_hz: float, t_s: float) -> float:
    """The first time >= t_s (past the ramp) at crank phase 0, the Poincare section, of a
    schedule ramped linearly from 0 to f_hz over ramp_s from t = 0: there the phase is
    2 pi f (t - ramp_s / 2)."""
    return ramp_s / 2 + math.ceil((t_s - ramp_s / 2) * f_hz) / f_hz


def reached_by_ramp(p: WingParams, found: dict[str, Any], ramp_s: float = MAIN_JOB_RAMP_S,
                    seconds: float = 12.0, tol: float = 1e-3) -> int | None:
    """The orbit (index into found['orbits']) that the command-schedule twin
    (:class:`batwing_sim.twin.Twin`, the flap schedule sim_node and the firmware run, beta = 0)
    reaches from rest with a linear ramp of ``ramp_s`` to found's frequency, after ``seconds``;
    None if it settles on none of them (nearer than ``tol``, scaled). The finder's
    ``from_rest`` is the step start, which a rig does not make (MODEL.md, "Which orbit a start
    reaches")."""
    from batwing_sim.twin import Twin
    f = found['frequency_hz']
    tw = Twin(p, t0_s=0.0)
    tw.command(True, f, ramp_s, 0.0)
    s = tw.advance_to(phase_zero_after_ramp(ramp_s, f, seconds))
    return on_orbit(found, float(s.q[1]), float(s.qd[1]), tol)


def summary(found: dict[str, Any]) -> list[dict[str, Any]]:
    """Per orbit, the few figures a table shows."""
    return [{'basin_share': o['basin_share'], 'from_rest': o['from_rest'],
             'fold_deg': o['fold_deg'], 'upstroke_work_j': o['upstroke_work_j'],
             'cycle_work_j': o['cycle_work_j'], 'mean_lift_n': o['mean_lift_n'],
             'stable': o['stable'], 'residual': o['residual'],
             'max_multiplier_modulus': o['multiplier_moduli'][0]} for o in found['orbits']]


def describe(found: dict[str, Any], frequencies: Sequence[float] | None = None) -> str:
    """One line per orbit."""
    lines = [f"{found['frequency_hz']:g} Hz: {len(found['orbits'])} orbit(s); "
             f"left the domain {100 * found['left_domain_share']:.1f} %, "
             f"unsettled {100 * found['unsettled_share']:.1f} %"]
    for k, o in enumerate(found['orbits']):
        lines.append(f"  orbit {k}: basin {100 * o['basin_share']:.1f} %"
                     f"{' (from rest)' if o['from_rest'] else ''}, fold {o['fold_deg']:.2f} deg, "
                     f"upstroke work {1e3 * o['upstroke_work_j']:.2f} mJ, "
                     f"|mult| {o['multiplier_moduli'][0]:.3f}, residual {o['residual']:.1e}")
    return '\n'.join(lines)
