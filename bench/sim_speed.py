"""Twin speed, one wing, one core: simulated seconds per wall second (Table I, RK4).

Fast path (numba, RK4 on the free coordinate q2) at the default dt and at dt = 1e-4 s, against
the same equations evaluated with plain numpy (full-state RK4 with the 7x7 KKT solve of eq. 3
at every stage and the constraint projection, ``integrate.rk4_full``) in the same run.
Prints one JSON object as its last line.

    source scripts/env.sh && python bench/sim_speed.py [--sim-s 200]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from batwing_sim import fast, integrate, twin
from batwing_sim.params import load_params


def _rate(fn, sim_s: float, min_wall_s: float = 0.5) -> float:
    """Best of three: simulated seconds per wall second."""
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        reps = 0
        while True:
            fn()
            reps += 1
            el = time.perf_counter() - t0
            if el >= min_wall_s:
                break
        best = max(best, reps * sim_s / el)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--sim-s', type=float, default=40.0, help='simulated span per fast run [s]')
    ap.add_argument('--numpy-sim-s', type=float, default=0.4, help='span per numpy run [s]')
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})   # one core
    except (AttributeError, OSError):
        pass
    p = load_params()
    u0, ud0 = integrate.periodic_orbit(p)
    fast.warm_up()
    dt = twin.DEFAULT_DT_S
    pv = p.vector()

    def run_fast(h: float, span: float):
        n = int(round(span / h))
        return lambda: fast.cosine_run(pv, p.amplitude_rad, p.omega_rad_s, p.q1_mean_rad,
                                       u0, ud0, 0.0, h, n, n)

    path = integrate.cosine_path_fn(p)
    brk = integrate.cosine_breaks(p)
    from batwing_sim import model
    q0, qd0 = model.on_manifold(p, u0, ud0, path(0.0))

    def run_numpy(h: float, span: float):
        return lambda: integrate.rk4_full(p, q0, qd0, 0.0, span, h, path, brk,
                                          record_every=10 ** 9)

    fast_dt = _rate(run_fast(dt, args.sim_s), args.sim_s)
    fast_fine = _rate(run_fast(1e-4, args.sim_s / 10), args.sim_s / 10)
    numpy_dt = _rate(run_numpy(dt, args.numpy_sim_s), args.numpy_sim_s, 1.0)
    numpy_fine = _rate(run_numpy(1e-4, args.numpy_sim_s / 10), args.numpy_sim_s / 10, 1.0)
    # the twin's own path (Python loop around the compiled step, as sim_node uses it)
    tw = twin.Twin(p, u0=u0, ud0=ud0)
    tw.command(True, p.frequency_hz, 0.0, 0.0)
    t0 = time.perf_counter()
    tw.advance_to(4.0)
    twin_rate = 4.0 / (time.perf_counter() - t0)
    out = {
        'bench': 'sim_speed', 'default_dt_s': dt, 'cores': 1,
        'fast_realtime_x_default_dt': round(fast_dt, 1),
        'fast_realtime_x_dt_1e-4': round(fast_fine, 1),
        'numpy_realtime_x_default_dt': round(numpy_dt, 2),
        'numpy_realtime_x_dt_1e-4': round(numpy_fine, 3),
        'twin_advance_realtime_x_default_dt': round(twin_rate, 1),
        'ratio_fast_over_numpy_default_dt': round(fast_dt / numpy_dt, 1),
        'ratio_fast_over_numpy_dt_1e-4': round(fast_fine / numpy_fine, 1),
        'target_realtime_x': 1000.0, 'meets_target': bool(fast_dt >= 1000.0),
        'steps_per_s_fast_default_dt': round(fast_dt / dt),
    }
    _ = np
    out['load_average_1min'] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == '__main__':
    main()
