"""batwing-sim-report: reproduce the paper's Fig. 2-4 for Table I and two cycles (0.8 s).

Writes joints.png (Fig. 2, the four joint angles), aero_force.png (Fig. 3, f_aero components),
tip_path.png (Fig. 4, the hand tip projected on the y-z plane), long_exposure.png (Fig. 8: the
tip's path over ten seconds at a low and a high frequency, as the paper's long-exposure
photographs of an LED on the tip, downstroke red and upstroke blue) and report.json (joint
ranges, whether the tip path crosses itself, mean vertical aero force, peak shoulder torque,
...). The run starts on the periodic orbit (steady flapping), found by Newton shooting.

The mean aerodynamic force is the **time average** over the run (trapezoidal rule on every RK4
step, each interval evaluated on the side of the stroke it lies in: f_z jumps with sign(q1_dot)
at each reversal); the plain mean of the recorded samples, which counts each reversal sample on
one side only, is reported beside it as ``mean_vertical_aero_force_sampled_n``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Sequence

import numpy as np

from batwing_common.figures import save_figure
from batwing_sim import _generated as gen
from batwing_sim import outputs as ov
from batwing_sim import distributed, integrate, model
from batwing_sim.analysis import figure_eight_crossings
from batwing_sim.params import ParamsError, WingParams, as_dict, load_params
from batwing_sim.twin import DEFAULT_DT_S, static_equilibrium

#: Fig. 8's two speeds: one with almost no fold, one with a clear fold (sweep.png)
EXPOSURE_FREQS_HZ = (2.0, 5.0)


def time_average_force(p: WingParams, t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Time average of f_aero over [t[0], t[-1]] (trapezoid, one-sided at the reversals)."""
    pv = p.vector()
    s = np.sign(model.cosine_path(p, 0.5 * (t[:-1] + t[1:]))[1])

    def force(k: slice) -> np.ndarray:
        qq, vv = q[k].T, qd[k].T
        return np.array(gen.outputs(*qq, *vv, s, pv)[ov.AERO_FORCE])

    fa, fb = force(slice(0, -1)), force(slice(1, None))
    h = np.diff(t)
    return (0.5 * h * (fa + fb)).sum(axis=1) / (t[-1] - t[0])


def simulate(params_path: str | None = None, cycles: float = 2.0, dt_s: float = DEFAULT_DT_S,
             output_dt_s: float = 1e-3, overrides: dict | None = None,
             orbit_guess: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """Run Table I from the periodic orbit (Newton shooting from ``orbit_guess``, (q2, q2_dot)
    at t = 0); return arrays and figures."""
    p = load_params(params_path, overrides)
    period = 2 * math.pi / p.omega_rad_s
    try:
        u0, ud0 = integrate.periodic_orbit(p, *orbit_guess)
        periodic_start = True
    except RuntimeError:
        u0, ud0, periodic_start = 0.0, 0.0, False
    t_end = cycles * period
    # integrate at dt_s, record at output_dt_s (rounded to a multiple of dt_s)
    every = max(1, int(round(output_dt_s / dt_s)))
    tr = integrate.rk4_cosine(p, u0, ud0, t_end, dt_s, record_every=every)
    path = integrate.cosine_path_fn(p)
    sols = [model.solve(p, q, qd, path(t)) for t, q, qd in zip(tr.t, tr.q, tr.qd)]
    f_aero = np.array([s.aero_force for s in sols])
    tip = np.array([s.tip for s in sols])
    span = np.array([s.tip_wing[1] for s in sols])
    lam = np.array([s.lagrange for s in sols])
    one = tr.t <= period + 1e-12
    crossings = figure_eight_crossings(tr.q[one, 0], tr.qd[one, 0], tip[one, 1], tip[one, 2])
    figures = {
        'params': params_path or 'Table I (config/table1.yaml)',
        'cycles': cycles, 'dt_s': dt_s, 'start_on_periodic_orbit': periodic_start,
        'initial_q2_rad': u0, 'initial_q2_dot_rad_s': ud0,
        'joint_min_deg': np.degrees(tr.q.min(axis=0)).tolist(),
        'joint_max_deg': np.degrees(tr.q.max(axis=0)).tolist(),
        'joint_range_deg': np.degrees(np.ptp(tr.q, axis=0)).tolist(),
        'span_min_m': float(span.min()), 'span_max_m': float(span.max()),
        'tip_path_self_crossings': crossings,
        'tip_path_self_intersects': bool(crossings > 0),
        'tip_path_is_figure_eight': bool(crossings == 1),
        'mean_aero_force_n': time_average_force(p, tr.t, tr.q, tr.qd).tolist(),
        'mean_vertical_aero_force_n': float(time_average_force(p, tr.t, tr.q, tr.qd)[2]),
        'mean_vertical_aero_force_sampled_n': float(f_aero[:, 2].mean()),
        'mean_force_note': 'time average (trapezoid over every recorded step, one-sided at '
                           'the stroke reversals); _sampled_n: plain mean of the samples, '
                           f'one every {every * dt_s:g} s',
        'peak_aero_force_n': float(np.max(np.linalg.norm(f_aero, axis=1))),
        'peak_shoulder_torque_n_m': float(np.max(np.abs(lam[:, 0]))),
        'max_constraint_residual': float(max(s.residual for s in sols)),
    }
    _ = gen  # the generated kernels back model.solve
    return {'params': p, 't': tr.t, 'q': tr.q, 'qd': tr.qd, 'f_aero': f_aero, 'tip': tip,
            'span': span, 'lagrange': lam, 'figures': figures, 'period': period}


def long_exposure(p: WingParams, freqs_hz: Sequence[float] = EXPOSURE_FREQS_HZ,
                  exposure_s: float = 10.0, settle_s: float = 10.0,
                  steps: int = 200) -> list[dict[str, Any]]:
    """The hand tip over ``exposure_s`` at each frequency, after ``settle_s`` from rest.

    Like the paper's photographs of the running wing (Fig. 8): a wing started at rest at the
    bottom of the stroke flaps for ``settle_s``, then the tip is recorded for ``exposure_s``
    (``steps`` RK4 steps per cycle, the batch kernel). Returns per frequency the time, the tip
    (base frame), q1_dot and the fold (range of q2) during the exposure.
    """
    u0 = static_equilibrium(p, p.q1_mean_rad - p.amplitude_rad)
    wings = [distributed.wing(p, f, f'exposure|f={f:g}', u0, steps=steps,
                              settle_cycles=int(math.ceil(settle_s * f)),
                              record_cycles=max(1, int(round(exposure_s * f))), keep_path=True)
             for f in freqs_hz]
    res = dict(distributed.evaluate_batch(wings))
    pv = p.vector()
    out = []
    for f, w in zip(freqs_hz, wings):
        u = np.array(res[w.key]['u_rad'])
        ud = np.array(res[w.key]['ud_rad_s'])
        t = w.settle_cycles / f + np.arange(len(u)) / (f * steps)
        pf = p.with_(omega_rad_s=2 * math.pi * f)
        q1, qd1, _ = model.cosine_path(pf, t)
        q = [q1, u, p.ratio_3 * u, p.ratio_3 * p.ratio_4 * u - p.q4_offset_rad]
        v = [qd1, ud, p.ratio_3 * ud, p.ratio_3 * p.ratio_4 * ud]
        tip = np.array(gen.outputs(*q, *v, np.sign(qd1), pv)[ov.TIP]).T
        out.append({'frequency_hz': float(f), 't': t, 'tip': tip, 'q1_dot': qd1,
                    'fold_deg': float(np.degrees(np.ptp(u)))})
    return out


def write_long_exposure(exposures: list[dict[str, Any]], out_dir: str,
                        exposure_s: float) -> str:
    """Fig. 8's equivalent: each path drawn faintly cycle over cycle, as a long exposure."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, axs = plt.subplots(1, len(exposures), figsize=(3.6 * len(exposures), 5))
    axs = np.atleast_1d(axs)
    for ax, ex in zip(axs, exposures):
        yz = 1e3 * ex['tip'][:, 1:3]
        seg = np.stack([yz[:-1], yz[1:]], axis=1)
        down = ex['q1_dot'][:-1] + ex['q1_dot'][1:] < 0
        colours = np.where(down[:, None], [[0.85, 0.1, 0.1, 0.25]], [[0.1, 0.2, 0.9, 0.25]])
        ax.add_collection(LineCollection(seg, colors=colours, linewidths=0.8))
        for mask, colour, name in ((down, 'red', 'downstroke'), (~down, 'blue', 'upstroke')):
            i = np.flatnonzero(mask)
            if i.size > 2:   # an arrow where the stroke is fastest, in the direction of motion
                k = i[np.argmax(np.abs(ex['q1_dot'][i]))]
                d = (yz[k + 1] - yz[k]) / max(1e-12, float(np.hypot(*(yz[k + 1] - yz[k]))))
                ax.annotate('', xy=yz[k] + 25 * d, xytext=yz[k],
                            arrowprops=dict(arrowstyle='-|>', color=colour, lw=1.5))
            ax.plot([], [], color=colour, label=name)
        ax.plot(0, 0, 'k+', ms=8)
        ax.autoscale()
        ax.set_aspect('equal')
        ax.set_xlabel('y [mm]')
        ax.set_ylabel('z [mm]')
        ax.set_title(f"{ex['frequency_hz']:g} Hz: tip over {exposure_s:g} s, "
                     f"fold (range of q2) {ex['fold_deg']:.1f} deg", fontsize=9)
        ax.legend(fontsize=8, loc='lower left')
        ax.grid(alpha=0.2)
    fig.suptitle('Long exposure of the hand tip (cf. the paper\'s Fig. 8), y-z plane',
                 fontsize=10)
    fig.tight_layout()
    path = os.path.join(out_dir, 'long_exposure.png')
    save_figure(fig, path)
    return path


def write_figures(run: dict[str, Any], out_dir: str) -> list[str]:
    """The three PNGs of the paper's Fig. 2-4."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    t, q = run['t'], run['q']
    paths = []
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, name in enumerate(('q1 shoulder', 'q2 arm', 'q3 elbow', 'q4 wrist')):
        ax.plot(t, np.degrees(q[:, i]), label=name)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('joint angle [deg]')
    ax.set_title('Joint rotations, two flapping cycles (Table I)')
    ax.legend(loc='upper right', fontsize=8)
    ax.grid(alpha=0.3)
    paths.append(os.path.join(out_dir, 'joints.png'))
    fig.tight_layout()
    save_figure(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, name in enumerate(('x', 'y', 'z')):
        ax.plot(t, 1e3 * run['f_aero'][:, i], label=f'f_aero {name}')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('aerodynamic force [mN] (base frame)')
    ax.set_title('Aerodynamic force components, two cycles')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    paths.append(os.path.join(out_dir, 'aero_force.png'))
    fig.tight_layout()
    save_figure(fig, paths[-1])

    one = t <= run['period'] + 1e-12
    tip = run['tip']
    fig, axs = plt.subplots(1, 3, figsize=(13, 4.2))
    axs[0].plot(1e3 * tip[one, 1], 1e3 * tip[one, 2])
    axs[0].set_xlabel('y [mm]')
    axs[0].set_ylabel('z [mm]')
    axs[0].set_aspect('equal')
    axs[0].set_title('hand tip, y-z plane, one cycle')
    axs[0].grid(alpha=0.3)
    # the paper's Fig. 4 (middle) enlarges the crossing: the same path with the tip's distance
    # from the shoulder axis magnified about its mean
    rr = np.hypot(tip[one, 1], tip[one, 2])
    ang = np.arctan2(tip[one, 2], tip[one, 1])
    mag = rr.mean() + 10.0 * (rr - rr.mean())
    axs[1].plot(1e3 * mag * np.cos(ang), 1e3 * mag * np.sin(ang))
    axs[1].set_xlabel('y [mm]')
    axs[1].set_ylabel('z [mm]')
    axs[1].set_aspect('equal')
    axs[1].set_title('the same, radial deviation x10')
    axs[1].grid(alpha=0.3)
    down = run['qd'][one, 0] < 0
    r = 1e3 * np.hypot(tip[one, 1], tip[one, 2])
    q1 = np.degrees(q[one, 0])
    axs[2].plot(q1[down], r[down], '.', ms=2, label='downstroke')
    axs[2].plot(q1[~down], r[~down], '.', ms=2, label='upstroke')
    axs[2].set_xlabel('q1 [deg]')
    axs[2].set_ylabel('tip distance from the shoulder axis [mm]')
    axs[2].legend(fontsize=8)
    axs[2].grid(alpha=0.3)
    axs[2].set_title(f"self-crossings: {run['figures']['tip_path_self_crossings']}")
    paths.append(os.path.join(out_dir, 'tip_path.png'))
    fig.tight_layout()
    save_figure(fig, paths[-1])
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-sim-report', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='batwing_sim_report', help='output directory')
    ap.add_argument('--params', default=None, help='wing parameter YAML (default: Table I)')
    ap.add_argument('--cycles', type=float, default=2.0, help='flapping cycles (default 2)')
    ap.add_argument('--dt', type=float, default=DEFAULT_DT_S, help='RK4 step [s]')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter file entry (YAML value), repeatable')
    ap.add_argument('--exposure-freqs', default=','.join(f'{f:g}' for f in EXPOSURE_FREQS_HZ),
                    help='frequencies of the long exposure (Fig. 8) [Hz]; empty: none')
    ap.add_argument('--exposure-s', type=float, default=10.0,
                    help='length of the long exposure [s]')
    args = ap.parse_args(argv)
    try:
        exposure_freqs = [float(x) for x in args.exposure_freqs.split(',') if x.strip()]
    except ValueError:
        ap.error(f'--exposure-freqs {args.exposure_freqs!r}: expected comma-separated numbers')
    if any(not (math.isfinite(f) and f > 0) for f in exposure_freqs):
        ap.error(f'--exposure-freqs {args.exposure_freqs!r}: frequencies must be > 0')
    if not (args.exposure_s > 0 and math.isfinite(args.exposure_s)):
        ap.error(f'--exposure-s {args.exposure_s!r} must be > 0')
    import yaml
    overrides = {}
    for item in args.set:
        if '=' not in item:
            ap.error(f'--set {item!r}: expected KEY=VALUE')
        k, v = item.split('=', 1)
        overrides[k] = yaml.safe_load(v)
    if not (args.cycles > 0 and math.isfinite(args.cycles)):
        ap.error(f'--cycles {args.cycles!r} must be > 0')
    try:
        run = simulate(args.params, args.cycles, args.dt, overrides=overrides)
    except (ParamsError, ValueError) as exc:
        print(f'batwing-sim-report: {exc}', file=sys.stderr)
        return 2
    paths = write_figures(run, args.out)
    if exposure_freqs:
        ex = long_exposure(run['params'], exposure_freqs, args.exposure_s)
        paths.append(write_long_exposure(ex, args.out, args.exposure_s))
        run['figures']['long_exposure_fold_deg'] = {f'{e["frequency_hz"]:g}': e['fold_deg']
                                                    for e in ex}
    fig = dict(run['figures'])
    fig['parameters_si'] = as_dict(run['params'])
    with open(os.path.join(args.out, 'report.json'), 'w', encoding='utf-8') as fh:
        json.dump(fig, fh, indent=2)
    for p in paths + [os.path.join(args.out, 'report.json')]:
        print(p)
    print(json.dumps({k: v for k, v in run['figures'].items()
                      if k not in ('joint_min_deg', 'joint_max_deg')}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
