"""batwing-sim-report: reproduce the paper's Fig. 2-4 for Table I and two cycles (0.8 s).

Writes joints.png (Fig. 2, the four joint angles), aero_force.png (Fig. 3, f_aero components),
tip_path.png (Fig. 4, the hand tip projected on the y-z plane) and report.json (joint ranges,
whether the tip path crosses itself, mean vertical aero force, peak shoulder torque, ...).
The run starts on the periodic orbit (steady flapping), found by Newton shooting.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Sequence

import numpy as np

from batwing_sim import _generated as gen
from batwing_sim import integrate, model
from batwing_sim.analysis import figure_eight_crossings
from batwing_sim.params import ParamsError, as_dict, load_params
from batwing_sim.twin import DEFAULT_DT_S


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
        'mean_aero_force_n': f_aero.mean(axis=0).tolist(),
        'mean_vertical_aero_force_n': float(f_aero[:, 2].mean()),
        'peak_aero_force_n': float(np.max(np.linalg.norm(f_aero, axis=1))),
        'peak_shoulder_torque_n_m': float(np.max(np.abs(lam[:, 0]))),
        'max_constraint_residual': float(max(s.residual for s in sols)),
    }
    _ = gen  # the generated kernels back model.solve
    return {'params': p, 't': tr.t, 'q': tr.q, 'qd': tr.qd, 'f_aero': f_aero, 'tip': tip,
            'span': span, 'lagrange': lam, 'figures': figures, 'period': period}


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
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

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
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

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
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-sim-report', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='batwing_sim_report', help='output directory')
    ap.add_argument('--params', default=None, help='wing parameter YAML (default: Table I)')
    ap.add_argument('--cycles', type=float, default=2.0, help='flapping cycles (default 2)')
    ap.add_argument('--dt', type=float, default=DEFAULT_DT_S, help='RK4 step [s]')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter file entry (YAML value), repeatable')
    args = ap.parse_args(argv)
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
