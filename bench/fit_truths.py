"""Held-out truths at scale: batwing-fit against N virtual-rig truths drawn at random.

Each truth is drawn over the stated plausible ranges (:data:`RANGES`; issue #22 section 4):

    c_v                0.5-2x the twin's nominal (log-uniform)   1e-3 .. 4e-3 N m s/rad
    motor.efficiency   0.4-0.8 (uniform)
    K_t                nominal +-20 % (uniform)                  1.84e-3 .. 2.76e-3 N m/A
    no-load current    0.05-0.3 A (uniform)
    stroke share       0.5-0.8 (uniform)
    sensor offsets     +-0.054 A each (ACS712 zero error, plant.yaml's +0.06 / -0.04 A scale)
    sensor gains       1 +-1.5 % each (ACS712 sensitivity, plant.yaml's 1.012 / 0.99)

everything else as in the virtual rig's plant.yaml (gearbox losses, RC, delay, noise, supply
sag, end stops). For each truth the identification run (the installed profile,
batwing_bringup config/profiles/identification.yaml) is simulated with the plant library
(:func:`batwing_fit.record.simulate`, no ROS) and fitted with the default parameter set
(:func:`batwing_fit.fit.fit`). A parameter is recovered when it is within the tolerance of
the fit tests (src/batwing_fit/README.md): c_v 15 %, efficiency and K_t 5 % each (product
3 %), no-load current 10 % of the rig's *equivalent* no-load current, stroke share +-0.02.

Prints a table of the recovery error per parameter and truth, then one JSON object (last
line): per truth the errors, pass/fail, max |r| and the condition number of the correlation
matrix, wall and CPU time; the totals.

    python bench/fit_truths.py --n 20 [--seed S] [--workers N | --scheduler ADDR]

``--scheduler tcp://host:8786`` runs the truths on that Dask cluster; ``--workers N`` on a
local one of N single-threaded processes; neither: one after another in this process.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
import time
from typing import Any

from batwing_fit.truths import RANGES, TOLERANCES, draw, run_truth  # noqa: E402

SHORT = {'c_v_n_m_s': 'c_v', 'motor.efficiency': 'eta',
         'motor.torque_constant_n_m_per_a': 'K_t', 'eta*K_t': 'eta*K_t',
         'motor.no_load_current_a': 'I_0', 'motor.stroke_share': 'share',
         'motor.resistance_ohm': 'R'}
PROFILE = Path(__file__).resolve().parents[1] / 'src' / 'batwing_bringup' / 'config' / \
    'profiles' / 'identification.yaml'


def _fmt(name: str, e: float) -> str:
    if not math.isfinite(e):
        return '   --  '
    kind, tol = TOLERANCES[name]
    mark = ' ' if abs(e) <= tol else '*'
    return f'{e * 100:+6.1f}{mark}' if kind == 'rel' else f'{e:+6.3f}{mark}'


def table(results: list[dict[str, Any]]) -> str:
    head = ' # ' + ''.join(f'{SHORT[n]:>8}' for n in TOLERANCES) + \
        '   max|r|   cond  ho/fit  geom  verdict'
    lines = [head, '   ' + ''.join(
        f'{(f"{t * 100:g} %") if k == "rel" else (f"+-{t:g}"):>8}'
        for k, t in TOLERANCES.values())]
    for r in results:
        if 'failure' in r:
            lines.append(f'{r["index"]:2d} FAILED: {r["failure"]}')
            continue
        lines.append(f'{r["index"]:2d} ' + ''.join(f'{_fmt(n, r["errors"][n]):>8}'
                                                  for n in TOLERANCES)
                     + f'   {r["max_abs_r"]:.3f} {r["condition_number"]:6.1f}  '
                     f'{r.get("held_out_ratio") or math.nan:5.2f} '
                     f'{r.get("geometry_explained") or math.nan:5.2f}  {r["verdict"]}')
    lines.append('(relative errors in %, stroke share absolute; * outside the tolerance)')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=20, help='truths drawn')
    ap.add_argument('--seed', type=int, default=22)
    ap.add_argument('--scheduler', default=None, metavar='ADDR',
                    help='Dask scheduler address (tcp://host:8786)')
    ap.add_argument('--workers', type=int, default=0,
                    help='a local Dask cluster of this many processes (0: in this process)')
    ap.add_argument('--profile', default=str(PROFILE), help='flap profile file')
    ap.add_argument('--no-orbit-choice', action='store_true',
                    help='every window on the dwell path\'s run (the fit before #22 §2 Orbits)')
    args = ap.parse_args(argv)
    truths = draw(args.n, args.seed)
    t0 = time.perf_counter()
    runner = 'serial'
    if args.scheduler or args.workers:
        from dask.distributed import Client, LocalCluster
        cluster = None
        if args.scheduler:
            client = Client(args.scheduler)
            runner = f'dask {args.scheduler}'
        else:
            cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
            runner = f'dask local {args.workers} workers'
        try:
            futs = [client.submit(run_truth, i, t, args.seed, args.profile,
                                  not args.no_orbit_choice, pure=False)
                    for i, t in enumerate(truths)]
            results = client.gather(futs)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        from batwing_sim import fast
        fast.warm_up()
        results = []
        for i, t in enumerate(truths):
            results.append(run_truth(i, t, args.seed, args.profile,
                                     not args.no_orbit_choice))
            print(f'truth {i}: {"pass" if results[-1]["passed"] else "FAIL"} '
                  f'({results[-1]["wall_s"]:.1f} s)', file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    print(table(results))
    per_param = {}
    for name in TOLERANCES:
        within = sum(1 for r in results if 'errors' in r and
                     abs(r['errors'][name]) <= TOLERANCES[name][1])
        per_param[name] = within
    summary = {
        'n': args.n, 'seed': args.seed, 'runner': runner, 'profile': args.profile,
        'orbit_choice': not args.no_orbit_choice,
        'off_path_truths': sum(1 for r in results if r.get('off_path_hz')),
        'ranges': {k: list(v) for k, v in RANGES.items()},
        'tolerances': {k: list(v) for k, v in TOLERANCES.items()},
        'within_tolerance': per_param,
        'passed': sum(1 for r in results if r['passed']),
        'failures': sum(1 for r in results if 'failure' in r),
        'max_abs_r': max((r.get('max_abs_r', 0.0) for r in results), default=0.0),
        'wall_s': wall, 'cpu_s': sum(r['cpu_s'] for r in results),
        'results': results,
    }
    print(json.dumps(summary, default=lambda x: None if isinstance(x, float) else str(x)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
