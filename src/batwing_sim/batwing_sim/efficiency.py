"""batwing-sim-efficiency: the shoulder's upstroke work against flapping frequency, per variant.

Tests the seed paper's conclusion, "the anisotropy of the membrane contributes to such
efficiency gains [of the upstroke] only at high speeds of flapping". Per frequency (default
0.5-6 Hz) and per wing variant (MODEL.md, "Upstroke efficiency"), from the settled orbit (a wing
started at rest at the bottom of the stroke, ``--settle`` cycles, then one measured cycle):

* ``upstroke_work_j`` / ``cycle_work_j``: the positive work of the shoulder torque, the integral
  of max(lambda_1 q1_dot, 0) over the upstroke (q1_dot > 0) / the cycle;
* ``upstroke_drag_impulse_n_s``: the integral of the chordwise drag (-f_tw) over the upstroke;
  ``upstroke_normal_impulse_n_s`` the same of the wing-normal force f_nw;
* ``mean_lift_n``: the time average of the vertical aerodynamic force f_aero,z;
* ``fold_deg``: the range of q2 over the cycle;
* ``valid``: settled (repeats to < 1e-3 rad), finite, and the span never below half its largest
  (a collapsing wing leaves the small-sweep model of eq. 6-8); savings need valid rows;
* ``upstroke_saving`` = 1 - E_variant / E_held_extended (upstroke work), ``cycle_saving`` the same
  for the cycle.

Per orbit (issue #26): the model has more than one settled orbit at some frequencies, and the
start from rest finds one of them. ``orbits_by_frequency`` lists, for the folding and the
no-network wing, every orbit :func:`batwing_sim.orbits.orbits` finds (a grid of starts,
:data:`ORBIT_GRID`) with its basin share, its figures and its saving against the held wing;
``conclusion_per_orbit`` restates the conclusion per orbit (``--no-per-orbit`` leaves it out).

Variants: ``folding`` (the model as read, Table I), ``held_extended`` (the same wing held at
its largest span, q2 fixed: the reference), ``no_network`` (no spanwise springs: the wing folds
by inertia and aerodynamics alone), ``leading_edge_network`` / ``trailing_edge_network`` (the
same total spring stiffness distributed linearly toward the leading / trailing edge, beta = +-1).
Writes DIR/efficiency.json and DIR/efficiency.png; the wings run on dask
(:mod:`batwing_sim.distributed`), results streamed to DIR/results.jsonl (a re-run resumes).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Sequence

import numpy as np
from scipy.optimize import brentq

from batwing_common.figures import save_figure
from batwing_sim import distributed, fast, orbits
from batwing_sim.params import ParamsError, WingParams, load_params
from batwing_sim.twin import static_equilibrium

#: the saving above which folding is said to pay (the issue's 5 %)
SAVING_THRESHOLD = 0.05
#: a wing counts only if its span stays above this fraction of its largest: eq. 6-8 divide by
#: b and take the sweep Lambda ~ chord offset / (b/2) as small, which a collapsing wing breaks
MIN_SPAN_FRACTION = 0.5

VARIANTS = {
    'folding': 'the wing as modelled (Table I as read in MODEL.md), free to fold',
    'held_extended': 'the same wing with q2 held at its largest span (no fold): the reference',
    'no_network': 'no spanwise spring network (membrane: false); folds by inertia and '
                  'aerodynamics alone',
    'leading_edge_network': 'the same total spring stiffness, distributed linearly along the '
                            'root chord toward the leading edge (beta = +1: k(x) from 0 at the '
                            'trailing edge to 2 k at the leading edge)',
    'trailing_edge_network': 'the same, toward the trailing edge (beta = -1)',
}


def extended_q2(p: WingParams) -> float:
    """q2 of the largest span r_tw,y (d r_y / d q2 = 0 near the outstretched wing)."""
    pv = p.vector()
    return float(brentq(lambda u: fast.tip_wing_and_slope(u, pv)[3], -0.3, 0.3, xtol=1e-15))


def variant_wings(p: WingParams, f_hz: float, steps: int, settle: int,
                  variants: Sequence[str] = tuple(VARIANTS)) -> dict[str, distributed.Wing]:
    """The wings of each variant at one frequency (all started at rest at the bottom)."""
    bottom = p.q1_mean_rad - p.amplitude_rad
    u_rest = static_equilibrium(p, bottom)
    kw = dict(steps=steps, settle_cycles=settle)
    tag = f'f={f_hz:.6g}'
    out = {}
    for v in variants:
        if v == 'folding':
            out[v] = distributed.wing(p, f_hz, f'{tag}|{v}', u_rest, **kw)
        elif v == 'held_extended':
            out[v] = distributed.wing(p, f_hz, f'{tag}|{v}', extended_q2(p), hold=True, **kw)
        elif v == 'no_network':
            pn = p.with_(membrane=False)
            out[v] = distributed.wing(pn, f_hz, f'{tag}|{v}', static_equilibrium(pn, bottom),
                                      **kw)
        elif v in ('leading_edge_network', 'trailing_edge_network'):
            beta = 1.0 if v.startswith('leading') else -1.0
            out[v] = distributed.wing(p, f_hz, f'{tag}|{v}', u_rest, beta=beta, **kw)
        else:
            raise ValueError(f'unknown variant {v!r}; known: {list(VARIANTS)}')
    return out


def figures(res: dict[str, Any]) -> dict[str, Any]:
    """The per-frequency keys of efficiency.json from one wing's kernel result."""
    return {
        'upstroke_work_j': res['upstroke_work_j'], 'cycle_work_j': res['cycle_work_j'],
        'cycle_net_work_j': res['cycle_net_work_j'],
        'upstroke_drag_impulse_n_s': res['upstroke_drag_impulse_n_s'],
        'upstroke_normal_impulse_n_s': res['upstroke_normal_impulse_n_s'],
        'mean_lift_n': res['mean_lift_n'], 'mean_normal_force_n': res['mean_normal_force_n'],
        'downstroke_lift_impulse_n_s': res['downstroke_lift_impulse_n_s'],
        'fold_deg': math.degrees(res['q2_max_rad'] - res['q2_min_rad']),
        'span_min_m': res['span_min_m'], 'span_max_m': res['span_max_m'],
        'peak_shoulder_torque_n_m': res['peak_shoulder_torque_n_m'],
        'periodic_residual_rad': res['periodic_residual_rad'],
        'valid': bool(res['finite'] and res['span_min_m'] >= MIN_SPAN_FRACTION * res['span_max_m']
                      and res['periodic_residual_rad'] < 1e-3),
    }


def threshold_frequency(freqs: Sequence[float], savings: Sequence[float | None],
                        threshold: float = SAVING_THRESHOLD) -> float | None:
    """Lowest grid frequency from which on every saving exceeds ``threshold`` (None: none)."""
    found = None
    for f, s in zip(reversed(list(freqs)), reversed(list(savings))):
        if s is None or not s > threshold:
            break
        found = f
    return found


#: the start grid of the per-orbit figures (orbits.orbits: n_u x n_ud starts per frequency)
ORBIT_GRID = (12, 8)


def orbit_rows(p: WingParams, freqs_hz: Sequence[float], by_f: dict[str, Any],
               variants: Sequence[str] = ('folding', 'no_network'),
               grid: tuple[int, int] = ORBIT_GRID) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """Every settled orbit of the free-folding variants per frequency (issue #26), each with
    its basin share and its upstroke saving against the held-extended wing of by_f."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for f in freqs_hz:
        ref = by_f[f'{f:g}']['held_extended']
        row = {}
        for v in variants:
            pv = p.with_(membrane=False) if v == 'no_network' else p
            found = orbits.orbits(pv, f, n_u=grid[0], n_ud=grid[1])
            rows = []
            for o in found['orbits']:
                ok = ref['valid'] and o['span_min_m'] >= MIN_SPAN_FRACTION * o['span_max_m']
                rows.append({
                    'basin_share': o['basin_share'], 'from_rest': o['from_rest'],
                    'fold_deg': o['fold_deg'], 'upstroke_work_j': o['upstroke_work_j'],
                    'cycle_work_j': o['cycle_work_j'], 'mean_lift_n': o['mean_lift_n'],
                    'multiplier_moduli': o['multiplier_moduli'], 'residual': o['residual'],
                    'upstroke_saving': (1.0 - o['upstroke_work_j'] / ref['upstroke_work_j']
                                        if ok else None),
                    'cycle_saving': 1.0 - o['cycle_work_j'] / ref['cycle_work_j'] if ok else None,
                })
            row[v] = rows
            row[f'{v}_left_domain_share'] = found['left_domain_share']
            row[f'{v}_unsettled_share'] = found['unsettled_share']
        out[f'{f:g}'] = row
    return out


def orbit_conclusion(freqs: Sequence[float], per: dict[str, Any]) -> str:
    """The conclusion restated per orbit: where it holds on every orbit, where on one only."""
    def sav(f, v):
        return [o['upstroke_saving'] for o in per[f'{f:g}'][v] if o['upstroke_saving'] is not None]

    multi = [f for f in freqs if len(per[f'{f:g}']['folding']) > 1]
    every = threshold_frequency(freqs, [min(sav(f, 'folding')) if sav(f, 'folding') else None
                                        for f in freqs])
    some = threshold_frequency(freqs, [max(sav(f, 'folding')) if sav(f, 'folding') else None
                                       for f in freqs])
    parts = []
    if multi:
        parts.append('Per orbit: the folding wing has more than one settled orbit at '
                     + ', '.join(
                         f'{f:g} Hz (' + ' / '.join(
                             f'{100 * o["upstroke_saving"]:+.1f} %'
                             f' on {100 * o["basin_share"]:.0f} % of the starts'
                             + (', from rest' if o['from_rest'] else '')
                             for o in per[f'{f:g}']['folding'] if o['upstroke_saving'] is not None)
                         + ')' for f in multi) + '.')
    else:
        parts.append('Per orbit: one settled orbit at every frequency.')
    parts.append(f'Folding saves more than {100 * SAVING_THRESHOLD:.0f} % on every orbit from '
                 f'{every:g} Hz up' if every is not None else
                 f'On no frequency range does folding save more than '
                 f'{100 * SAVING_THRESHOLD:.0f} % on every orbit')
    if some is not None and some != every:
        parts[-1] += f', on at least one orbit from {some:g} Hz up'
    parts[-1] += '.'
    paired = []
    for f in freqs:
        a, b = sorted(sav(f, 'folding')), sorted(sav(f, 'no_network'))
        if a and len(a) == len(b):
            paired += [x - y for x, y in zip(a, b)]
    if paired:
        parts.append('Orbit by orbit (each wing\'s orbits paired in the order of their saving, '
                     'where both have as many), the network\'s share is '
                     f'{100 * min(paired):+.1f} to {100 * max(paired):+.1f} points.')
    gaps = []
    for f in freqs:
        a, b = sav(f, 'folding'), sav(f, 'no_network')
        if a and b and (len(a) > 1 or len(b) > 1):
            gaps.append((f, min(a) - max(b), max(a) - min(b)))
    if gaps:
        lo = min(g[1] for g in gaps)
        hi = max(g[2] for g in gaps)
        parts.append('Where either wing has several orbits, the network changes the saving by '
                     f'{100 * lo:+.1f} to {100 * hi:+.1f} points depending on which orbit each '
                     'wing is on (' + ', '.join(f'{g[0]:g}' for g in gaps) + ' Hz): the '
                     '"< 0.4 points" of the orbit from rest holds on that orbit only.')
    return ' '.join(parts)


def compute(p: WingParams, freqs_hz: Sequence[float], evaluator: distributed.Evaluator,
            steps: int = 400, settle: int = 40,
            variants: Sequence[str] = tuple(VARIANTS), per_orbit: bool = True) -> dict[str, Any]:
    """efficiency.json's content (see the module docstring)."""
    if 'held_extended' not in variants:
        variants = tuple(variants) + ('held_extended',)
    table = {f: variant_wings(p, f, steps, settle, variants) for f in freqs_hz}
    results = evaluator.run([w for row in table.values() for w in row.values()],
                            desc='efficiency')
    by_f: dict[str, dict[str, Any]] = {}
    for f, row in table.items():
        figs = {v: figures(results[w.key]) for v, w in row.items()}
        ref = figs['held_extended']
        for fig in figs.values():
            ok = fig['valid'] and ref['valid']
            fig['upstroke_saving'] = (1.0 - fig['upstroke_work_j'] / ref['upstroke_work_j']
                                      if ok else None)
            fig['cycle_saving'] = 1.0 - fig['cycle_work_j'] / ref['cycle_work_j'] if ok else None
        by_f[f'{f:g}'] = figs
    freqs = list(freqs_hz)
    sav = {v: [by_f[f'{f:g}'][v]['upstroke_saving'] for f in freqs] for v in variants}
    thr = {v: threshold_frequency(freqs, sav[v]) for v in variants if v != 'held_extended'}
    per = (orbit_rows(p, freqs, by_f, [v for v in ('folding', 'no_network') if v in variants])
           if per_orbit else None)
    extra = {}
    if per is not None:
        extra = {'orbits_by_frequency': per, 'orbit_grid': list(ORBIT_GRID)}
        if 'no_network' in variants:
            extra['conclusion_per_orbit'] = orbit_conclusion(freqs, per)
    return {**extra,
        'frequencies_hz': freqs, 'variants': {v: VARIANTS[v] for v in variants},
        'reference': 'held_extended', 'saving_threshold': SAVING_THRESHOLD,
        'held_extended_q2_deg': math.degrees(extended_q2(p)),
        'steps_per_cycle': steps, 'settle_cycles': settle,
        'upstroke_saving_above_threshold_from_hz': thr,
        'by_frequency': by_f,
        'conclusion': conclusion(freqs, by_f, thr),
        'parameters': {'c_v_n_m_s': p.c_v_n_m_s, 'k_n_per_m': p.k_n_per_m, 'l0_m': p.l0_m,
                       'x_lr_m': p.x_lr_m, 'x_lt_m': p.x_lt_m, 'amplitude_rad': p.amplitude_rad},
    }


def conclusion(freqs: Sequence[float], by_f: dict[str, Any], thr: dict[str, Any]) -> str:
    """One paragraph: above which frequency folding saves > 5 %, and what that says.

    The paper's sentence holds here if (a) folding saves > 5 % of the upstroke work from some
    frequency f* on and at no grid frequency below f*, and (b) the spanwise network is what
    makes it: the folding wing saves more than the wing without the network at and above f*.
    """
    def sav(f, v):
        return by_f[f'{f:g}'][v]['upstroke_saving']

    def pct(x):
        return 'n/a' if x is None else f'{100 * x:+.1f} %'

    f_lo, f_hi = freqs[0], freqs[-1]
    t = thr.get('folding')
    thr_pct = f'{100 * SAVING_THRESHOLD:.0f} %'
    if t is None:
        return (f'Folding does not save more than {thr_pct} of the upstroke work from any '
                f'frequency on in {f_lo:g}-{f_hi:g} Hz (saving {pct(sav(f_lo, "folding"))} at '
                f'{f_lo:g} Hz, {pct(sav(f_hi, "folding"))} at {f_hi:g} Hz): this does not '
                f'support the paper\'s sentence.')
    parts = [f'Folding saves more than {thr_pct} of the upstroke work from {t:g} Hz up '
             f'({pct(sav(t, "folding"))} at {t:g} Hz, {pct(sav(f_hi, "folding"))} at '
             f'{f_hi:g} Hz).']
    invalid = [f for f in freqs if sav(f, 'folding') is None]
    if invalid:
        parts.append('No saving at ' + ', '.join(f'{f:g}' for f in invalid) + ' Hz (the wing '
                     'does not settle, or its span falls below half its largest).')
    low = [f for f in freqs if f < t and sav(f, 'folding') is not None
           and sav(f, 'folding') > SAVING_THRESHOLD]
    only_high = not low
    if low:
        parts.append('Below that it also saves more than ' + thr_pct + ' at ' + ', '.join(
            f'{f:g} Hz ({pct(sav(f, "folding"))})' for f in low) + '.')
    else:
        parts.append(f'Below {t:g} Hz it saves at most '
                     f'{pct(max([sav(f, "folding") or 0.0 for f in freqs if f < t] or [0.0]))}.')
    due = None
    if 'no_network' in thr:
        gains = [sav(f, 'folding') - sav(f, 'no_network') for f in freqs
                 if f >= t and sav(f, 'folding') is not None and sav(f, 'no_network') is not None]
        if gains:
            due = min(gains) > 0.0
            parts.append(f'The spanwise network\'s share (saving of the folding wing minus that '
                         f'of the wing without the network) is {100 * min(gains):+.1f} to '
                         f'{100 * max(gains):+.1f} percentage points from {t:g} Hz up.')
    if only_high and due:
        parts.append('This supports the paper\'s sentence: a gain only at high flapping speed, '
                     'made by the membrane.')
    elif only_high:
        parts.append('This supports the first half of the paper\'s sentence (a gain only at '
                     'high flapping speed) but not the second: the gain comes from the fold '
                     'itself (inertia), which the wing without the network makes as well.')
    else:
        parts.append('This does not support the paper\'s sentence as modelled: the gain is not '
                     'confined to high flapping speed' + (
                         ', nor made by the membrane.' if due is False else '.'))
    return ' '.join(parts)


def write_plot(data: dict[str, Any], out_dir: str) -> str:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    f = data['frequencies_hz']
    by = data['by_frequency']
    fig, axs = plt.subplots(2, 2, figsize=(11, 7.5))
    for i, v in enumerate(data['variants']):
        rows = [by[f'{x:g}'][v] for x in f]
        c = f'C{list(VARIANTS).index(v) if v in VARIANTS else i}'
        style = '--' if v == 'held_extended' else '-'
        ok = np.array([r['valid'] for r in rows])
        fx = np.array(f, float)
        for ax, key, scale in ((axs[0, 0], 'upstroke_work_j', 1e3), (axs[1, 0], 'fold_deg', 1.0),
                               (axs[1, 1], 'mean_lift_n', 1e3)):
            y = np.array([scale * r[key] for r in rows])
            ax.plot(fx, np.where(ok, y, np.nan), 'o' + style, ms=3, color=c, label=v)
            if (~ok).any():
                ax.plot(fx[~ok], y[~ok], 'x', color=c, ms=5)
        if v != 'held_extended':
            for key, ls, name in (('upstroke_saving', 'o-', 'upstroke'),
                                  ('cycle_saving', ':', 'cycle')):
                axs[0, 1].plot(f, [np.nan if r[key] is None else 100 * r[key] for r in rows],
                               ls, ms=3, color=c, label=f'{v}, {name}')
    for v in ('folding', 'no_network'):
        per = data.get('orbits_by_frequency') or {}
        pts = [(float(f), 100 * o['upstroke_saving'], o['basin_share'])
               for f, row in per.items() for o in row.get(v, [])
               if o['upstroke_saving'] is not None]
        if pts:
            x, y, s_ = zip(*pts)
            axs[0, 1].scatter(x, y, s=[10 + 60 * b for b in s_], facecolors='none',
                              edgecolors=f'C{list(VARIANTS).index(v)}', lw=0.8,
                              label=f'{v}: every orbit (size: basin share)')
    axs[0, 1].axhline(100 * data['saving_threshold'], color='k', lw=0.8, ls='--')
    labels = [('upstroke positive work of the shoulder [mJ]', 'upstroke work (x: not valid)'),
              ('saving vs held extended [%]', '1 - E / E_held_extended'),
              ('fold: range of q2 [deg]', 'fold'),
              ('mean vertical aerodynamic force [mN]', 'mean lift (time average)')]
    for ax, (yl, title) in zip(axs.flat, labels):
        ax.set_xlabel('flapping frequency [Hz]')
        ax.set_ylabel(yl)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    path = os.path.join(out_dir, 'efficiency.png')
    save_figure(fig, path)
    return path


def parse_freqs(ap, args) -> list[float]:
    if args.freqs:
        try:
            freqs = [float(x) for x in args.freqs.split(',')]
        except ValueError:
            ap.error(f'--freqs {args.freqs!r}: expected comma-separated numbers')
    else:
        if not (0 < args.fmin <= args.fmax) or args.n < 1:
            ap.error(f'need 0 < fmin <= fmax and n >= 1 (got {args.fmin}, {args.fmax}, '
                     f'{args.n})')
        freqs = [float(x) for x in np.round(np.linspace(args.fmin, args.fmax, args.n), 9)]
    bad = [f for f in freqs if not (math.isfinite(f) and f > 0)]
    if bad:
        ap.error(f'frequency {bad[0]!r} must be finite and > 0')
    return freqs


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-sim-efficiency',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='batwing_sim_efficiency', help='output directory')
    ap.add_argument('--params', default=None, help='wing parameter YAML (default: Table I)')
    ap.add_argument('--fmin', type=float, default=0.5, help='lowest frequency [Hz]')
    ap.add_argument('--fmax', type=float, default=6.0, help='highest frequency [Hz]')
    ap.add_argument('--n', type=int, default=12, help='number of frequencies')
    ap.add_argument('--freqs', default=None, help='comma-separated frequencies [Hz] instead')
    ap.add_argument('--variants', default=','.join(VARIANTS),
                    help=f'comma-separated, of {",".join(VARIANTS)}')
    ap.add_argument('--steps', type=int, default=400, help='RK4 steps per cycle')
    ap.add_argument('--settle', type=int, default=40, help='cycles before the measured one')
    ap.add_argument('--no-per-orbit', action='store_true',
                    help='only the orbit from rest (no orbit finder)')
    distributed.add_cli_arguments(ap)
    args = ap.parse_args(argv)
    freqs = parse_freqs(ap, args)
    variants = [v for v in args.variants.split(',') if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f'--variants: unknown {unknown[0]!r}; known: {", ".join(VARIANTS)}')
    if args.steps < 8 or args.steps % 2 or args.settle < 0:
        ap.error(f'need an even --steps >= 8 and --settle >= 0 (got {args.steps}, '
                 f'{args.settle})')
    try:
        p = load_params(args.params)
    except ParamsError as exc:
        print(f'batwing-sim-efficiency: {exc}', file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    results = args.results or os.path.join(args.out, 'results.jsonl')
    with distributed.Evaluator(results, args.scheduler, args.workers, args.batch) as ev:
        data = compute(p, freqs, ev, args.steps, args.settle, variants,
                       per_orbit=not args.no_per_orbit)
        data['dask_dashboard'] = ev.dashboard_link
    path = os.path.join(args.out, 'efficiency.json')
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(data, fh, indent=2)
    png = write_plot(data, args.out)
    print(path)
    print(png)
    print(data['conclusion'])
    if data.get('conclusion_per_orbit'):
        print(data['conclusion_per_orbit'])
    print(json.dumps({'efficiency_json': path, 'png': png,
                      'upstroke_saving_above_threshold_from_hz':
                          data['upstroke_saving_above_threshold_from_hz']}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
