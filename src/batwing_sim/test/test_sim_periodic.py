"""The default reading of Table I: bounded periodic motion, small fold, 8-shaped tip path.

And why it is the default (MODEL.md, "The default reading"): with the damping Table I prints
(c_v = 0.0) the model has no attractor, and with the gyroscopic term the orbit is a saddle.
"""

import numpy as np

from batwing_sim import integrate, report, twin
from batwing_sim.readings import cycle_change, cycles_from_rest
from batwing_sim.analysis import figure_eight_crossings, polyline_self_intersections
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
    assert np.ptp(q[:per, 1]) > np.radians(0.5)


def test_default_is_an_attractor_reached_from_rest():
    """A wing started at rest settles onto the periodic orbit: the paper's steady state."""
    p = load_params()
    tr, per = cycles_from_rest(p, 20)
    q = tr.q
    assert np.max(np.abs(np.degrees(q[:, 1]))) < 15.0
    assert cycle_change(q, per, 19) < 1e-3                     # settled to well under 0.1 deg
    assert cycle_change(q, per, 19) < 1e-2 * cycle_change(q, per, 1)   # still contracting
    u0, _ = integrate.periodic_orbit(p)
    assert abs(q[20 * per, 1] - u0) < 1e-4        # onto the periodic orbit


def test_printed_zero_damping_has_no_attractor():
    """Table I's c_v = 0.0 as printed: nothing settles; the wing from rest never repeats."""
    p = load_params(overrides={'c_v_n_m_s': 0.0})
    tr, per = cycles_from_rest(p, 20)
    assert cycle_change(tr.q, per, 19) > np.radians(1.0)


def test_default_tip_path_is_a_small_fold_eight():
    """Fig. 4: the tip path over one cycle crosses itself once inside the stroke (an 8)."""
    run = report.simulate()
    fig = run['figures']
    assert fig['start_on_periodic_orbit']
    assert fig['tip_path_self_crossings'] == 1
    assert fig['tip_path_is_figure_eight']
    assert fig['joint_range_deg'][1] < 15.0            # a small passive fold (q2)
    # an independent count: plain polyline self-intersection, away from the stroke ends
    one = run['t'] < run['period'] - 1e-12
    y, z = run['tip'][one, 1], run['tip'][one, 2]
    ang = np.arctan2(z, y)
    margin = 0.03 * np.ptp(ang)
    inner = [pt for pt in polyline_self_intersections(y, z)
             if ang.min() + margin < np.arctan2(pt[1], pt[0]) < ang.max() - margin]
    assert len(inner) == 1, inner
    # the paper: mean vertical aerodynamic force near zero (symmetric strokes)
    assert abs(fig['mean_vertical_aero_force_n']) < 0.05 * fig['peak_aero_force_n']


def test_gyroscopic_term_makes_the_near_extended_orbit_a_saddle():
    """With omega x I omega (the exact Lagrangian) and c_v = 0 the orbit is unstable."""
    period = 2 * np.pi / load_params().omega_rad_s
    growth = {}
    for gyro in (True, False):
        p = load_params(overrides={'gyroscopic': gyro, 'c_v_n_m_s': 0.0})
        u0, ud0 = integrate.periodic_orbit(p, 0.0595, -2.0, dt=1e-3)
        a = integrate.rk4_cosine(p, u0, ud0, 10 * period, 1e-3)
        b = integrate.rk4_cosine(p, u0 + 1e-8, ud0, 10 * period, 1e-3)
        growth[gyro] = np.max(np.abs(a.q[:, 1] - b.q[:, 1])) / 1e-8
    assert growth[True] > 1e2          # multiplier ~1.8 per cycle: a saddle
    assert growth[False] < 50.0        # elliptic: perturbations neither grow nor decay


def test_figure_eight_detectors():
    th = np.linspace(0, 2 * np.pi, 801)[:-1]
    q1 = 0.8 * np.sin(th)
    q1d = 0.8 * np.cos(th)
    r_loop = 0.18 + 0.01 * np.cos(th)              # different span on the two strokes: a loop
    r_eight = 0.18 + 0.01 * np.sin(2 * th)          # span difference changes sign: an 8
    for r, expected in ((r_loop, 0), (r_eight, 1)):
        y, z = r * np.cos(q1), r * np.sin(q1)
        assert figure_eight_crossings(q1, q1d, y, z) == expected
        assert len(polyline_self_intersections(y, z)) == expected
