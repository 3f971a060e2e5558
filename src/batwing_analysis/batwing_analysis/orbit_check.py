"""Do rig and twin sit on the same orbit? (issue #22 §2), per frequency step, from the bag.

Where the model has two settled orbits at a step's frequency (loads only 2-3 % apart, so the
cycle figures hardly tell them apart), the end of the step's settled part is judged as the
twin's orbit follower judges it (:mod:`batwing_sim.orbit_follow`): the orbits at the rig's
reached frequency (:func:`batwing_sim.orbit_follow.orbit_table`, the twin's configuration:
the bag's recorded sim_node parameters, else sim.yaml's), one shadow wing per orbit started
on it and driven by the rig's recorded crank angles as the twin is (:func:`shadow_currents`),
and per source (rig, twin) its currents averaged into crank-phase bins against each shadow's
after the best gain, offset and lag (:func:`batwing_sim.orbit_follow.residual`). A source
*is on* orbit k when k's residual is below (1 - margin) x the next best's; else it is
undecided. ``differ`` is True when both are decided and on different orbits: analysis.json's
``orbit_check`` and ``orbits_differ``, a note and a list on the report page and a line of
batwing-analyze's summary say so.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

TWO_PI = 2.0 * math.pi
#: a step's settled part shorter than this many cycles is not judged
MIN_CYCLES = 4
#: the cycles judged: the last CYCLES of the settled part, after SKIP_CYCLES for the
#: shadows' start
CYCLES = 8
SKIP_CYCLES = 2


@dataclass(frozen=True)
class OrbitCheck:
    """One frequency step: which orbit rig and twin sit on (module docstring)."""

    commanded_hz: float
    frequency_hz: float              # the rig's reached frequency: the orbits' frequency
    orbits: int                      # settled orbits the model has there
    rig_orbit: int | None            # None: undecided (or one orbit only: 0)
    twin_orbit: int | None
    rig_residuals_a: list[float]     # per orbit
    twin_residuals_a: list[float]
    differ: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> OrbitCheck:
        def opt(v: Any) -> int | None:
            return None if v is None else int(v)
        return cls(float(d['commanded_hz']), float(d['frequency_hz']), int(d['orbits']),
                   opt(d['rig_orbit']), opt(d['twin_orbit']),
                   [float(x) for x in d['rig_residuals_a']],
                   [float(x) for x in d['twin_residuals_a']], bool(d['differ']))

    def line(self) -> str:
        """One line for the summary and the page."""
        def name(k: int | None) -> str:
            return 'undecided' if k is None else f'on orbit {k}'
        head = (f'{self.commanded_hz:g} Hz step ({self.frequency_hz:.3f} Hz, '
                f'{self.orbits} orbits)')
        res = (f' (residuals per orbit: rig {_fmt(self.rig_residuals_a)} A, twin '
               f'{_fmt(self.twin_residuals_a)} A)' if self.orbits > 1 else '')
        if self.differ:
            return (f'{head}: rig and twin sit on DIFFERENT orbits: rig {name(self.rig_orbit)}'
                    f', twin {name(self.twin_orbit)}{res}')
        return f'{head}: rig {name(self.rig_orbit)}, twin {name(self.twin_orbit)}{res}'


def _fmt(xs: Sequence[float]) -> str:
    return '/'.join(f'{x:.3f}' for x in xs)


def binned(phase: np.ndarray, up: np.ndarray, down: np.ndarray, bins: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """Mean currents per crank-phase bin (NaN where a bin has no sample)."""
    ok = np.isfinite(phase) & np.isfinite(up) & np.isfinite(down)
    b = np.minimum(((phase[ok] % TWO_PI) / TWO_PI * bins).astype(int), bins - 1)
    n = np.bincount(b, minlength=bins).astype(float)
    with np.errstate(invalid='ignore', divide='ignore'):
        return (np.bincount(b, up[ok], minlength=bins) / n,
                np.bincount(b, down[ok], minlength=bins) / n)


def judge(residuals: Sequence[float], margin: float) -> int | None:
    """The orbit whose residual is below (1 - margin) x every other's; None if none is."""
    r = np.asarray(residuals, float)
    if len(r) == 0 or not np.all(np.isfinite(r)):
        return None
    if len(r) == 1:
        return 0
    k = int(np.argmin(r))
    others = np.delete(r, k)
    return k if r[k] < (1.0 - margin) * float(np.min(others)) else None


def shadow_currents(params: Any, values: Mapping[str, Any], table: Any, k: int,
                    rig: Sequence[Any]) -> np.ndarray:
    """(n, 2) currents of a shadow wing started on orbit k of ``table`` at the first rig
    sample and driven by the rig samples' crank as the twin is (batwing_sim.crank.
    measured_twin with ``values``, the follower off); NaN where it gives no sample."""
    from batwing_sim.crank import measured_twin
    mt = measured_twin(params, {**values, 'orbit_follow': False})
    out = np.full((len(rig), 2), np.nan)
    for i, rs in enumerate(rig):
        s = mt.step(rs)
        if i == 0 and mt.wing.finite:
            mt.wing.u, mt.wing.ud = table.state(k, rs.phase_rad)
            continue
        if s is not None:
            out[i] = s.upstroke_current_a, s.downstroke_current_a
    return out


def check_step(table: Any, commanded_hz: float, rig: Sequence[Any], sources: Mapping[str, tuple],
               params: Any, values: Mapping[str, Any], margin: float, bins: int,
               lag_samples: int, skip: int) -> OrbitCheck:
    """One step: the rig samples ``rig`` (batwing_sim.crank.RigSample, the crank angle as the
    twin takes it) of its settled part's end, ``sources`` {'rig': (up, down), 'twin': (...)}
    aligned with them, against shadow wings on each orbit of ``table`` driven by that crank
    (the first ``skip`` samples left out: the shadows' start)."""
    from batwing_sim.orbit_follow import residual
    if table.n < 2:
        return OrbitCheck(commanded_hz, table.frequency_hz, table.n, 0, 0, [], [], False)
    phase = np.array([r.phase_rad for r in rig])
    used = np.arange(max(skip, lag_samples), len(rig))
    shadows = [shadow_currents(params, values, table, k, rig) for k in range(table.n)]
    res: dict[str, list[float]] = {}
    for src in ('rig', 'twin'):
        if src not in sources:
            res[src] = []
            continue
        up, down = (np.asarray(x, float)[used] for x in sources[src])
        bu, bd = binned(phase[used], up, down, bins)
        res[src] = []
        for sh in shadows:
            curves = np.empty((lag_samples + 1, 2, bins))
            for d in range(lag_samples + 1):      # the source behind the shadow by d samples
                curves[d] = binned(phase[used], sh[used - d, 0], sh[used - d, 1], bins)
            res[src].append(residual(bu, bd, curves)[0])
    r, t = judge(res['rig'], margin), judge(res['twin'], margin)
    return OrbitCheck(commanded_hz, table.frequency_hz, table.n, r, t, res['rig'],
                      res['twin'], r is not None and t is not None and r != t)


def twin_config(bag: Path) -> Any:
    """The twin's configuration (batwing_sim.replay.ReplayConfig: its wing parameters and the
    rig's phase offset): the bag's recorded sim_node parameters, else sim.yaml's."""
    from batwing_analysis.replay import recorded_parameters
    from batwing_sim.replay import ReplayConfig
    try:
        return ReplayConfig.from_parameters(recorded_parameters(bag))
    except ValueError:
        return ReplayConfig.from_parameters(None)


def orbit_checks(data: Any, steps: Sequence[Any], origin: float, cfg: Any,
                 margin: float | None = None, cycles: int = CYCLES) -> list[OrbitCheck]:
    """Per frequency step with rig and twin currents over a settled part of at least
    MIN_CYCLES cycles at a reached frequency: an OrbitCheck over its last ``cycles`` cycles
    (steps without are left out). cfg: the twin's batwing_sim.replay.ReplayConfig (its wing
    parameters, crank estimate, step, and the rig_phase_offset_rad it adds to the rig's
    angle)."""
    from batwing_sim.crank import RigSample
    from batwing_sim.orbit_follow import FollowConfig, orbit_table
    follow = FollowConfig()
    margin = follow.margin if margin is None else margin
    rig, twin = data.currents.get('rig'), data.currents.get('twin')
    if rig is None or rig.phase is None or twin is None:
        return []
    out = []
    tables: dict[float, Any] = {}
    for s in steps:
        f = s.reached_hz
        if not (math.isfinite(f) and f > 0.0 and s.commanded_hz > 0.0):
            continue
        a, b = origin + s.settled_from_s, origin + s.settled_to_s
        if (b - a) * f < MIN_CYCLES:
            continue
        key = round(f, 2)
        if key not in tables:
            tables[key] = orbit_table(cfg.params, key, follow)
        a = max(a, b - (cycles + SKIP_CYCLES) / f)
        sel = np.flatnonzero((rig.t >= a) & (rig.t < b) & np.isfinite(rig.phase))
        ph = (rig.phase[sel] + cfg.rig_phase_offset_rad) % TWO_PI
        samples = [RigSample(int(round(rig.t[i] * 1e9)), int(rig.seq[i]), float(p),
                             float(rig.t[i])) for i, p in zip(sel, ph)]
        # the twin's samples carry the rig's stamps: aligned by stamp
        j = np.searchsorted(twin.t, rig.t[sel])
        j = np.minimum(j, len(twin.t) - 1)
        hit = np.abs(twin.t[j] - rig.t[sel]) < 1e-6
        tu = np.where(hit, twin.upstroke[j], np.nan)
        td = np.where(hit, twin.downstroke[j], np.nan)
        skip = int(np.searchsorted(rig.t[sel], a + SKIP_CYCLES / f))
        out.append(check_step(tables[key], s.commanded_hz, samples,
                              {'rig': (rig.upstroke[sel], rig.downstroke[sel]),
                               'twin': (tu, td)}, cfg.params, cfg.values, margin,
                              follow.bins, follow.lag_samples, skip))
    return out


__all__ = ['OrbitCheck', 'binned', 'check_step', 'judge', 'orbit_checks', 'shadow_currents',
           'twin_config']
