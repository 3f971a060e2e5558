"""The compiled crank-driven wing (batwing_sim.fast.crank_advance, crank_solution) against the
interpreted one it replaced in CrankWing (kept here, unchanged, as the reference): the same
arithmetic in the same order, so the same numbers to the last bit (or within a few ulp, where
libm is reached through another path) over random crank motions, reversals and the end stops
included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from batwing_sim import fast, model
from batwing_sim.crank import CrankWing, EndStops
from batwing_sim.params import load_params
from batwing_sim.shoulder import shoulder_path

TWO_PI = 2.0 * math.pi


# --- the reference: CrankWing's interpreted advance and solution as they were ---------------
def _times_to_angle(d, omega0, alpha):
    if abs(alpha) < 1e-12:
        return [d / omega0] if omega0 != 0.0 else []
    disc = omega0 * omega0 + 2.0 * alpha * d
    if disc < 0.0:
        return []
    r = math.sqrt(disc)
    return [(-omega0 + r) / alpha, (-omega0 - r) / alpha]


def _reversal_times(theta0, omega0, alpha, h):
    out = []
    if alpha != 0.0:
        t_w = -omega0 / alpha
        if 0.0 < t_w < h:
            out.append(t_w)
    th1 = theta0 + omega0 * h + 0.5 * alpha * h * h
    lo, hi = min(theta0, th1), max(theta0, th1)
    if out:
        th_w = theta0 + omega0 * out[0] + 0.5 * alpha * out[0] ** 2
        lo, hi = min(lo, th_w), max(hi, th_w)
    k = math.floor(lo / math.pi) + 1
    while k * math.pi < hi:
        for t in _times_to_angle(k * math.pi - theta0, omega0, alpha):
            if 0.0 < t < h:
                out.append(t)
        k += 1
    return sorted(out)


class _Reference:
    def __init__(self, p, max_step_s, stops):
        self.p, self.pv, self.max_step_s = p, p.vector(), max_step_s
        self.stops = stops.array() if stops is not None else None
        self.A, self.qm = float(p.amplitude_rad), float(p.q1_mean_rad)
        self.st = np.empty((3, 3))
        self.u = self.ud = 0.0

    def _row(self, row, theta, omega, alpha):
        self.st[row] = shoulder_path(self.A, self.qm, theta, omega, alpha)

    def _rk4(self, theta0, omega0, alpha, h):
        hh = 0.5 * h
        self._row(0, theta0, omega0, alpha)
        self._row(1, theta0 + omega0 * hh + 0.5 * alpha * hh * hh, omega0 + alpha * hh, alpha)
        self._row(2, theta0 + omega0 * h + 0.5 * alpha * h * h, omega0 + alpha * h, alpha)
        v = self.st[1, 1]
        s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        if self.stops is None:
            self.u, self.ud = fast.rk4_step(self.pv, self.u, self.ud, h, self.st, s)
        else:
            self.u, self.ud = fast.rk4_step_stops(self.pv, self.u, self.ud, h, self.st, s,
                                                  self.stops)

    def advance(self, theta0, omega0, alpha, h):
        if not h > 0.0:
            return
        n = max(1, math.ceil(h / self.max_step_s - 1e-9))
        dh = h / n
        for i in range(n):
            t0 = i * dh
            th = theta0 + omega0 * t0 + 0.5 * alpha * t0 * t0
            w = omega0 + alpha * t0
            edges = [0.0] + [t for t in _reversal_times(th, w, alpha, dh)
                             if 1e-9 * dh < t < dh * (1.0 - 1e-9)] + [dh]
            for a, b in zip(edges[:-1], edges[1:]):
                self._rk4(th + w * a + 0.5 * alpha * a * a, w + alpha * a, alpha, b - a)

    def solution(self, theta, omega, alpha):
        path = shoulder_path(self.A, self.qm, theta, omega, alpha)
        q, qd = model.on_manifold(self.p, self.u, self.ud, path)
        s = 1.0 if path[1] > 0.0 else (-1.0 if path[1] < 0.0 else 0.0)
        qdd, lam, Qk, _, o = fast.solve_full(q, qd, path[2], s, self.pv)
        return q, qd, qdd, lam, Qk, o, path


def _motions(seed, n):
    """n random crank intervals: rates of either sign (reversals of the crank too), strong
    accelerations, intervals from 0.1 ms to 12 ms (several sub-steps), angles far from 0."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-50.0, 50.0)
    for _ in range(n):
        omega = rng.choice([-1.0, 1.0]) * rng.uniform(0.0, TWO_PI * 8.0)
        alpha = rng.normal(0.0, 400.0) if rng.random() < 0.7 else 0.0
        h = float(np.exp(rng.uniform(math.log(1e-4), math.log(1.2e-2))))
        yield theta, float(omega), float(alpha), h
        theta += omega * h + 0.5 * alpha * h * h


@pytest.mark.parametrize('stops', [None, EndStops()], ids=['free', 'end_stops'])
@pytest.mark.parametrize('seed', [3, 17])
def test_the_compiled_wing_equals_the_interpreted_one_over_random_crank_motions(seed, stops):
    p = load_params().with_(c_v_n_m_s=0.0012) if seed == 17 else load_params()
    wing, ref = CrankWing(p, 0.0025, stops), _Reference(p, 0.0025, stops)
    wing.rest(0.3)
    ref.u, ref.ud = wing.u, wing.ud
    worst = 0.0
    for k, (theta, omega, alpha, h) in enumerate(_motions(seed, 400)):
        wing.advance(theta, omega, alpha, h)
        ref.advance(theta, omega, alpha, h)
        worst = max(worst, abs(wing.u - ref.u), abs(wing.ud - ref.ud) * 1e-2)
        end = theta + omega * h + 0.5 * alpha * h * h
        got = wing.solution(end, omega + alpha * h, alpha)
        want = ref.solution(end, omega + alpha * h, alpha)
        for a, b in zip(got[:6], want[:6]):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=f'interval {k}')
        assert got[6] == pytest.approx(want[6], rel=1e-15, abs=1e-15)
    assert worst <= 1e-12
    assert math.isfinite(wing.u) and wing.u != ref.u * 0.0 + 0.3     # it moved


def test_reversal_times_are_those_of_the_interpreted_search_sorted():
    out = np.empty(fast.MAX_REVERSALS)
    rng = np.random.default_rng(5)
    found = several = 0
    for _ in range(3000):
        th, w = rng.uniform(-20.0, 20.0), rng.uniform(-60.0, 60.0)
        a = rng.normal(0.0, 3000.0) if rng.random() < 0.8 else 0.0
        h = rng.uniform(1e-4, 0.02)
        n = fast.reversal_times(th, w, a, h, out)
        want = _reversal_times(th, w, a, h)
        assert out[:n].tolist() == pytest.approx(want, rel=0, abs=0)
        found += n
        several += n >= 2
    assert found > 500 and several > 10      # the cases crossed reversals, several in a step
