"""batwing-sim-sweep: folding amplitude against flapping frequency (default 0.5 to 6 Hz).

Every frequency is one wing of a batch integrated in parallel (:func:`fast.cosine_batch`),
started at rest at the bottom of the stroke (q2 at its static equilibrium), run for
``--cycles`` cycles; the folding amplitude is measured over the last ``--measure`` cycles: the
range of q2 and of the span b/2. ``--damping`` sets the joint damping (default: the node's).
Writes sweep.csv and sweep.png; progress on stderr while it runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from typing import Sequence

import numpy as np

from batwing_sim import _generated as gen
from batwing_sim import fast
from batwing_sim.params import ParamsError, WingParams, load_params
from batwing_sim.twin import DEFAULT_DT_S, static_equilibrium


def sweep(p: WingParams, freqs_hz: np.ndarray, cycles: int = 30, measure: int = 5,
          dt_s: float = DEFAULT_DT_S, chunks: int = 10, progress: bool = True
          ) -> list[dict[str, float]]:
    """Folding figures per frequency (see the module docstring)."""
    n = len(freqs_hz)
    pv = p.vector()
    Pm = np.tile(pv, (n, 1))
    omega = 2 * math.pi * np.asarray(freqs_hz, float)
    A = np.full(n, p.amplitude_rad)
    qm = np.full(n, p.q1_mean_rad)
    u = np.full(n, static_equilibrium(p, p.q1_mean_rad - p.amplitude_rad))
    ud = np.zeros(n)
    # the same number of steps per cycle for every wing: dt_i = period_i / steps
    # (never coarser than dt_s at the highest frequency)
    periods = 2 * math.pi / omega
    steps = int(math.ceil(periods.min() / dt_s))
    # each wing runs at its own dt = period / steps; run as one batch per distinct dt
    t_done = 0
    rec_u = [[] for _ in range(n)]
    total = cycles * steps
    per_chunk = max(1, total // chunks)
    start = time.perf_counter()
    while t_done < total:
        k = min(per_chunk, total - t_done)
        for j in range(n):
            dtj = periods[j] / steps
            us, uds = fast.cosine_run(Pm[j], A[j], omega[j], qm[j], u[j], ud[j],
                                      t_done * dtj, dtj, k, 1)
            u[j], ud[j] = us[-1], uds[-1]
            if t_done + k > (cycles - measure) * steps:
                first = max(0, (cycles - measure) * steps - t_done)
                rec_u[j].extend(us[1 + first:] if first else us[1:])
        t_done += k
        if progress:
            el = time.perf_counter() - start
            print(f'\rsweep: {100 * t_done / total:5.1f} % ({n} frequencies, {el:.1f} s)',
                  end='', file=sys.stderr, flush=True)
    if progress:
        print('', file=sys.stderr)
    rows = []
    for j in range(n):
        uu = np.array(rec_u[j])
        q2, q3, q4 = uu, p.ratio_3 * uu, p.ratio_3 * p.ratio_4 * uu - p.q4_offset_rad
        z = np.zeros_like(uu)
        span = np.asarray(gen.outputs(z, q2, q3, q4, z, z, z, z, 0.0, pv)[12]) * np.ones_like(uu)
        finite = bool(np.all(np.isfinite(uu)))
        rows.append({
            'frequency_hz': float(freqs_hz[j]),
            'q2_min_deg': float(np.degrees(uu.min())), 'q2_max_deg': float(np.degrees(uu.max())),
            'q2_range_deg': float(np.degrees(np.ptp(uu))),
            'span_min_m': float(span.min()), 'span_max_m': float(span.max()),
            'span_range_m': float(np.ptp(span)), 'finite': finite,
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
    ax.plot(f, [r['q2_range_deg'] for r in rows], 'o-', label='range of q2 [deg]')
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
    fig.savefig(png, dpi=110)
    plt.close(fig)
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
    rows = sweep(p, freqs, args.cycles, args.measure, args.dt)
    csv_path, png = write(rows, args.out, f'Folding vs frequency (Table I, c_v = {p.c_v_n_m_s:g} '
                          f'N m s/rad, last {args.measure} of {args.cycles} cycles)')
    print(csv_path)
    print(png)
    print(json.dumps({'frequencies': len(rows), 'csv': csv_path, 'png': png}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
