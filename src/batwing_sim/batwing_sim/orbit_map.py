"""batwing-sim-orbits: the wing's orbits over frequency x joint damping x membrane stiffness.

Every point of the map (frequency 0.5-6 Hz, c_v 0.5-2x and the spring stiffness k 0.5-2x of
the parameter file's) is one :func:`batwing_sim.orbits.orbits` call (a grid of starts over
(q2, q2_dot) at crank phase 0 settled on the SIMD kernel, clustered, Newton-confirmed): the
number of orbits, each orbit's basin share, fold range, upstroke and cycle work and mean lift,
the share of starts that left the model's valid domain. A point is one task: in this process
(``--workers 0``), on a LocalCluster (default: one worker per core) or on ``--scheduler ADDR``
(dask.distributed, as batwing-explore). Each finished point is appended to DIR/orbits.jsonl at
once; a re-run skips the points it holds (resumes). Writes DIR/orbits.json (every point),
DIR/coexistence.png (the number of orbits over frequency x c_v and frequency x k) and
DIR/basins.png (the basin picture over the start (q2, q2_dot) at the ``--basin-points``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

from batwing_common.figures import save_figure
from batwing_sim import distributed, orbits
from batwing_sim.params import ParamsError, WingParams, load_params

#: part of every point's key (bump when the finder's results change)
VERSION = 1


def _floats(text: str, name: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(',') if x]
    except ValueError:
        raise SystemExit(f'batwing-sim-orbits: {name} {text!r}: expected comma-separated '
                         'numbers') from None
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise SystemExit(f'batwing-sim-orbits: {name} {text!r}: need finite values > 0')
    return vals


def point_key(params_path: str | None, f: float, cv_scale: float, k_scale: float,
              options: dict[str, Any]) -> str:
    blob = json.dumps([VERSION, params_path, f, cv_scale, k_scale, options], sort_keys=True)
    return f'f={f:g}|cv={cv_scale:g}|k={k_scale:g}|' + hashlib.sha1(blob.encode()).hexdigest()[:10]


def point_params(base: WingParams, cv_scale: float, k_scale: float) -> WingParams:
    return base.with_(c_v_n_m_s=base.c_v_n_m_s * cv_scale, k_n_per_m=base.k_n_per_m * k_scale)


def evaluate_point(params_path: str | None, f: float, cv_scale: float, k_scale: float,
                   options: dict[str, Any]) -> dict[str, Any]:
    """One map point (runs in a dask worker or in this process)."""
    p = point_params(load_params(params_path), cv_scale, k_scale)
    t0 = time.process_time()
    found = orbits.orbits(p, f, keep_labels=True, **options)
    found.update({'cv_scale': cv_scale, 'k_scale': k_scale, 'c_v_n_m_s': p.c_v_n_m_s,
                  'k_n_per_m': p.k_n_per_m, 'cpu_s': time.process_time() - t0,
                  'worker_pid': os.getpid(),
                  'wing_runs': found['starts'] + 1})
    return found


def read_points(path: str) -> dict[str, dict[str, Any]]:
    done = {}
    if os.path.exists(path):
        with open(path, encoding='utf-8') as fh:
            for line in fh:
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                done[rec['key']] = rec['result']
    return done


def run_map(params_path: str | None, freqs: Sequence[float], cvs: Sequence[float],
            ks: Sequence[float], options: dict[str, Any], results_path: str,
            scheduler: str | None = None, workers: int | None = None,
            log=lambda m: print(m, file=sys.stderr, flush=True)) -> list[dict[str, Any]]:
    """Every point of the map (those in results_path reused), in grid order."""
    grid = [(f, c, k) for c in cvs for k in ks for f in freqs]
    keys = [point_key(params_path, f, c, k, options) for f, c, k in grid]
    done = read_points(results_path)
    todo = [(key, g) for key, g in zip(keys, grid) if key not in done]
    log(f'{len(grid)} points, {len(grid) - len(todo)} from {results_path}, {len(todo)} to run')
    distributed._end_with_newline(results_path)
    with open(results_path, 'a', encoding='utf-8') as fh, \
            distributed.Evaluator(results_path, scheduler, workers, 1, progress=False,
                                  log=log) as ev:
        def store(key, res):
            fh.write(json.dumps({'key': key, 'result': res}) + '\n')
            fh.flush()
            done[key] = res

        t0 = time.perf_counter()
        if ev.client is None:
            for i, (key, (f, c, k)) in enumerate(todo):
                store(key, evaluate_point(params_path, f, c, k, options))
                log(f'  {i + 1}/{len(todo)} points, {time.perf_counter() - t0:.0f} s')
        else:
            from distributed import as_completed
            futs = {ev.client.submit(evaluate_point, params_path, f, c, k, options,
                                     pure=False): key for key, (f, c, k) in todo}
            for i, fut in enumerate(as_completed(futs)):
                store(futs[fut], fut.result())
                if (i + 1) % 10 == 0 or i + 1 == len(todo):
                    log(f'  {i + 1}/{len(todo)} points, {time.perf_counter() - t0:.0f} s')
    return [done[key] for key in keys]


def write_figures(points: list[dict[str, Any]], freqs, cvs, ks, basin_points, out_dir: str
                  ) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    by = {(pt['frequency_hz'], pt['cv_scale'], pt['k_scale']): pt for pt in points}
    paths = []
    k1 = min(ks, key=lambda k: abs(k - 1.0))
    c1 = min(cvs, key=lambda c: abs(c - 1.0))
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, ys, name, get in ((axs[0], cvs, f'c_v / nominal (k = {k1:g} x)',
                               lambda f, y: by[(f, y, k1)]),
                              (axs[1], ks, f'k / nominal (c_v = {c1:g} x)',
                               lambda f, y: by[(f, c1, y)])):
        n = np.array([[len(get(f, y)['orbits']) for f in freqs] for y in ys], float)
        left = np.array([[get(f, y)['left_domain_share'] for f in freqs] for y in ys])
        im = ax.imshow(n, origin='lower', aspect='auto', cmap='viridis', vmin=0,
                       vmax=max(2, n.max()),
                       extent=(-0.5, len(freqs) - 0.5, -0.5, len(ys) - 0.5))
        for i in range(len(ys)):
            for j in range(len(freqs)):
                ax.text(j, i, f'{int(n[i, j])}' + ('*' if left[i, j] > 0 else ''), ha='center',
                        va='center', fontsize=7, color='w' if n[i, j] < 2 else 'k')
        ax.set_xticks(range(len(freqs)), [f'{f:g}' for f in freqs], fontsize=7)
        ax.set_yticks(range(len(ys)), [f'{y:g}' for y in ys], fontsize=7)
        ax.set_xlabel('flapping frequency [Hz]')
        ax.set_ylabel(name)
        fig.colorbar(im, ax=ax, label='number of settled orbits')
    axs[0].set_title('coexisting orbits (*: some starts leave the valid domain)', fontsize=9)
    fig.tight_layout()
    paths.append(os.path.join(out_dir, 'coexistence.png'))
    save_figure(fig, paths[-1])

    chosen = [by[b] for b in basin_points if b in by]
    if chosen:
        fig, axs = plt.subplots(1, len(chosen), figsize=(4.2 * len(chosen), 4), squeeze=False)
        for ax, pt in zip(axs[0], chosen):
            g = pt['grid']
            lo, hi = pt['fold_range_rad']
            m = math.radians(g['margin_deg'])
            lab = np.array(pt['labels'], float).reshape(g['n_u'], g['n_ud']).T
            cmap = matplotlib.colors.ListedColormap(['0.15', '0.8', 'C0', 'C1', 'C2', 'C3',
                                                     'C4'])
            ax.imshow(lab + 2, origin='lower', aspect='auto', cmap=cmap, vmin=-0.5, vmax=6.5,
                      extent=(math.degrees(lo + m), math.degrees(hi - m), -g['ud_max_rad_s'],
                              g['ud_max_rad_s']), interpolation='nearest')
            for k, o in enumerate(pt['orbits']):
                ax.plot(math.degrees(o['u0_rad']), o['ud0_rad_s'], 'w*', ms=9, mec='k')
                ax.annotate(f"{k}: {100 * o['basin_share']:.0f} %, fold {o['fold_deg']:.2f}"
                            + (' (rest)' if o['from_rest'] else ''),
                            (0.02, 0.95 - 0.06 * k), xycoords='axes fraction', fontsize=7,
                            color=f'C{k}', backgroundcolor='w')
            ax.set_title(f"{pt['frequency_hz']:g} Hz, c_v {pt['cv_scale']:g}x, "
                         f"k {pt['k_scale']:g}x", fontsize=9)
            ax.set_xlabel('start q2 [deg] (crank phase 0)')
            ax.set_ylabel('start q2_dot [rad/s]')
        fig.text(0.01, 0.01, 'colour: the orbit a start reaches (star: its Poincare point); '
                 'light grey: left the valid domain; dark: unsettled', fontsize=7)
        fig.tight_layout()
        paths.append(os.path.join(out_dir, 'basins.png'))
        save_figure(fig, paths[-1])
    return paths


DEFAULT_FREQS = '0.5,1,1.5,2,2.5,2.75,3,3.5,4,4.5,5,6'
DEFAULT_SCALES = '0.5,0.7,1,1.4,2'


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-sim-orbits', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='batwing_sim_orbits', help='output directory')
    ap.add_argument('--params', default=None, help='wing parameter YAML (default: Table I)')
    ap.add_argument('--freqs', default=DEFAULT_FREQS, help='frequencies [Hz]')
    ap.add_argument('--cv-scales', default=DEFAULT_SCALES, help='c_v / the file\'s')
    ap.add_argument('--k-scales', default=DEFAULT_SCALES, help='k / the file\'s')
    ap.add_argument('--grid', default='20x20', help='starts per point: N_Q2xN_Q2DOT')
    ap.add_argument('--ud-max', type=float, default=10.0, help='start q2_dot range [rad/s]')
    ap.add_argument('--settle', type=int, default=60, help='cycles before the Poincare points')
    ap.add_argument('--basin-points', default='3.5:1:1,6:1:1,2.5:0.5:1',
                    help='F:CV:K points of the basin picture')
    ap.add_argument('--scheduler', default=None, metavar='tcp://HOST:8786')
    ap.add_argument('--workers', type=int, default=None,
                    help='LocalCluster workers (default: one per core; 0: in this process)')
    ap.add_argument('--results', default=None, help='JSON-lines file (default OUT/orbits.jsonl)')
    args = ap.parse_args(argv)
    freqs = _floats(args.freqs, '--freqs')
    cvs = _floats(args.cv_scales, '--cv-scales')
    ks = _floats(args.k_scales, '--k-scales')
    try:
        n_u, n_ud = (int(x) for x in args.grid.lower().split('x'))
        basin = [tuple(float(v) for v in b.split(':')) for b in args.basin_points.split(',') if b]
    except ValueError:
        ap.error(f'--grid {args.grid!r} / --basin-points {args.basin_points!r}: bad format')
    if n_u < 1 or n_ud < 1 or args.settle < 2:
        ap.error('need a grid of at least 1x1 and --settle >= 2')
    try:
        load_params(args.params)
    except ParamsError as exc:
        print(f'batwing-sim-orbits: {exc}', file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    results = args.results or os.path.join(args.out, 'orbits.jsonl')
    options = {'n_u': n_u, 'n_ud': n_ud, 'ud_max': args.ud_max, 'settle': args.settle}
    t0 = time.perf_counter()
    points = run_map(args.params, freqs, cvs, ks, options, results, args.scheduler,
                     args.workers)
    wall = time.perf_counter() - t0
    data = {'frequencies_hz': freqs, 'cv_scales': cvs, 'k_scales': ks, 'options': options,
            'wing_runs': sum(p['wing_runs'] for p in points),
            'wall_s_this_invocation': wall,   # points resumed from the results file cost none
            'cpu_s_of_the_points': sum(p['cpu_s'] for p in points),
            'points': [{k: v for k, v in p.items() if k != 'labels'} for p in points]}
    path = os.path.join(args.out, 'orbits.json')
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(data, fh, indent=1)
    figs = write_figures(points, freqs, cvs, ks, basin, args.out)
    counts: dict[int, int] = {}
    for p in points:
        counts[len(p['orbits'])] = counts.get(len(p['orbits']), 0) + 1
    print(path)
    for f in figs:
        print(f)
    print(json.dumps({'orbits_json': path, 'points': len(points), 'wing_runs': data['wing_runs'],
                      'wall_s': round(wall, 1), 'points_by_number_of_orbits': counts}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
