"""Wings on dask: wing-seconds per wall second in one process against 2 local workers.

The wings of an efficiency study (Table I, frequencies spread over 1-6 Hz, 200 RK4 steps per
cycle, 20 settling cycles and one measured; :mod:`batwing_sim.distributed`) evaluated

* in this process, batch after batch (``Evaluator(workers=0)``: the baseline), and
* on a LocalCluster of ``--workers`` processes (one thread each), after one warm-up task per
  worker (numba loads its cache in each process),

both through the same Evaluator (results streamed to a JSON-lines file), ``--repeat`` times
interleaved on fresh wings, the best of each taken; beside the wall-time scaling, the CPU-time
one (the one process's CPU seconds over the busiest worker's), which the machine's other load
does not move. Then the per-task
overhead: ``--tiny`` tasks of one wing with almost no integration through the cluster, wall time
per task times the workers (what a task costs beyond its wings), against the kernel time per
wing measured in-process; and the task size that keeps the overhead under 5 %. Prints one JSON
object as its last line. On a loaded machine (see load_average_1min) the figures are noisy.

    source scripts/env.sh && python bench/sim_dask.py [--wings 2048 --batch 64 --repeat 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time

import numpy as np
import psutil

from batwing_sim import distributed, fast
from batwing_sim.params import load_params
from batwing_sim.twin import static_equilibrium


def study(n: int, steps: int, settle: int, tag: str) -> tuple[list[distributed.Wing], float]:
    p = load_params()
    u0 = static_equilibrium(p, p.q1_mean_rad - p.amplitude_rad)
    freqs = np.linspace(1.0, 6.0, n)
    wings = [distributed.wing(p, float(f), f'{tag}|{i}', u0, steps=steps, settle_cycles=settle)
             for i, f in enumerate(freqs)]
    return wings, float(np.sum((settle + 1) / freqs))


def timed(ev: distributed.Evaluator, wings: list[distributed.Wing]) -> float:
    t0 = time.perf_counter()
    ev.run(wings)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--wings', type=int, default=2048)
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--batch', type=int, default=distributed.DEFAULT_BATCH)
    ap.add_argument('--steps', type=int, default=200)
    ap.add_argument('--settle', type=int, default=20)
    ap.add_argument('--tiny', type=int, default=200, help='tiny tasks for the overhead')
    ap.add_argument('--repeat', type=int, default=3, help='interleaved repeats (best taken)')
    args = ap.parse_args()
    fast.warm_up_batch()
    tmp = tempfile.mkdtemp(prefix='sim_dask_')
    wings, wing_s = study(args.wings, args.steps, args.settle, 'kernel')
    kernel = []
    for _ in range(3):
        t0 = time.perf_counter()
        distributed.evaluate_batch(wings[:args.batch])
        kernel.append((time.perf_counter() - t0) / min(args.batch, len(wings)))
    kernel_per_wing = min(kernel)
    warm = [distributed.Wing(**{**w.__dict__, 'label': f'warm{i}', 'settle_cycles': 0,
                                'steps': 8}) for i, w in enumerate(wings[:args.workers])]
    tiny = [distributed.Wing(**{**w.__dict__, 'label': f'tiny{i}', 'settle_cycles': 0,
                                'steps': 8}) for i, w in enumerate(wings[:1] * args.tiny)]
    one_s, two_s, one_cpu, two_cpu = [], [], [], []
    with distributed.Evaluator(os.path.join(tmp, 'two.jsonl'), workers=args.workers,
                               batch_size=1, progress=False, log=lambda m: None) as cl:
        procs = [psutil.Process(pid) for pid in cl.client.run(os.getpid).values()]

        def worker_cpu() -> list[float]:
            return [sum(p.cpu_times()[:2]) for p in procs]

        cl.run(warm)
        cl.batch_size = args.batch
        # interleaved, fresh wings each time (new labels: nothing is read back), best of
        # --repeat for each: the machine's other load moves both alike
        for r in range(args.repeat):
            c0 = time.process_time()
            with distributed.Evaluator(os.path.join(tmp, f'one{r}.jsonl'), workers=0,
                                       batch_size=args.batch, progress=False,
                                       log=lambda m: None) as ev:
                one_s.append(timed(ev, study(args.wings, args.steps, args.settle,
                                             f'one{r}')[0]))
            one_cpu.append(time.process_time() - c0)
            c0 = worker_cpu()
            two_s.append(timed(cl, study(args.wings, args.steps, args.settle, f'two{r}')[0]))
            two_cpu.append([b - a for a, b in zip(c0, worker_cpu())])
        cl.batch_size = 1
        t_tiny = timed(cl, tiny)
        dashboard = cl.dashboard_link
    t_one, t_two = min(one_s), min(two_s)
    rate_one = wing_s / t_one
    rate_two = wing_s / t_two
    overhead = t_tiny / args.tiny * args.workers          # s of a worker per task, beyond work
    per_task_5pct = math.ceil(overhead / (0.05 * kernel_per_wing))
    out = {
        'bench': 'sim_dask', 'wings': args.wings, 'steps_per_cycle': args.steps,
        'settle_cycles': args.settle, 'batch_wings_per_task': args.batch,
        'workers': args.workers, 'cpus': len(os.sched_getaffinity(0)),
        'wing_s_simulated': round(wing_s, 1),
        'wing_s_per_wall_s_one_process': round(rate_one, 1),
        'wing_s_per_wall_s_local_workers': round(rate_two, 1),
        'scaling': round(rate_two / rate_one, 3),
        'wall_s_one_process_runs': [round(x, 2) for x in one_s],
        'wall_s_local_workers_runs': [round(x, 2) for x in two_s],
        # load-independent: the work's CPU time in one process against the busiest worker's
        # (what the wall times would be on idle cores); equal worker shares = even balance
        'cpu_s_one_process_runs': [round(x, 2) for x in one_cpu],
        'cpu_s_per_worker_runs': [[round(x, 2) for x in c] for c in two_cpu],
        'scaling_cpu_bound': round(min(one_cpu) / min(max(c) for c in two_cpu), 3),
        'scaling_efficiency': round(rate_two / rate_one / args.workers, 3),
        'target_scaling': 1.7, 'meets_target': bool(rate_two / rate_one >= 1.7),
        'kernel_s_per_wing': round(kernel_per_wing, 6),
        'task_overhead_s': round(overhead, 6),
        'overhead_share_at_batch': round(overhead / (overhead + args.batch * kernel_per_wing), 4),
        'wings_per_task_for_overhead_below_5pct': per_task_5pct,
        'dashboard': dashboard,
        'load_average_1min': os.getloadavg()[0],
        'noisy': os.getloadavg()[0] > 0.5 * len(os.sched_getaffinity(0)),
    }
    print(json.dumps(out))


if __name__ == '__main__':
    main()
