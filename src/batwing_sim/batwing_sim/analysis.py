"""Figures of merit of a simulated run (ROS-free): fold ranges, the 8-shaped tip path."""

from __future__ import annotations

import numpy as np


def figure_eight_crossings(q1: np.ndarray, q1_dot: np.ndarray, tip_y: np.ndarray,
                           tip_z: np.ndarray, n_grid: int = 200) -> int:
    """Crossings of the downstroke and upstroke branches of the tip path in the y-z plane.

    Over one cycle the tip's distance from the shoulder axis r = sqrt(y^2 + z^2) is compared at
    equal shoulder angles on the two strokes; each sign change of r_down - r_up inside the stroke
    is a crossing of the path with itself. One crossing: an 8; none: a simple loop.
    """
    r = np.hypot(tip_y, tip_z)
    down = q1_dot < 0
    up = q1_dot > 0
    if down.sum() < 4 or up.sum() < 4:
        return 0
    lo = max(q1[down].min(), q1[up].min())
    hi = min(q1[down].max(), q1[up].max())
    span = hi - lo
    grid = np.linspace(lo + 0.02 * span, hi - 0.02 * span, n_grid)

    def branch(mask):
        o = np.argsort(q1[mask])
        return np.interp(grid, q1[mask][o], r[mask][o])

    d = branch(down) - branch(up)
    tol = 1e-9 * max(1e-12, float(np.max(np.abs(r))))
    sgn = np.sign(np.where(np.abs(d) < tol, 0.0, d))
    sgn = sgn[sgn != 0]
    return int(np.count_nonzero(np.diff(sgn) != 0))


def fold_figures(q: np.ndarray, span_m: np.ndarray) -> dict[str, float]:
    """Range of the joint angles and of the span (folding amplitude)."""
    return {'q2_range_rad': float(np.ptp(q[:, 1])), 'span_range_m': float(np.ptp(span_m)),
            'span_min_m': float(np.min(span_m)), 'span_max_m': float(np.max(span_m))}


def polyline_self_intersections(y: np.ndarray, z: np.ndarray) -> list[tuple[float, float]]:
    """Points where the closed polyline (y, z) crosses itself (non-adjacent segments).

    Plain segment-segment intersection: independent of ``figure_eight_crossings``, which
    compares the two strokes' spans at equal shoulder angles.
    """
    p = np.column_stack([y, z])
    a, b = p, np.roll(p, -1, axis=0)
    n = len(p)
    d = b - a
    hits = []
    for i in range(n):
        j = np.arange(i + 2, n)
        if i == 0:
            j = j[j != n - 1]  # the closing segment touches segment 0
        if not len(j):
            continue
        r, s = d[i], d[j]
        denom = r[0] * s[:, 1] - r[1] * s[:, 0]
        qp = a[j] - a[i]
        with np.errstate(divide='ignore', invalid='ignore'):
            t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / denom
            u = (qp[:, 0] * r[1] - qp[:, 1] * r[0]) / denom
        ok = (np.abs(denom) > 0) & (t > 0) & (t < 1) & (u > 0) & (u < 1)
        for k in np.flatnonzero(ok):
            hits.append(tuple(a[i] + t[k] * r))
    return hits
