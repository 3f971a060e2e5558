"""Which settled orbit each window is predicted on (issue #22 section 2, "Orbits").

At some frequencies and damping values the wing has two settled orbits inside the valid domain
(2.5 Hz for c_v <= 0.00135 N m s/rad, 2.75 Hz for c_v <= 0.0018, 3.5 and 6 Hz at Table I's),
with loads only 2-3 % apart. Which one the rig sits on depends on its start-up history (the
ramps between dwells); the twin's run along the dwell path (batwing_fit.twin_model: each dwell
from the previous one's orbit, no ramps) can reach the other. A fit on the wrong orbit pulls
the parameters to make up the difference.

**Candidates** (:func:`candidates`): per window, the run along the dwell path (the fit's old
and only prediction) and every orbit :meth:`TwinModel.orbits` finds at the window's frequency
(batwing_sim.orbits on a coarse start grid, Newton-refined), each run ``cycles`` periods from
its Poincare point so that all candidates are the same computation as the path's. A found
orbit the path's run ends on (within SAME_ORBIT) is the path candidate, not a second one.

**Choice** (:func:`choose`): the candidate whose predicted currents have the smallest residual
RMS against the window's measured bin means (current residuals only, the fit's time offset).
A window whose second-best candidate's residual is within AMBIGUOUS_RATIO of the best is
``ambiguous``: the data do not tell the orbits apart there.

**Held through the least squares**. Switching orbits between evaluations would make the
objective discontinuous, so the choice is made between fits, never inside one: batwing_fit.fit
chooses at the start values (after the nominal time offset) and holds each window on its
choice through the least-squares iterations (an OrbitHold: each evaluation starts from the
previous one's end on that branch, so it follows the orbit as the parameters move), then
chooses again at the fitted values (the orbits found there: new ones can appear, old ones
vanish) and refits from the fitted values if any window changed orbit, at most MAX_REFITS times.

**An orbit the start values lack.** The extra orbits exist only below some c_v (2.5 Hz:
c_v <= 0.00135), so where the start values are above it the first fit cannot choose one and
can end above it on the other branch, with a residual it cannot lower (rig on the rest orbit
at 2.5 Hz, c_v 1e-3: c_v 1.54e-3, 35 mA). Where the first fit's residual exceeds PROBE_RELATIVE
of the waveforms' variation, batwing_fit.fit._orbit_probe finds the orbits at c_v times
PROBE_CV; where a window's best orbit there is not the one its branch runs to, a second fit
starts there on the orbits chosen there, and the better of the two fits is kept (that case:
c_v 1.002e-3, 8.4 mA).

Held, not run along the path, even where the path's run is the choice: the path's run can
cross from one orbit's basin to the other's as the parameters move (at 2.5 Hz, from the
1.75 Hz orbit, between c_v 1e-3 and 1.3e-3), which is a jump in the objective the least squares
then sits on. On the same orbit the two computations agree to the settling error (the transient
decays by |multiplier|^30 < 1e-8 over the run's 30 cycles), so a record whose windows sit on the
path's orbits fits as before.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from batwing_fit.twin_model import Cycle, OrbitHold, TwinModel

#: two Poincare points closer than this (scaled: q2 [rad] and q2_dot / omega) are one orbit
SAME_ORBIT = 1e-3
#: a window whose second-best orbit's residual RMS is within this factor of the best is
#: ambiguous (the orbits' loads differ by 2-3 %, yet their waveforms differ enough: on the
#: virtual rig at c_v 1e-3, 2.5 and 2.75 Hz, the wrong orbit fits 8-11 times worse)
AMBIGUOUS_RATIO = 1.15
#: refits after a window changed orbit at the fitted values (the choice then settles)
MAX_REFITS = 2
#: the probe for an orbit the start values lack (batwing_fit.fit._orbit_probe): c_v times
#: these factors, where the extra orbits live (they exist below a c_v, issue #22 section 2)
PROBE_CV = (0.7, 0.5)
#: ... tried only where the first fit's residual RMS exceeds this share of the measured
#: waveforms' RMS variation: twice a clean fit's on the virtual rig (1.9-2.5 %; one on the
#: wrong side of the bifurcation: 10 %), so a fit that already holds pays nothing
PROBE_RELATIVE = 0.04


@dataclass
class Candidate:
    """One orbit a window can be predicted on."""

    index: int | None         # in the orbit finder's list (None: the path's run matched none)
    from_path: bool           # the run along the dwell path ends on it (the fit's old way)
    cycle: Cycle
    info: dict[str, Any]      # label figures (fit.json)


def poincare_distance(u: float, ud: float, u2: float, ud2: float,
                      frequency_hz: float) -> float:
    """Distance of two Poincare points in the scaled coordinates (q2, q2_dot / omega)."""
    return math.hypot(u - u2, (ud - ud2) / (2.0 * math.pi * frequency_hz))


def _label(found: Mapping[str, Any] | None, k: int | None, cyc: Cycle) -> dict[str, Any]:
    """The figures that name an orbit in fit.json."""
    out: dict[str, Any] = {'index': k, 'poincare_q2_rad': cyc.u_end,
                           'poincare_q2_dot_rad_s': cyc.ud_end}
    if cyc.valid:
        out['fold_deg'] = math.degrees(cyc.q2_range_rad)
        out['valid'] = True
    else:
        out['valid'] = False
        out['invalid'] = cyc.invalid
    if found is not None and k is not None:
        o = found['orbits'][k]
        lo, hi = o['q2_min_rad'], o['q2_max_rad']
        out.update(from_rest=bool(o['from_rest']), basin_share=float(o['basin_share']),
                   q2_mean_deg=math.degrees(0.5 * (lo + hi)),
                   q2_amplitude_deg=math.degrees(0.5 * (hi - lo)),
                   stable=bool(o['stable']),
                   max_multiplier_modulus=float(o['multiplier_moduli'][0]))
    return out


def candidates(model: TwinModel, values: Mapping[str, float], frequency_hz: float,
               path: Sequence[float] = ()) -> tuple[list[Candidate], dict[str, Any] | None]:
    """The candidate orbits of one window at these values, and the orbit finder's result
    (None where it failed: then the path's run is the only candidate)."""
    own = model.cycle(values, frequency_hz, path)
    try:
        found: dict[str, Any] | None = model.orbits(values, frequency_hz)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        found = None
    out: list[Candidate] = []
    matched = None
    for k, o in enumerate(found['orbits'] if found else []):
        if own.valid and matched is None and poincare_distance(
                own.u_end, own.ud_end, o['u0_rad'], o['ud0_rad_s'], frequency_hz) < SAME_ORBIT:
            matched = k
            out.append(Candidate(k, True, own, {}))
            continue
        cyc = model.run_from(values, frequency_hz, o['u0_rad'], o['ud0_rad_s'])
        if cyc.valid:
            out.append(Candidate(k, False, cyc, {}))
    if matched is None and own.valid:
        out.insert(0, Candidate(None, True, own, {}))
    for c in out:
        c.info = _label(found, c.index, c.cycle)
        c.info['from_path'] = c.from_path
    return out, found


def _ranked(scored: list[tuple[float, Candidate]]) -> list[tuple[float, Candidate]]:
    return sorted(scored, key=lambda sc: (not math.isfinite(sc[0]), sc[0]))


@dataclass
class Choice:
    """One window's orbit choice: the candidate to hold it on, and what fit.json says."""

    hold: OrbitHold           # where the window's runs start (continued)
    chosen: Candidate
    report: dict[str, Any]


def choose_window(model: TwinModel, values: Mapping[str, float], frequency_hz: float,
                  path: Sequence[float], score: Callable[[Cycle], float],
                  held: OrbitHold | None = None) -> Choice | None:
    """The orbit of one window with the smallest residual (``score``: a cycle's residual RMS
    [A] on the window); None where no candidate has a valid orbit. ``held``: the window's
    present hold: kept (same object, its continued point) where the choice is that orbit."""
    cands, found = candidates(model, values, frequency_hz, path)
    scored = _ranked([(score(c.cycle), c) for c in cands])
    if not scored or not math.isfinite(scored[0][0]):
        return None
    best_r, best = scored[0]
    ratio = scored[1][0] / best_r if len(scored) > 1 and best_r > 0 else math.inf
    report: dict[str, Any] = {
        'chosen': {**best.info, 'residual_rms_a': best_r},
        'orbits_found': len(found['orbits']) if found else None,
        'candidates': [{**c.info, 'residual_rms_a': r if math.isfinite(r) else None}
                       for r, c in scored],
        'ambiguous': bool(ratio < AMBIGUOUS_RATIO),
        'second_best_ratio': ratio if math.isfinite(ratio) else None,
        'off_path': not best.from_path,
    }
    if found is not None:
        report['left_domain_share'] = found['left_domain_share']
        report['unsettled_share'] = found['unsettled_share']
    if held is not None and poincare_distance(held.u_rad, held.ud_rad_s, best.cycle.u_end,
                                      best.cycle.ud_end, frequency_hz) < 10 * SAME_ORBIT:
        return Choice(held, best, report)
    return Choice(OrbitHold(best.cycle.u_end, best.cycle.ud_end), best, report)


def changed(old: OrbitHold | None, new: Choice) -> bool:
    """Whether a window's new choice is another orbit than the one it was held on (not held
    yet: another orbit than the dwell path's run, the fit's old prediction)."""
    if old is None:
        return not new.chosen.from_path
    return old is not new.hold
