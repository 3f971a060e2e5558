"""batwing-explore: membrane designs that fold to save upstroke work at low and moderate speed.

The seed paper's future work: "optimization of the structural design parameters to improve the
passive folding mechanism in moderate and low flapping speed". A seeded multi-objective search
(Optuna's NSGA-II, ask-and-tell, one generation of designs at a time on dask) over the membrane:

* ``k_n_per_m`` spring stiffness k, ``l0_m`` rest length l0 (eq. 6),
* ``chord_weighting`` the stiffness distribution along the root chord, beta in [-1, 1]
  (:mod:`batwing_sim.fast`: k(x) = k (1 + beta (x - x_c) / (c_r / 2)); MODEL.md),
* ``x_lr_fraction`` / ``x_lt_fraction`` the leading-edge root and tip offsets (Table I's
  0.2 c_r, 0.5 c_t; they move the springs' attachment and the wing's sweep),

with two objectives at the ``--freqs`` (default 1.5 and 2.5 Hz), both maximised: the mean
upstroke saving 1 - E_up / E_up,held (against the same design held at its largest span, see
:mod:`batwing_sim.efficiency`) and the mean lift (time average of the vertical aerodynamic
force), subject to not losing lift: at every objective frequency the downstroke's vertical
impulse (the stroke that makes the lift) is at least that of the base wing (Table I), an
NSGA-II constraint (a wing folded for good saves work, but loses it). A design that does not
settle on a periodic orbit, or whose span falls below half its largest, at any frequency
fails.

Which orbit (issue #26: the model can have several): a design is scored on the orbit a **step
start from rest** reaches (the wing at rest at the bottom of the stroke, q2 at its static
equilibrium, the full frequency at once), not on its worst orbit: one wing per frequency where
the worst orbit needs the orbit finder's grid (~100 wings) for each of the generation's
designs. A rig ramps up (the main job over 1 s), and where two orbits coexist a
ramp can reach the other one (MODEL.md, "Which orbit a start reaches": 3.5 Hz at Table I);
at the objective frequencies of Table I (1.5, 2.5 Hz) there is one orbit, so there the step
start's orbit is the rig's. What the other orbits would change is reported for the chosen designs:
``orbits_with_uniform_stiffness`` lists every settled orbit at each objective frequency (basin
share, fold, mean lift, upstroke saving; :func:`batwing_sim.orbits.orbits`, beta = 0), with
``from_rest`` (the step start's) and ``from_main_job_ramp`` (the one the main job's 1 s ramp
from rest reaches: :func:`batwing_sim.orbits.reached_by_ramp`). Writes
DIR/explore.json (every trial, the Pareto front, the chosen designs),
DIR/pareto.png, DIR/best_tip_paths.png, DIR/best_fold_vs_frequency.png and
DIR/designs/<name>.yaml per chosen design, a complete parameter file for sim_node's
``params_file``. Results stream to DIR/results.jsonl; a re-run with the same seed asks the same
designs and resumes from it.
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
from batwing_sim import distributed, efficiency, model, orbits
from batwing_sim.params import ParamsError, WingParams, load_params, load_raw

#: the design space: name -> (low, high, log scale)
SPACE = {
    'k_n_per_m': (3.0, 300.0, True),
    'l0_m': (0.0, 0.18, False),
    'chord_weighting': (-1.0, 1.0, False),
    'x_lr_fraction': (0.0, 0.6, False),
    'x_lt_fraction': (0.0, 1.0, False),
}
OBJECTIVES = ('upstroke_saving', 'mean_lift_n')
#: "without losing lift": at every objective frequency the downstroke's vertical impulse (the
#: stroke that makes the lift) must reach this fraction of Table I's wing's (the base design)
MIN_DOWNSTROKE_LIFT = 1.0
#: the orbit finder's start grid for the chosen designs (orbits_with_uniform_stiffness)
ORBIT_GRID = (8, 6)
#: the parameter file keys a design sets (chord_weighting is not one: see design_yaml)
YAML_KEYS = ('k_n_per_m', 'l0_m', 'x_lr_fraction', 'x_lt_fraction')


def design_params(base_path: str | None, design: dict[str, float]) -> WingParams:
    """WingParams of a design (the YAML keys applied to the base file)."""
    return load_params(base_path, {k: design[k] for k in YAML_KEYS})


def design_wings(p: WingParams, beta: float, freqs: Sequence[float], steps: int, settle: int,
                 label: str, keep_path: bool = False) -> list[distributed.Wing]:
    """Per frequency: the design folding, and held extended (its reference)."""
    out = []
    for f in freqs:
        for v, w in efficiency.variant_wings(p, f, steps, settle,
                                             ('folding', 'held_extended')).items():
            b = beta if v == 'folding' else 0.0
            out.append(distributed.Wing(**{**w.__dict__, 'label': f'{label}|{w.label}',
                                           'beta': b, 'keep_path': keep_path}))
    return out


def score(wings: list[distributed.Wing], results: dict[str, Any],
          floor: Sequence[float] | None = None) -> dict[str, Any] | None:
    """Objectives of one design (None: failed at some frequency); ``floor``: the base design's
    downstroke lift impulse per frequency (the constraint's reference)."""
    sav, lift, fold, down = [], [], [], []
    for fold_w, held_w in zip(wings[0::2], wings[1::2]):
        a = efficiency.figures(results[fold_w.key])
        r = efficiency.figures(results[held_w.key])
        if not (a['valid'] and r['valid']):
            return None
        sav.append(1.0 - a['upstroke_work_j'] / r['upstroke_work_j'])
        lift.append(a['mean_lift_n'])
        fold.append(a['fold_deg'])
        down.append(a['downstroke_lift_impulse_n_s'])
    kept = None if floor is None else float(min(d / f for d, f in zip(down, floor)))
    return {'upstroke_saving': float(np.mean(sav)), 'mean_lift_n': float(np.mean(lift)),
            'downstroke_lift_kept': kept,
            'feasible': True if kept is None else bool(kept >= MIN_DOWNSTROKE_LIFT),
            'upstroke_saving_per_frequency': sav, 'mean_lift_per_frequency_n': lift,
            'fold_deg_per_frequency': fold, 'downstroke_lift_impulse_per_frequency_n_s': down}


def search(base_path: str | None, evaluator: distributed.Evaluator, freqs: Sequence[float],
           population: int, generations: int, seed: int, steps: int, settle: int,
           floor: Sequence[float], uniform: bool = False,
           start: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """Run NSGA-II; every trial as {number, design, state, objectives...}.

    ``start``: a design enqueued as the first trial (the base wing), so that the front holds at
    least one design meeting the lift constraint.
    """
    import optuna
    from optuna.distributions import FloatDistribution
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.NSGAIISampler(population_size=population, seed=seed)
    study = optuna.create_study(directions=['maximize', 'maximize'], sampler=sampler)
    dists = {k: FloatDistribution(lo, hi, log=log) for k, (lo, hi, log) in SPACE.items()
             if not (uniform and k == 'chord_weighting')}
    if start is not None:
        study.enqueue_trial({k: v for k, v in start.items() if k in dists})
    trials = []
    for g in range(generations):
        asked = [study.ask(dists) for _ in range(population)]
        batch = []
        for t in asked:
            design = {k: float(t.params.get(k, 0.0)) for k in SPACE}
            try:
                p = design_params(base_path, design)
            except ParamsError:
                batch.append((t, design, None))
                continue
            batch.append((t, design, design_wings(p, design['chord_weighting'], freqs, steps,
                                                  settle, f'explore|{t.number}')))
        results = evaluator.run([w for _, _, ws in batch if ws for w in ws],
                                desc=f'generation {g + 1}/{generations}')
        for t, design, ws in batch:
            s = score(ws, results, floor) if ws else None
            if s is None:
                study.tell(t, state=optuna.trial.TrialState.FAIL)
            else:
                t.set_constraint('downstroke_lift',
                                 MIN_DOWNSTROKE_LIFT - s['downstroke_lift_kept'])
                study.tell(t, [s['upstroke_saving'], s['mean_lift_n']])
            trials.append({'number': t.number, 'generation': g, 'design': design,
                           'state': 'fail' if s is None else 'complete', **(s or {})})
    front = {t.number for t in study.best_trials}
    for t in trials:
        t['pareto'] = t['number'] in front
    return trials


def choose(front: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """Up to n Pareto designs: the best saving, the best lift, then the nearest to the ideal."""
    if not front:
        return []
    vals = np.array([[t[o] for o in OBJECTIVES] for t in front])
    lo, hi = vals.min(axis=0), vals.max(axis=0)
    norm = (vals - lo) / np.where(hi > lo, hi - lo, 1.0)
    order = [int(np.argmax(vals[:, 0])), int(np.argmax(vals[:, 1]))]
    order += [int(i) for i in np.argsort(np.linalg.norm(1.0 - norm, axis=1))]
    out = []
    for i in order:
        if front[i] not in out:
            out.append(front[i])
    return out[:n]


def design_yaml(base_path: str | None, design: dict[str, float], header: str) -> str:
    """A complete parameter file (the base file with the design's values) for sim_node."""
    import yaml
    raw = load_raw(base_path)
    raw.update({k: float(design[k]) for k in YAML_KEYS})
    beta = design.get('chord_weighting', 0.0)
    note = '' if beta == 0.0 else (
        f'# chord_weighting (beta) of this design: {beta:+.4f}. It is not a parameter of the\n'
        '# parameter file: sim_node, the twin and load_params model the springs with a\n'
        '# uniform stiffness along the chord, so they run this design with beta = 0\n'
        '# (explore.json gives its figures both ways).\n')
    lines = ''.join(f'# {line}\n' for line in header.splitlines())
    return lines + note + yaml.safe_dump(raw, sort_keys=False)


def tip_path(p: WingParams, f: float, res: dict[str, Any], steps: int,
             settle: int) -> np.ndarray:
    """The hand tip (base frame) over the recorded cycle of a keep_path wing."""
    u = np.array(res['u_rad'])
    ud = np.array(res['ud_rad_s'])
    pf = p.with_(omega_rad_s=2 * math.pi * f)
    t = (settle + np.arange(len(u)) / steps) / f
    q1, qd1, _ = model.cosine_path(pf, t)
    q = [q1, u, p.ratio_3 * u, p.ratio_3 * p.ratio_4 * u - p.q4_offset_rad]
    v = [qd1, ud, p.ratio_3 * ud, p.ratio_3 * p.ratio_4 * ud]
    return np.array(gen.outputs(*q, *v, np.sign(qd1), p.vector())[ov.TIP]).T


def follow_up(base_path: str | None, chosen: list[dict[str, Any]],
              evaluator: distributed.Evaluator, freqs: Sequence[float],
              sweep_freqs: Sequence[float], steps: int, settle: int,
              floor: Sequence[float]) -> list[dict[str, Any]]:
    """Tip paths at the objective frequencies, fold against frequency, and the uniform twin."""
    jobs = []
    for i, t in enumerate(chosen):
        p = design_params(base_path, t['design'])
        beta = t['design']['chord_weighting']
        jobs.append((p, design_wings(p, beta, freqs, steps, settle, f'best{i}', keep_path=True),
                     design_wings(p, beta, sweep_freqs, steps, settle, f'best{i}|sweep'),
                     design_wings(p, 0.0, freqs, steps, settle, f'best{i}|uniform')))
    results = evaluator.run([w for job in jobs for ws in job[1:] for w in ws],
                            desc='best designs')
    out = []
    for t, (p, tips, sweep, uniform) in zip(chosen, jobs):
        paths = {f'{f:g}': tip_path(p, f, results[w.key], steps, settle).tolist()
                 for f, w in zip(freqs, tips[0::2])}
        fold = [efficiency.figures(results[w.key]) for w in sweep[0::2]]
        per_orbit = {}
        for f, held_w in zip(freqs, uniform[1::2]):
            ref = efficiency.figures(results[held_w.key])
            found = orbits.orbits(p, f, n_u=ORBIT_GRID[0], n_ud=ORBIT_GRID[1])
            ramped = orbits.reached_by_ramp(p, found) if found['orbits'] else None
            per_orbit[f'{f:g}'] = [{
                'basin_share': o['basin_share'], 'from_rest': o['from_rest'],
                'from_main_job_ramp': k == ramped,
                'fold_deg': o['fold_deg'], 'mean_lift_n': o['mean_lift_n'],
                'upstroke_saving': 1.0 - o['upstroke_work_j'] / ref['upstroke_work_j']}
                for k, o in enumerate(found['orbits'])]
        out.append({**t, 'orbits_with_uniform_stiffness': per_orbit, 'tip_paths_m': paths,
                    'fold_vs_frequency': {
                        'frequency_hz': list(sweep_freqs),
                        'fold_deg': [r['fold_deg'] if r['valid'] else None for r in fold]},
                    'with_uniform_stiffness': score(uniform, results, floor)})
    return out


def write_plots(data: dict[str, Any], out_dir: str) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    done = [t for t in data['trials'] if t['state'] == 'complete']
    ok = [t for t in done if t['feasible']]
    bad = [t for t in done if not t['feasible']]
    front = sorted([t for t in ok if t['pareto']], key=lambda t: t['upstroke_saving'])
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.scatter([100 * t['upstroke_saving'] for t in bad], [1e3 * t['mean_lift_n'] for t in bad],
               s=8, marker='x', color='0.7', label='loses downstroke lift (infeasible)')
    ax.scatter([100 * t['upstroke_saving'] for t in ok], [1e3 * t['mean_lift_n'] for t in ok],
               s=10, c=[t['generation'] for t in ok], cmap='viridis',
               label='feasible designs (colour: generation)')
    ax.plot([100 * t['upstroke_saving'] for t in front], [1e3 * t['mean_lift_n'] for t in front],
            'r.-', label='Pareto front')
    base = data['table1']
    if base:
        ax.plot(100 * base['upstroke_saving'], 1e3 * base['mean_lift_n'], 'k*', ms=12,
                label='Table I')
    for b in data['best']:
        ax.annotate(b['name'], (100 * b['upstroke_saving'], 1e3 * b['mean_lift_n']), fontsize=7)
    if ok:   # frame the feasible designs; say how many infeasible ones lie outside
        xs = [100 * t['upstroke_saving'] for t in ok] + [100 * base['upstroke_saving']]
        ys = [1e3 * t['mean_lift_n'] for t in ok] + [1e3 * base['mean_lift_n']]
        mx = 0.15 * (max(xs) - min(xs)) + 1e-3
        my = 0.15 * (max(ys) - min(ys)) + 1e-3
        ax.set_xlim(min(xs) - mx, max(xs) + mx)
        ax.set_ylim(min(ys) - my, max(ys) + my)
        x0, x1, y0, y1 = min(xs) - mx, max(xs) + mx, min(ys) - my, max(ys) + my
        out = sum(1 for t in bad if not (x0 <= 100 * t['upstroke_saving'] <= x1
                                         and y0 <= 1e3 * t['mean_lift_n'] <= y1))
        if out:
            ax.text(0.02, 0.02, f'{out} infeasible designs outside the frame',
                    transform=ax.transAxes, fontsize=7)
    fr = ', '.join(f'{f:g}' for f in data['frequencies_hz'])
    ax.set_xlabel(f'mean upstroke saving vs held extended at {fr} Hz [%]')
    ax.set_ylabel(f'mean lift at {fr} Hz [mN]')
    ax.set_title(f"NSGA-II, {data['population']} x {data['generations']} designs, "
                 f"seed {data['seed']}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    paths.append(os.path.join(out_dir, 'pareto.png'))
    fig.tight_layout()
    save_figure(fig, paths[-1])

    n = max(1, len(data['best']))
    fig, axs = plt.subplots(1, n, figsize=(3.6 * n, 4.5), squeeze=False)
    for ax, b in zip(axs[0], data['best']):
        for f, tip in b['tip_paths_m'].items():
            tip = np.array(tip)
            ax.plot(1e3 * tip[:, 1], 1e3 * tip[:, 2], lw=1, label=f'{f} Hz')
        ax.set_aspect('equal')
        ax.set_xlabel('y [mm]')
        ax.set_ylabel('z [mm]')
        ax.set_title(b['name'], fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    paths.append(os.path.join(out_dir, 'best_tip_paths.png'))
    fig.tight_layout()
    save_figure(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(7, 4))
    for b in data['best']:
        fv = b['fold_vs_frequency']
        ax.plot(fv['frequency_hz'], [np.nan if x is None else x for x in fv['fold_deg']],
                'o-', ms=3, label=b['name'])
    if data.get('table1_fold_vs_frequency'):
        fv = data['table1_fold_vs_frequency']
        ax.plot(fv['frequency_hz'], [np.nan if x is None else x for x in fv['fold_deg']],
                'k--', label='Table I')
    ax.set_xlabel('flapping frequency [Hz]')
    ax.set_ylabel('fold: range of q2 [deg]')
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    paths.append(os.path.join(out_dir, 'best_fold_vs_frequency.png'))
    fig.tight_layout()
    save_figure(fig, paths[-1])
    return paths


def explore(base_path: str | None, evaluator: distributed.Evaluator, freqs: Sequence[float],
            population: int = 24, generations: int = 10, seed: int = 0, steps: int = 200,
            settle: int = 30, n_best: int = 3, uniform: bool = False,
            sweep_freqs: Sequence[float] = tuple(np.round(np.linspace(0.5, 6, 12), 6))
            ) -> dict[str, Any]:
    """explore.json's content (see the module docstring)."""
    raw = load_raw(base_path)
    t1_design = {'k_n_per_m': float(raw['k_n_per_m']), 'l0_m': float(raw['l0_m']),
                 'chord_weighting': 0.0, 'x_lr_fraction': float(raw['x_lr_fraction']),
                 'x_lt_fraction': float(raw['x_lt_fraction'])}
    p0 = design_params(base_path, t1_design)     # the same numbers as a trial's
    t1_wings = design_wings(p0, 0.0, freqs, steps, settle, 'table1')
    t1_sweep = design_wings(p0, 0.0, sweep_freqs, steps, settle, 'table1|sweep')
    res = evaluator.run(t1_wings + t1_sweep, desc='Table I')
    table1 = score(t1_wings, res)
    if table1 is None:
        raise RuntimeError('the base design does not settle at the objective frequencies '
                           f'{list(freqs)}: no lift reference')
    floor = table1['downstroke_lift_impulse_per_frequency_n_s']
    trials = search(base_path, evaluator, freqs, population, generations, seed, steps, settle,
                    floor, uniform, t1_design)
    t1_fold = [efficiency.figures(res[w.key]) for w in t1_sweep[0::2]]
    front = [t for t in trials if t['pareto'] and t['state'] == 'complete' and t['feasible']]
    best = follow_up(base_path, choose(front, n_best), evaluator, freqs, sweep_freqs, steps,
                     settle, floor)
    for i, b in enumerate(best):
        b['name'] = f'design_{i + 1}_trial_{b["number"]}'
    return {
        'frequencies_hz': list(freqs), 'objectives': list(OBJECTIVES),
        'design_space': {k: {'low': lo, 'high': hi, 'log': log}
                         for k, (lo, hi, log) in SPACE.items()},
        'uniform_stiffness': uniform, 'sampler': 'optuna NSGAIISampler', 'population': population,
        'generations': generations, 'seed': seed, 'steps_per_cycle': steps,
        'settle_cycles': settle, 'table1': table1, 'table1_design': t1_design,
        'table1_fold_vs_frequency': {'frequency_hz': list(sweep_freqs),
                                     'fold_deg': [r['fold_deg'] if r['valid'] else None
                                                  for r in t1_fold]},
        'min_downstroke_lift_kept': MIN_DOWNSTROKE_LIFT,
        'trials': trials, 'pareto_front': [t['number'] for t in front], 'best': best,
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-explore', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='batwing_explore', help='output directory')
    ap.add_argument('--params', default=None, help='base wing parameter YAML (default: Table I)')
    ap.add_argument('--freqs', default='1.5,2.5',
                    help='objective frequencies [Hz], comma-separated (low and moderate)')
    ap.add_argument('--population', type=int, default=24, help='designs per generation')
    ap.add_argument('--generations', type=int, default=10, help='generations')
    ap.add_argument('--seed', type=int, default=0, help='sampler seed')
    ap.add_argument('--best', type=int, default=3, help='Pareto designs written out')
    ap.add_argument('--steps', type=int, default=200, help='RK4 steps per cycle')
    ap.add_argument('--settle', type=int, default=30, help='cycles before the measured one')
    ap.add_argument('--uniform-stiffness', action='store_true',
                    help='keep the stiffness uniform along the chord (chord_weighting 0): '
                         'every design is then exactly what sim_node runs from its YAML')
    distributed.add_cli_arguments(ap)
    args = ap.parse_args(argv)
    try:
        freqs = [float(x) for x in args.freqs.split(',') if x.strip()]
    except ValueError:
        ap.error(f'--freqs {args.freqs!r}: expected comma-separated numbers')
    if not freqs or any(not (math.isfinite(f) and f > 0) for f in freqs):
        ap.error(f'--freqs {args.freqs!r}: need frequencies > 0')
    if args.population < 2 or args.generations < 1 or args.best < 1:
        ap.error(f'need --population >= 2, --generations >= 1, --best >= 1 (got '
                 f'{args.population}, {args.generations}, {args.best})')
    if args.steps < 8 or args.steps % 2 or args.settle < 0:
        ap.error(f'need an even --steps >= 8 and --settle >= 0 (got {args.steps}, '
                 f'{args.settle})')
    try:
        load_params(args.params)
    except ParamsError as exc:
        print(f'batwing-explore: {exc}', file=sys.stderr)
        return 2
    os.makedirs(os.path.join(args.out, 'designs'), exist_ok=True)
    results = args.results or os.path.join(args.out, 'results.jsonl')
    with distributed.Evaluator(results, args.scheduler, args.workers, args.batch) as ev:
        data = explore(args.params, ev, freqs, args.population, args.generations, args.seed,
                       args.steps, args.settle, args.best, args.uniform_stiffness)
        data['dask_dashboard'] = ev.dashboard_link
    for b in data['best']:
        path = os.path.join(args.out, 'designs', f"{b['name']}.yaml")
        head = (f"batwing-explore design {b['name']} (seed {args.seed}): mean upstroke saving "
                f"{100 * b['upstroke_saving']:+.2f} %, mean lift {1e3 * b['mean_lift_n']:+.3f} "
                f"mN at {args.freqs} Hz.\nsim_node --ros-args -p params_file:={path}")
        with open(path, 'w', encoding='utf-8') as fh:
            fh.write(design_yaml(args.params, b['design'], head))
        b['yaml'] = path
    with open(os.path.join(args.out, 'explore.json'), 'w', encoding='utf-8') as fh:
        json.dump(data, fh, indent=1)
    pngs = write_plots(data, args.out)
    for path in [os.path.join(args.out, 'explore.json')] + pngs + [b['yaml'] for b in
                                                                   data['best']]:
        print(path)
    print(json.dumps({'trials': len(data['trials']), 'pareto': len(data['pareto_front']),
                      'best': [{k: b[k] for k in ('name', 'upstroke_saving', 'mean_lift_n',
                                                  'design')} for b in data['best']],
                      'table1': {k: data['table1'][k] for k in OBJECTIVES}
                      if data['table1'] else None}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
