"""The default reading of Table I: bounded periodic motion, small fold, 8-shaped tip path."""

import numpy as np

from batwing_sim import integrate, twin
from batwing_sim.analysis import figure_eight_crossings
from batwing_sim.params import load_params


def test_bounded_and_periodic_over_20_cycles():
    p = load_params()
    u0, ud0 = integrate.periodic_orbit(p)
    period = 2 * np.pi / p.omega_rad_s
    dt = twin.DEFAULT_DT_S
    per = int(round(period / dt))
    tr = integrate.rk4_cosine(p, u0, ud0, 20 * period, dt)
    q = tr.q
    assert np.all(np.isfinite(q))
    # bounded: the fold stays small (degrees), far from the linkage folding over
    assert np.max(np.abs(np.degrees(q[:, 1]))) < 15.0
    # periodic: every cycle repeats the first one
    first = q[:per + 1]
    for k in range(1, 20):
        cyc = q[k * per:(k + 1) * per + 1]
        assert np.max(np.abs(cyc - first)) < 1e-5, k
    # the wing does fold: q2 moves within the cycle
    assert np.ptp(q[:per, 1]) > np.radians(0.05)


def test_gyroscopic_term_makes_the_near_extended_orbit_a_saddle():
    """With omega x I omega (the exact Lagrangian) the periodic orbit is unstable (MODEL.md)."""
    period = 2 * np.pi / load_params().omega_rad_s
    growth = {}
    for gyro in (True, False):
        p = load_params(overrides={'gyroscopic': gyro})
        u0, ud0 = integrate.periodic_orbit(p, 0.0595, -2.0, dt=1e-3)
        a = integrate.rk4_cosine(p, u0, ud0, 10 * period, 1e-3)
        b = integrate.rk4_cosine(p, u0 + 1e-8, ud0, 10 * period, 1e-3)
        growth[gyro] = np.max(np.abs(a.q[:, 1] - b.q[:, 1])) / 1e-8
    assert growth[True] > 1e2          # multiplier ~1.8 per cycle: a saddle
    assert growth[False] < 50.0        # the default: elliptic, perturbations stay bounded


def test_figure_eight_detector():
    th = np.linspace(0, 2 * np.pi, 801)
    q1 = 0.8 * np.sin(th)
    q1d = 0.8 * np.cos(th)
    r_loop = 0.18 + 0.01 * np.cos(th)              # different span on the two strokes: a loop
    r_eight = 0.18 + 0.01 * np.sin(2 * th)          # span difference changes sign: an 8
    for r, expected in ((r_loop, 0), (r_eight, 1)):
        y, z = r * np.cos(q1), r * np.sin(q1)
        assert figure_eight_crossings(q1, q1d, y, z) == expected
