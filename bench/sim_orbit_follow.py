"""The measured twin's orbit follower (issue #22 §2): its cost on the sample path and how fast
the twin reaches the rig's orbit, against the twin without it, in one run.

A virtual rig whose truth is the model on the orbit a start from rest does NOT reach
(orbits.orbits at ``--frequency``, default 3.5 Hz at the default c_v), its currents with a gain
1.12, offset 0.03 A, a 2-sample delay and 0.05 A noise, its crank angle in the wire's 16-bit
quantum, fed at ``--rate`` (500 Hz) paced by the clock (a sleep between samples, as the node's
rig thread waits for its next sample) to two measured twins in turn: ``off`` (the baseline,
``follow=None``) and ``follow`` (``FollowConfig()``: the search in its background thread).
Per sample the wall time of ``MeasuredTwin.step``; the follower's search time, waits, the
cycle at which the rig counted as settled and the cycle of the move.

Prints one JSON object as its last line: ``<variant>_step_ms_p50/p99/p999/max``,
``search_s``, ``search_waits``, ``moves``, ``settled_cycle``, ``moved_cycle``,
``cycles_settled_to_move``, ``seconds_to_move``.

    source scripts/env.sh && python bench/sim_orbit_follow.py [--seconds 10] [--frequency 3.5]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

TWO_PI = 2.0 * math.pi


def rig_truth(p, f_hz: float, u0: float, ud0: float, seconds: float, rate_hz: float):
    from batwing_sim import motor
    from batwing_sim.crank import CrankWing, RigSample
    rng = np.random.default_rng(0)
    w = TWO_PI * f_hz
    wing = CrankWing(p)
    wing.u, wing.ud = u0, ud0
    n = int(seconds * rate_hz)
    cur = np.empty((n, 2))
    phases = np.empty(n)
    for k in range(n):
        th = w * k / rate_hz
        sol = wing.solution(th, w, 0.0)
        c = motor.currents(p.motor, float(sol[3][0]), p.amplitude_rad * math.sin(th), w,
                           float(sol[1][0]))
        cur[k] = c.upstroke_a, c.downstroke_a
        phases[k] = (round((th % TWO_PI) / TWO_PI * 65536) % 65536) * (TWO_PI / 65536)
        wing.advance(th, w, 0.0, 1.0 / rate_hz)
    cur = np.roll(cur, 2, axis=0) * 1.12 + 0.03 + 0.05 * rng.standard_normal((n, 2))
    return [RigSample(int(round(k / rate_hz * 1e9)), k, float(phases[k]), k / rate_hz,
                      float(cur[k, 0]), float(cur[k, 1])) for k in range(n)]


def run(p, samples, rate_hz: float, follow) -> tuple[np.ndarray, object]:
    from batwing_sim.crank import MeasuredTwin
    twin = MeasuredTwin(p, follow=follow)
    lat = np.empty(len(samples))
    t0 = time.perf_counter()
    for k, rs in enumerate(samples):
        d = t0 + k / rate_hz - time.perf_counter()
        if d > 0:
            time.sleep(d)
        a = time.perf_counter()
        twin.step(rs)
        lat[k] = time.perf_counter() - a
    twin.close()
    return lat * 1e3, twin


def main() -> None:
    from batwing_sim import orbits
    from batwing_sim.orbit_follow import FollowConfig
    from batwing_sim.params import load_params
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--frequency', type=float, default=3.5)
    ap.add_argument('--damping', type=float, default=-1.0, help='c_v (< 0: Table I)')
    ap.add_argument('--rate', type=float, default=500.0)
    a = ap.parse_args()
    p = load_params(None)
    if a.damping >= 0.0:
        p = p.with_(c_v_n_m_s=a.damping)
    found = orbits.orbits(p, a.frequency, n_u=10, n_ud=10)
    if len(found['orbits']) < 2:
        raise SystemExit(f'{a.frequency} Hz: {len(found["orbits"])} orbit(s), nothing to follow')
    other = found['orbits'][1 - found['rest']]
    samples = rig_truth(p, a.frequency, other['u0_rad'], other['ud0_rad_s'], a.seconds, a.rate)
    out: dict = {'frequency_hz': a.frequency, 'c_v_n_m_s': p.c_v_n_m_s, 'rate_hz': a.rate,
                 'seconds': a.seconds}
    for name, follow in (('off', None), ('follow', FollowConfig())):
        lat, twin = run(p, samples, a.rate, follow)
        for q, v in (('p50', 50), ('p99', 99), ('p999', 99.9)):
            out[f'{name}_step_ms_{q}'] = round(float(np.percentile(lat, v)), 4)
        out[f'{name}_step_ms_max'] = round(float(lat.max()), 3)
        if twin.follower is not None:
            st = twin.follower.state
            out.update({'search_s': round(st.search_s, 3), 'search_waits': st.waits,
                        'moves': st.moves, 'settled_cycle': st.settled_cycle,
                        'moved_cycle': st.moved_cycle,
                        'cycles_settled_to_move': st.moved_cycle - st.settled_cycle,
                        'seconds_to_move': round(st.moved_cycle / a.frequency, 2)})
    print(json.dumps(out))


if __name__ == '__main__':
    main()
