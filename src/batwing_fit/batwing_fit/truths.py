"""Virtual-rig truths drawn over plausible ranges, and how well a fit recovers them.

The ranges (issue #22 section 4) and the tolerances of the fit tests (README.md, "What the
fit recovers"); :func:`run_truth` simulates a flap profile on one truth with the plant
library (no ROS) and fits it. Used by ``bench/fit_truths.py`` (20 truths, Dask) and the unit
test (2 truths).
"""

from __future__ import annotations

import math
import random
import time
from typing import Any

NOMINAL_C_V = 2.0e-3
NOMINAL_K_T = 2.3e-3
RANGES = {
    'c_v_n_m_s': ('log', 0.5 * NOMINAL_C_V, 2.0 * NOMINAL_C_V),
    'motor.efficiency': ('uniform', 0.4, 0.8),
    'motor.torque_constant_n_m_per_a': ('uniform', 0.8 * NOMINAL_K_T, 1.2 * NOMINAL_K_T),
    'motor.no_load_current_a': ('uniform', 0.05, 0.3),
    'motor.stroke_share': ('uniform', 0.5, 0.8),
    'sensor.offset_up_a': ('uniform', -0.054, 0.054),
    'sensor.offset_down_a': ('uniform', -0.054, 0.054),
    'sensor.gain_up': ('uniform', 0.985, 1.015),
    'sensor.gain_down': ('uniform', 0.985, 1.015),
}
#: name -> (kind, tolerance): 'rel' relative, 'abs' absolute
TOLERANCES = {
    'c_v_n_m_s': ('rel', 0.15),
    'motor.efficiency': ('rel', 0.05),
    'motor.torque_constant_n_m_per_a': ('rel', 0.05),
    'eta*K_t': ('rel', 0.03),
    'motor.no_load_current_a': ('rel', 0.10),
    'motor.stroke_share': ('abs', 0.02),
    'motor.resistance_ohm': ('rel', 0.10),
}

def draw(n: int, seed: int) -> list[dict[str, float]]:
    """n truths over RANGES (reproducible from the seed)."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        t = {}
        for name, (kind, lo, hi) in RANGES.items():
            if kind == 'log':
                t[name] = math.exp(rng.uniform(math.log(lo), math.log(hi)))
            else:
                t[name] = rng.uniform(lo, hi)
        out.append(t)
    return out


def expected(truth: dict[str, float], freqs: list[float]) -> dict[str, float]:
    """What the fit should find for a truth: the plant's own values and eta*K_t. The twin's
    current model has the gearbox's loss (batwing_fit.twin_model.RIG_DEFAULTS, the lab's
    values = plant.yaml's), so the fitted I_0 is the motor's own no-load current (``freqs``:
    kept for the callers; no equivalent current depends on them any more)."""
    from batwing_rig import truth as truthlib
    cfg = truthlib.load_plant(sets=sets_of(truth))
    m = cfg.motor
    return {'c_v_n_m_s': dict(cfg.wing_overrides)['c_v_n_m_s'],
            'motor.efficiency': m.efficiency,
            'motor.torque_constant_n_m_per_a': m.torque_constant_n_m_per_a,
            'eta*K_t': m.efficiency * m.torque_constant_n_m_per_a,
            'motor.no_load_current_a': m.no_load_current_a,
            'motor.stroke_share': m.stroke_share,
            'motor.resistance_ohm': m.resistance_ohm}


def sets_of(truth: dict[str, float]) -> list[str]:
    return [f'{k}={v!r}' for k, v in truth.items()]


def errors(values: dict[str, float], want: dict[str, float]) -> dict[str, float]:
    """Signed recovery error per parameter: relative (fraction) or absolute (share)."""
    got = dict(values)
    if 'motor.efficiency' in got and 'motor.torque_constant_n_m_per_a' in got:
        got['eta*K_t'] = got['motor.efficiency'] * got['motor.torque_constant_n_m_per_a']
    out = {}
    for name, (kind, _tol) in TOLERANCES.items():
        if name not in got or got[name] is None:
            out[name] = math.nan
        elif kind == 'rel':
            out[name] = got[name] / want[name] - 1.0
        else:
            out[name] = got[name] - want[name]
    return out


def run_truth(index: int, truth: dict[str, float], seed: int,
              profile: str, choose_orbits: bool = True) -> dict[str, Any]:
    """Simulate the identification run on this truth and fit it (one task; ``choose_orbits``
    False: every window on the dwell path's run, the fit before issue #22's orbit choice)."""
    from batwing_fit import fit, record
    t0, c0 = time.perf_counter(), time.process_time()
    out: dict[str, Any] = {'index': index, 'truth': truth}
    try:
        cmds, length = record.profile_commands(profile)
        rec = record.simulate(cmds, length, plant_sets=sets_of(truth), seed=seed + index)
        t_sim = time.perf_counter() - t0
        res = fit.fit(rec, choose_orbits=choose_orbits)
        freqs = [w['frequency_hz'] for w in res.per_window]
        want = expected(truth, freqs)
        err = errors({n: res.values[n] for n in res.names}, want)
        ok = {n: (abs(e) <= TOLERANCES[n][1]) for n, e in err.items()}
        corr = res.correlation_matrix['matrix']
        k = len(corr) - 1        # the time offset last: pairs of model parameters only
        max_r = max([abs(corr[i][j]) for i in range(k) for j in range(i + 1, k)] or [0.0])
        me = res.model_error
        out.update(errors=err, ok=ok, passed=all(ok.values()) and res.verdict == 'ok',
                   held_out_ratio=me.get('held_out', {}).get('ratio'),
                   geometry_explained=me.get('geometry', {}).get('explained_share'),
                   verdict=res.verdict, reasons=res.reasons, max_abs_r=max_r,
                   condition_number=res.condition_number,
                   not_identifiable=list(res.not_identifiable), frequencies_hz=freqs,
                   residual_rms_a=res.residual_fitted_a, rig_events=rec.rig_events,
                   time_offset_ms=res.time_offset_s * 1e3, simulate_s=t_sim,
                   off_path_hz=res.orbit_choice.get('off_path_hz', []),
                   orbit_refits=res.orbit_choice.get('refits', 0))
    except Exception as exc:  # noqa: BLE001 - a failure is a result of the bench
        out.update(passed=False, failure=f'{type(exc).__name__}: {exc}')
    out['wall_s'] = time.perf_counter() - t0
    out['cpu_s'] = time.process_time() - c0
    return out
