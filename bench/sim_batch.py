"""Many wings at once: wing-seconds simulated per wall second on this machine's cores.

A batch of wings (Table I with the flapping frequency spread over 2-3.5 Hz and the stiffness
over +-10 %, a parameter study) integrated by ``fast.cosine_batch`` (numba, parallel over
wings) at the default dt, against the same wings one after the other on one thread
(``fast.cosine_run``) in the same run. Prints one JSON object as its last line.

    source scripts/env.sh && python bench/sim_batch.py [--wings 256 --sim-s 4]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from batwing_sim import fast, twin
from batwing_sim.params import load_params


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--wings', type=int, default=256)
    ap.add_argument('--sim-s', type=float, default=4.0, help='simulated seconds per wing')
    args = ap.parse_args()
    import numba
    p = load_params()
    fast.warm_up()
    n = args.wings
    rng = np.random.default_rng(0)
    Pm = np.tile(p.vector(), (n, 1))
    kw = list(__import__('batwing_sim.params', fromlist=['VECTOR_FIELDS']).VECTOR_FIELDS)
    Pm[:, kw.index('kw')] *= rng.uniform(0.9, 1.1, n)
    omega = 2 * np.pi * np.linspace(2.0, 3.5, n)
    A = np.full(n, p.amplitude_rad)
    qm = np.full(n, p.q1_mean_rad)
    u0 = np.full(n, 0.0595)
    ud0 = np.zeros(n)
    dt = twin.DEFAULT_DT_S
    steps = int(round(args.sim_s / dt))
    fast.cosine_batch(Pm[:2].copy(), A[:2], omega[:2], qm[:2], u0[:2], ud0[:2], dt, 4, 4)
    best_par = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        us, _ = fast.cosine_batch(Pm, A, omega, qm, u0, ud0, dt, steps, steps)
        best_par = max(best_par, n * args.sim_s / (time.perf_counter() - t0))
    t0 = time.perf_counter()
    m = max(8, n // 8)
    for j in range(m):
        fast.cosine_run(Pm[j], A[j], omega[j], qm[j], u0[j], ud0[j], 0.0, dt, steps, steps)
    serial = m * args.sim_s / (time.perf_counter() - t0)
    out = {
        'bench': 'sim_batch', 'wings': n, 'sim_s_per_wing': args.sim_s, 'dt_s': dt,
        'threads': numba.get_num_threads(), 'cpus': len(os.sched_getaffinity(0)),
        'wing_s_per_wall_s_parallel': round(best_par, 1),
        'wing_s_per_wall_s_serial_one_thread': round(serial, 1),
        'ratio_parallel_over_serial': round(best_par / serial, 2),
        'target_wing_s_per_wall_s': 2000.0, 'meets_target': bool(best_par >= 2000.0),
        'finite': bool(np.all(np.isfinite(us))),
    }
    out['load_average_1min'] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == '__main__':
    main()
