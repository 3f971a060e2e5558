"""Compare readings of Table I: which show what the paper reports (MODEL.md, default reading).

For each reading (a set of parameter overrides on config/table1.yaml) at the paper's 2.5 Hz:
the periodic orbit (Newton shooting), its Floquet multipliers, the fold (range of q2), the
hand-tip path's self-crossings in the y-z plane, and what a wing started at rest does over 20
cycles; then the flapping frequencies at which the tip path is an 8. Then, for the default
reading, the damping c_v over which the 8 exists at 2.5 Hz.

    python -m batwing_sim.readings [--freqs 2.0,2.25,...] [--damping 1e-3,2e-3,...]

Prints a markdown table per study and one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Sequence

import numpy as np

from batwing_sim import integrate, report, twin
from batwing_sim.params import WingParams, load_params

READINGS: dict[str, dict[str, Any]] = {
    'printed (c_v 0, no gyroscopic term)': {'c_v_n_m_s': 0.0},
    'c_v 0, gyroscopic term': {'c_v_n_m_s': 0.0, 'gyroscopic': True},
    'default': {},
    'default + gyroscopic term': {'gyroscopic': True},
    'default, printed chords': {'chord_scale': 1.0},
    'default, no membrane': {'membrane': False},
}


def _with_frequency(overrides: dict[str, Any], frequency_hz: float | None) -> dict[str, Any]:
    ov = dict(overrides)
    if frequency_hz is not None:
        ov['omega_rad_s'] = 2 * math.pi * frequency_hz
    return ov


def cycles_from_rest(p: WingParams, n_cycles: int) -> tuple[integrate.Trajectory, int]:
    """n_cycles of the cosine drive from rest in the static equilibrium (as sim_node starts),
    at the largest step <= the default dt that divides the period; and the steps per cycle."""
    u0 = twin.static_equilibrium(p, integrate.cosine_path_fn(p)(0.0)[0])
    period = 2 * math.pi / p.omega_rad_s
    per = math.ceil(period / twin.DEFAULT_DT_S - 1e-9)
    return integrate.rk4_cosine(p, u0, 0.0, n_cycles * period, period / per), per


def cycle_change(q: np.ndarray, per: int, k: int) -> float:
    """Largest joint-angle difference between cycle k and cycle k - 1 (0: periodic)."""
    return float(np.max(np.abs(q[k * per:(k + 1) * per + 1] - q[(k - 1) * per:k * per + 1])))


def from_rest(overrides: dict[str, Any], cycles: int = 20,
              frequency_hz: float | None = None) -> dict[str, Any]:
    """Start at rest in the static equilibrium (as sim_node does); how far it winds up, how
    much its last cycle still differs from the one before (0: settled), and its end state."""
    p = load_params(overrides=_with_frequency(overrides, frequency_hz))
    tr, per = cycles_from_rest(p, cycles)
    q = tr.q
    return {'max_abs_q2_deg': float(np.degrees(np.max(np.abs(q[:, 1])))),
            'last_cycle_change_rad': cycle_change(q, per, cycles - 1),
            'end_state': (float(q[cycles * per, 1]), float(tr.qd[cycles * per, 1]))}


def at_frequency(overrides: dict[str, Any], frequency_hz: float | None = None) -> dict[str, Any]:
    """The periodic orbit's figures (report.simulate) at one frequency, and what a wing started
    at rest does (``from_rest``, without its end state); Newton shooting starts
    from where a wing started at rest is after 20 cycles when it has settled (the orbit the
    twin reaches), from the outstretched wing at rest otherwise."""
    ov = _with_frequency(overrides, frequency_hz)
    rest = from_rest(ov)
    guess = rest['end_state'] if rest['last_cycle_change_rad'] < 1e-3 else (0.0, 0.0)
    run = report.simulate(overrides=ov, orbit_guess=guess)
    f = run['figures']
    out = {'periodic_orbit': f['start_on_periodic_orbit'], 'q2_range_deg': f['joint_range_deg'][1],
           'crossings': f['tip_path_self_crossings'], 'eight': f['tip_path_is_figure_eight']}
    if f['start_on_periodic_orbit']:
        mult = integrate.floquet_multipliers(run['params'], f['initial_q2_rad'],
                                             f['initial_q2_dot_rad_s'])
        out['floquet_moduli'] = [round(float(m), 3) for m in np.abs(mult)]
    out['from_rest'] = {k: v for k, v in rest.items() if k != 'end_state'}
    return out


def _stability(mods: Sequence[float] | None) -> str:
    if mods is None:
        return 'no orbit found'
    if max(mods) > 1.0 + 1e-3:
        return f'saddle ({max(mods):.2f})'
    if max(mods) > 1.0 - 1e-3:
        return 'elliptic (no attractor)'
    return f'attractor ({", ".join(f"{m:.2f}" for m in mods)})'


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m batwing_sim.readings',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--freqs', default='2.0,2.25,2.4,2.5,2.75,3.0,3.25,3.5,3.75,4.0',
                    help='flapping frequencies [Hz] for the band of the 8')
    ap.add_argument('--damping', default='1.0e-3,1.1e-3,1.5e-3,2.0e-3,2.4e-3,2.5e-3,3.0e-3',
                    help='c_v values [N m s/rad] for the damping window of the 8 at 2.5 Hz')
    args = ap.parse_args(argv)
    freqs = [float(x) for x in args.freqs.split(',')]
    damping = [float(x) for x in args.damping.split(',')]
    results: dict[str, Any] = {'readings': {}, 'damping_window': {}}
    print('| reading | 2.5 Hz orbit | q2 range | 8 at 2.5 Hz | from rest, 20 cycles | 8 at [Hz] |')
    print('|---|---|---|---|---|---|')
    for name, ov in READINGS.items():
        base = at_frequency(ov)
        rest = base['from_rest']
        band = [f for f in freqs if at_frequency(ov, f)['eight']]
        results['readings'][name] = {'overrides': ov, **base, 'eight_hz': band}
        settled = ('settles' if rest['last_cycle_change_rad'] < 1e-3
                   else f'does not settle (max |q2| {rest["max_abs_q2_deg"]:.0f} deg)')
        print(f'| {name} | {_stability(base.get("floquet_moduli"))} | '
              f'{base["q2_range_deg"]:.1f} deg | {"yes" if base["eight"] else "no"} | '
              f'{settled} | {", ".join(f"{f:g}" for f in band) or "none"} |', flush=True)
    print()
    print('| c_v [N m s/rad] | q2 range | 8 at 2.5 Hz |')
    print('|---|---|---|')
    for cv in damping:
        r = at_frequency({'c_v_n_m_s': cv})
        results['damping_window'][f'{cv:g}'] = r
        print(f'| {cv:g} | {r["q2_range_deg"]:.2f} deg | {"yes" if r["eight"] else "no"} |',
              flush=True)
    print(json.dumps(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
