"""batwing-sim-sweep: folding amplitude against flapping frequency (default 0.5 to 6 Hz).

Every frequency is one wing of a batch through the numba batch kernel
(:func:`fast.orbit_batch`), the batches evaluated on dask (:mod:`batwing_sim.distributed`: a
LocalCluster of one worker process per core by default, ``--scheduler`` for a running cluster,
``--workers 0`` in this process), results streamed to a file a re-run resumes. Each wing starts
at rest at the bottom of the stroke (q2 at its static equilibrium) and runs for ``--cycles``
cycles with the same number of RK4 steps per cycle for every frequency (never coarser than
``--dt`` at the highest); the folding amplitude is measured over the last ``--measure`` cycles:
the range of q2 and of the span b/2. ``--damping`` sets the joint damping (default: the
node's). Every settled orbit at each frequency, with its basin share, comes from the orbit
finder (:func:`batwing_sim.orbits.orbits`; ``--no-per-orbit`` leaves it out): the start from
rest reaches one of them, and at 3.5 and 6 Hz the model has two. Writes sweep.csv and
sweep.png; progress on stderr while it runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from typing import Sequence

import numpy as np

from batwing_common.figures import save_figure
from batwing_sim import _generated as gen
from batwing_sim import outputs as ov
from batwing_sim import distributed, orbits
from batwing_sim.params import ParamsError, WingParams, load_params
from batwing_sim.twin import DEFAULT_DT_S, static_equilibrium


def sweep_wings(p: WingParams, freqs_hz: Sequence[float], cycles: int = 30, measure: int = 5,
                dt_s: float = DEFAULT_DT_S) -> list[distributed.Wing]:
    """One wing per frequency (see the module docstring)."""
    omega = 2 * math.pi * np.asarray(freqs_hz, float)
    steps = int(math.ceil((2 * math.pi / omega.max()) / dt_s))
    u0 = static_equilibrium(p, p.q1_mean_rad - p.amplitude_rad)
    return [distributed.wing(p, float(f), f'sweep|f={float(f):.6g}', u0, steps=steps,
                             settle_cycles=cycles - measure, record_cycles=measure,
                             keep_path=True) for f in freqs_hz]


#: the start grid of the orbit finder per frequency (n_u x n_ud starts)
ORBIT_GRID = (8, 6)


def sweep(p: WingParams, freqs_hz: np.ndarray, cycles: int = 30, measure: int = 5,
          dt_s: float = DEFAULT_DT_S, evaluator: distributed.Evaluator | None = None,
          per_orbit: bool = True) -> list[dict[str, float]]:
    """Folding figures per frequency (see the module docstring); in this process by default.

    per_orbit: also every settled orbit at each frequency (batwing_sim.orbits, a grid of
    :data:`ORBIT_GRID` starts): ``n_orbits``, ``orbits`` (per orbit: the q2 range, the basin
    share, "rest" for the one the start from rest reaches), ``left_domain_share``.
    """
    wings = sweep_wings(p, freqs_hz, cycles, measure, dt_s)
    if evaluator is None:
        results = dict(distributed.evaluate_batch(wings))
    else:
        results = evaluator.run(wings, desc='sweep')
    pv = p.vector()
    rows = []
    for f, w in zip(freqs_hz, wings):
        uu = np.array(results[w.key]['u_rad'][1:])
        q2, q3, q4 = uu, p.ratio_3 * uu, p.ratio_3 * p.ratio_4 * uu - p.q4_offset_rad
        z = np.zeros_like(uu)
        span = np.asarray(gen.outputs(z, q2, q3, q4, z, z, z, z, 0.0, pv)[ov.TIP_WING_Y]) * \
            np.ones_like(uu)
        rows.append({
            'frequency_hz': float(f),
            'q2_min_deg': float(np.degrees(uu.min())), 'q2_max_deg': float(np.degrees(uu.max())),
            'q2_range_deg': float(np.degrees(np.ptp(uu))),
            'span_min_m': float(span.min()), 'span_max_m': float(span.max()),
            'span_range_m': float(np.ptp(span)), 'finite': bool(np.all(np.isfinite(uu))),
        })
        if per_orbit:
            found = orbits.orbits(p, float(f), n_u=ORBIT_GRID[0], n_ud=ORBIT_GRID[1])
            rows[-1].update({
                'n_orbits': len(found['orbits']),
                'orbits': '; '.join(f"{o['fold_deg']:.2f} deg {100 * o['basin_share']:.0f} %"
                                    + (' rest' if o['from_rest'] else '')
                                    for o in found['orbits']),
                'left_domain_share': found['left_domain_share'],
            })
    return rows


def write(rows: list[dict[str, float]], out_dir: str, title: str) -> tuple[str, str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    csv_path = os.path.join(out_dir, 'sweep.csv')
    with open(csv_path, 'w', newline='', encoding='utf-8') as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    f = [r['frequency_hz'] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(f, [r['q2_range_deg'] for r in rows], 'o-', label='range of q2 [deg], from rest')
    if 'orbits' in rows[0]:
        first = True
        for r in rows:
            for item in filter(None, r['orbits'].split('; ')):
                fold, share = float(item.split()[0]), float(item.split()[2])
                ax.scatter(r['frequency_hz'], fold, s=8 + 0.8 * share, facecolors='none',
                           edgecolors='k', lw=0.7,
                           label='every settled orbit (size: basin share)' if first else None)
                first = False
    ax.set_xlabel('flapping frequency [Hz]')
    ax.set_ylabel('range of q2 [deg]')
    ax2 = ax.twinx()
    ax2.plot(f, [1e3 * r['span_range_m'] for r in rows], 's--', color='C1',
             label='range of the span b/2 [mm]')
    ax2.set_ylabel('range of the span b/2 [mm]')
    ax.set_title(title, fontsize=9)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc='upper left')
    ax.grid(alpha=0.3)
    png = os.path.join(out_dir, 'sweep.png')
    fig.tight_layout()
    save_figure(fig, png)
    return csv_path, png


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-sim-sweep', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='batwing_sim_sweep', help='output directory')
    ap.add_argument('--params', default=None, help='wing parameter YAML (default: Table I)')
    ap.add_argument('--fmin', type=float, default=0.5, help='lowest frequency [Hz]')
    ap.add_argument('--fmax', type=float, default=6.0, help='highest frequency [Hz]')
    ap.add_argument('--n', type=int, default=23, help='number of frequencies')
    ap.add_argument('--cycles', type=int, default=30, help='cycles simulated per frequency')
    ap.add_argument('--measure', type=int, default=5, help='last cycles measured')
    ap.add_argument('--damping', type=float, default=None,
                    help='joint damping c_v [N m s/rad] (default: the parameter file\'s, 2e-3 for '
                         'Table I as read in MODEL.md; Table I prints 0.0)')
    ap.add_argument('--dt', type=float, default=DEFAULT_DT_S, help='largest RK4 step [s]')
    ap.add_argument('--no-per-orbit', action='store_true',
                    help='only the start from rest (no orbit finder)')
    distributed.add_cli_arguments(ap)
    args = ap.parse_args(argv)
    if not (0 < args.fmin <= args.fmax) or args.n < 1:
        ap.error('need 0 < fmin <= fmax and n >= 1')
    if not (1 <= args.measure <= args.cycles):
        ap.error('need 1 <= measure <= cycles')
    try:
        p = load_params(args.params, None if args.damping is None
                        else {'c_v_n_m_s': args.damping})
    except ParamsError as exc:
        print(f'batwing-sim-sweep: {exc}', file=sys.stderr)
        return 2
    freqs = np.linspace(args.fmin, args.fmax, args.n)
    os.makedirs(args.out, exist_ok=True)
    results = args.results or os.path.join(args.out, 'sweep_results.jsonl')
    with distributed.Evaluator(results, args.scheduler, args.workers, args.batch) as ev:
        rows = sweep(p, freqs, args.cycles, args.measure, args.dt, ev,
                     per_orbit=not args.no_per_orbit)
    csv_path, png = write(rows, args.out, f'Folding vs frequency (Table I, c_v = {p.c_v_n_m_s:g} '
                          f'N m s/rad, last {args.measure} of {args.cycles} cycles)')
    print(csv_path)
    print(png)
    print(json.dumps({'frequencies': len(rows), 'csv': csv_path, 'png': png}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
