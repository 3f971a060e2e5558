"""Least squares of the twin's per-cycle current waveforms against a rig record.

1. **Sensor zero** (:func:`sensor_offsets`): the mean current of each channel while the motors
   are off (before the first command, after a stop; RigStatus says disarmed) is the sensor's
   zero error; it is subtracted from every sample (what a lab does before a run).
2. **Steady windows** (:func:`windows`): each enabled flap command's dwell, from the end of its
   ramp plus ``settle`` (max(settle_min_s, settle_cycles periods), twice that for a start
   from rest: the wing's transient decays by 0.5-0.7 per cycle, MODEL.md) to the next
   command, less the stretches where the stream has gaps or the crank does not turn at the
   commanded speed (:func:`steady_samples`). Each sample gets the crank phase the
   rig reports (``flap_phase_rad``) or, where the rig senses none, the flap schedule's phase.
   Samples are averaged in ``bins`` phase bins: the measured **per-cycle waveform** of each
   motor at that frequency (noise averaged out over the window's cycles).
3. **Model** (:class:`~.twin_model.TwinModel`): the twin's steady cycle at the same frequency
   (its fast path), its currents evaluated at every sample's phase shifted by the **time
   offset** between the streams (phase - 2 pi f delta), averaged into the same bins.
4. **scipy.optimize.least_squares** (trf, bounds) over the chosen parameters (relative to
   their start values) and the time offset; residual = measured - predicted bin means, both
   motors, every window. Covariance s^2 (J^T J)^-1 at the optimum gives the 95 % intervals
   (normal approximation; the residuals are not white, so read them as a lower bound) and the
   correlations. A pair correlated beyond :data:`NON_IDENTIFIABLE_CORR` cannot be separated by
   the data: the second is fixed at its start value, the fit is repeated, and the pair is
   reported as its product (negative correlation) or ratio (positive), not as two numbers.
5. **Orbits** (:mod:`~.orbit_choice`, issue #22 section 2): where the wing has more than one
   settled orbit at a window's frequency, the window is predicted on the orbit whose currents
   fit it best: chosen at the start values, held through the least squares (continued from
   evaluation to evaluation), chosen again at the fitted values, refitted if a window moved;
   fit.json's ``per_frequency[].orbit`` names it, the residual on every candidate, and whether
   the choice is ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import itertools
import math
from typing import Callable, Mapping, Sequence

import numpy as np

from batwing_fit import orbit_choice
from batwing_fit.record import FitInputError, RigRecord
from batwing_fit.twin_model import (LENGTH_SCALE, SIM_NODE_RIG, Cycle, OrbitHold, TwinModel,
                                    is_rig_key)

TWO_PI = 2.0 * math.pi
TIME_OFFSET = 'time_offset_s'
DEFAULT_FIT = ('c_v_n_m_s', 'motor.efficiency', 'motor.torque_constant_n_m_per_a',
               'motor.no_load_current_a', 'motor.stroke_share', 'motor.resistance_ohm')
#: fitted only where the record has the drive's duty (it alone depends on them)
DUTY_ONLY = ('motor.resistance_ohm', 'supply.voltage_v', 'supply.internal_ohm')
#: weight of a duty residual against the current residuals [A per unit duty]: the current a
#: duty error drives through one armature at the supply (6 V / 1.4 ohm)
DUTY_WEIGHT_A = 4.0
#: |correlation| above which two parameters count as not separable by the data
NON_IDENTIFIABLE_CORR = 0.98
#: of a non-separable pair, the one kept at its start value (the other absorbs the product)
FIX_PREFERENCE = ('motor.gear_ratio', 'motor.efficiency', 'motor.stroke_share',
                  'motor.torque_constant_n_m_per_a')
#: |duty| at which the drive counts as saturated (driver_node's max_duty 0.95, less a step)
SATURATED_DUTY = 0.94
#: Parameter bounds: where the twin integrates and the values stay physical. Absolute
#: (lo, hi), or ('rel', lo, hi) times the start value. c_v: below 2e-4 N m s/rad the fold mode
#: hardly decays (no settled orbit in the fit's 30 cycles; the fit's own orbits that leave the
#: valid fold range are rejected steps anyway), above 2e-2 the fold is frozen (ten times the
#: twin's reading). Motor: a gearbox efficiency 0.2-0.95, K_t and the gear ratio within a
#: factor 2 of the start, a no-load current 0-1 A (the FA-130's is 0.15-0.2 A), a stroke
#: share 0.2-0.9 (one motor carrying 10-90 % of the stroke).
BOUNDS: dict[str, tuple] = {
    'c_v_n_m_s': (2e-4, 2e-2),
    'motor.efficiency': (0.2, 0.95),
    'motor.torque_constant_n_m_per_a': ('rel', 0.5, 2.0),
    'motor.gear_ratio': ('rel', 0.5, 2.0),
    'motor.no_load_current_a': (0.0, 1.0),
    'motor.stroke_share': (0.2, 0.9),
    'motor.resistance_ohm': ('rel', 0.25, 4.0),
    LENGTH_SCALE: (0.7, 1.4),
    'l_a_m': ('rel', 0.5, 2.0),
    'l_f_m': ('rel', 0.5, 2.0),
    'l_h_m': ('rel', 0.5, 2.0),
    'gearbox.coulomb_n_m': (0.0, 0.02),
    'gearbox.viscous_n_m_s': (0.0, 2e-3),
}
#: the time offset between currents and crank phase searched over this range [ms]: the sensor
#: chain (RC, conversion, stamping) gives +1..5 ms; +-50 ms is a fifth of a cycle at 4 Hz
TIME_OFFSET_RANGE_MS = (-50.0, 50.0)
#: grid step of the global time-offset search [ms] (then refined by least squares)
TIME_OFFSET_GRID_MS = 0.5
#: a fit whose residual RMS exceeds this share of the measured waveforms' RMS variation is
#: refused: the twin cannot reproduce the rig's currents with physical parameter values
MAX_RELATIVE_RESIDUAL = 0.15
#: a fitted value within this share of its bound range of a bound counts as at the bound
AT_BOUND = 1e-3


def bounds_of(name: str, start: float) -> tuple[float, float]:
    """The absolute (lo, hi) of a parameter (BOUNDS; unknown names: sign-preserving)."""
    b = BOUNDS.get(name)
    if b is None:
        return (0.0, math.inf) if start > 0 else (-math.inf, math.inf)
    if b[0] == 'rel':
        lo, hi = b[1] * start, b[2] * start
        return (min(lo, hi), max(lo, hi))
    return float(b[0]), float(b[1])


@dataclass
class Window:
    """The measured per-cycle waveform of one steady dwell."""

    frequency_hz: float
    t0_s: float
    t1_s: float
    phase_rad: np.ndarray       # per sample
    bin_index: np.ndarray       # per sample
    bins: int
    counts: np.ndarray          # samples per bin
    up_a: np.ndarray            # bin means [A] (sensor zero removed)
    down_a: np.ndarray
    phase_source: str           # 'rig' or 'schedule'
    path: tuple = ()            # dwell frequencies before this one since the last rest
    duty: np.ndarray = field(default_factory=lambda: np.zeros(0))   # bin means ([]: none)
    #: the orbit the window is held on (None: the run along ``path``, the fit's old way)
    orbit_hold: OrbitHold | None = None
    #: its orbit choice as fit.json reports it (orbit_choice.choose_window; {}: not chosen)
    orbit: dict = field(default_factory=dict)

    @property
    def cycles(self) -> float:
        return (self.t1_s - self.t0_s) * self.frequency_hz

    def bin_mean(self, x: np.ndarray) -> np.ndarray:
        return np.bincount(self.bin_index, x, self.bins)[self.counts > 0] / \
            self.counts[self.counts > 0]


@dataclass
class FitResult:
    names: list[str]                         # fitted, in order (time offset last)
    values: dict[str, float]                 # every model value used (fitted and fixed)
    start: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    correlations: dict[str, float]
    not_identifiable: dict[str, dict]        # 'a*b' or 'a/b' -> value, ci95, correlation
    time_offset_s: float
    residual_nominal_a: float
    residual_fitted_a: float
    nominal_time_offset_s: float
    per_window: list[dict] = field(default_factory=list)
    iterations: int = 0
    sensor_offsets_a: tuple[float, float] = (0.0, 0.0)
    windows: list = field(default_factory=list)     # the measured Window of each dwell
    correlation_matrix: dict = field(default_factory=dict)   # {'names', 'matrix'}
    condition_number: float = math.nan      # of the correlation matrix (time offset included)
    reasons: list[str] = field(default_factory=list)   # why the result is refused ([]: ok)
    rejected_steps: int = 0                 # evaluations where the twin had no valid orbit
    dropped_windows: list = field(default_factory=list)
    rig_events: dict = field(default_factory=dict)     # the rig's wing resets / domain exits
    duty_residual_rms: dict = field(default_factory=dict)   # {'nominal', 'fitted'} [-]
    #: the model-error report (:func:`model_error_report`): residual structure, held-out
    #: prediction, geometry score; ``findings`` why the twin's structure does not fit
    model_error: dict = field(default_factory=dict)
    drive_train: dict = field(default_factory=dict)   # gearbox loss, supply (used values)
    #: how the windows' orbits were chosen (fit.json orbit_choice): refits, held and
    #: ambiguous windows (per window: per_window[].orbit)
    orbit_choice: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """A fit that holds (not refused; a model error still gives values)."""
        return not self.reasons

    @property
    def verdict(self) -> str:
        if self.reasons:
            return 'refused'
        return 'model_error' if self.model_error.get('findings') else 'ok'


def sensor_offsets(rec: RigRecord, margin_s: float = 0.3) -> tuple[float, float, int]:
    """Mean current of each channel while the motors are off: (up, down, samples)."""
    off = np.ones(rec.t_s.size, dtype=bool)
    cmds = _dedupe(rec.commands)
    for c, nxt in zip(cmds, cmds[1:] + [None]):
        end = nxt.t_s if nxt is not None else math.inf
        if c.enable:
            off &= ~((rec.t_s >= c.t_s - margin_s) & (rec.t_s < end + margin_s))
        else:   # motors turn during the stop ramp
            off &= ~((rec.t_s >= c.t_s - margin_s) & (rec.t_s < c.t_s + c.ramp_s + 0.5))
    if rec.status_t_s.size:
        idx = np.clip(np.searchsorted(rec.status_t_s, rec.t_s), 0, rec.status_t_s.size - 1)
        off &= ~rec.status_enabled[idx]
    n = int(off.sum())
    if n < 50:
        return 0.0, 0.0, n
    return float(rec.up_a[off].mean()), float(rec.down_a[off].mean()), n


def _dedupe(commands):
    """Commands that change something (the profile resends its last command)."""
    out = []
    for c in sorted(commands, key=lambda c: c.t_s):
        if out and c.enable == out[-1].enable and c.frequency_hz == out[-1].frequency_hz:
            continue
        out.append(c)
    return out


def _schedule_phase(commands, t: np.ndarray) -> np.ndarray:
    from batwing_sim.schedule import FlapSchedule
    sched = FlapSchedule(max_frequency_hz=1e3, t0=min([t[0]] + [c.t_s for c in commands]))
    out = np.full(t.size, np.nan)
    cmds = list(commands)
    k = 0
    for i, ti in enumerate(t):
        while k < len(cmds) and cmds[k].t_s <= ti:
            c = cmds[k]
            sched.command(c.enable, c.frequency_hz, c.ramp_s, c.t_s)
            k += 1
        if sched.running(ti):
            out[i] = sched.phase(ti) % TWO_PI
    return out


def windows(rec: RigRecord, settle_cycles: float = 10.0, settle_min_s: float = 1.5,
            bins: int = 60, min_cycles: float = 2.0,
            offsets: tuple[float, float] = (0.0, 0.0),
            max_duty: float = 0.0) -> list[Window]:
    """The steady dwells of a record (FitInputError if the record has none)."""
    max_duty = max_duty or SATURATED_DUTY
    if rec.t_s.size < 10:
        raise FitInputError(f'{rec.source}: {rec.t_s.size} current samples: too short to fit')
    cmds = _dedupe(rec.commands)
    if not any(c.enable for c in cmds):
        raise FitInputError(f'{rec.source}: no flap command with enable=true: nothing to fit')
    sched_phase = None
    out = []
    prev_on = False
    path: list[float] = []
    for c, nxt in zip(cmds, cmds[1:] + [None]):
        from_rest, prev_on = not prev_on, c.enable
        if not c.enable or c.frequency_hz <= 0.0:
            path = []
            continue
        before = tuple(path)
        path.append(c.frequency_hz)
        f = c.frequency_hz
        settle = max(settle_min_s, settle_cycles / f) * (2.0 if from_rest else 1.0)
        t0 = c.t_s + c.ramp_s + settle
        t1 = nxt.t_s if nxt is not None else float(rec.t_s[-1])
        if (t1 - t0) * f < min_cycles:
            continue
        sel = (rec.t_s >= t0) & (rec.t_s < t1)
        if sel.sum() < bins:
            continue
        ph = rec.phase_rad[sel]
        source = 'rig'
        if not np.all(np.isfinite(ph)):
            if sched_phase is None:
                sched_phase = _schedule_phase(cmds, rec.t_s)
            ph = sched_phase[sel]
            source = 'schedule'
            if not np.all(np.isfinite(ph)):
                continue
        duty = rec.duty[sel] if rec.duty.size == rec.t_s.size else None
        keep = steady_samples(rec.t_s[sel], ph, f, max(settle_min_s, settle_cycles / f),
                              check_speed=source == 'rig', span=max(10, int(0.1 * rec_rate(rec))),
                              duty=duty, max_duty=max_duty)
        sel[np.flatnonzero(sel)[~keep]] = False
        ph = ph[keep]
        if sel.sum() < bins or sel.sum() / rec_rate(rec) * f < min_cycles:
            continue
        idx = np.minimum((ph / TWO_PI * bins).astype(np.int64), bins - 1)
        counts = np.bincount(idx, minlength=bins).astype(float)
        w = Window(f, t0, t1, ph, idx, bins, counts, np.zeros(0), np.zeros(0), source, before)
        w.up_a = w.bin_mean(rec.up_a[sel] - offsets[0])
        w.down_a = w.bin_mean(rec.down_a[sel] - offsets[1])
        if has_duty(rec) and source == 'rig':
            w.duty = w.bin_mean(rec.duty[sel])
        out.append(w)
    if not out:
        raise FitInputError(f'{rec.source}: no steady dwell of at least {min_cycles:g} cycles '
                            f'after {settle_cycles:g} settling cycles: too short to fit')
    return out


def has_duty(rec: RigRecord) -> bool:
    """Whether the record holds the drive's duty (a sample each, not all zero)."""
    return rec.duty.size == rec.t_s.size and bool(np.any(rec.duty != 0.0))


def rec_rate(rec: RigRecord) -> float:
    """Sample rate [Hz] from the median interval."""
    return 1.0 / float(np.median(np.diff(rec.t_s)))


def steady_samples(t: np.ndarray, ph: np.ndarray, f: float, settle_s: float,
                   check_speed: bool = True, tol: float = 0.05, gap_s: float = 0.05,
                   span: int = 50, duty: np.ndarray | None = None,
                   max_duty: float = SATURATED_DUTY) -> np.ndarray:
    """Mask of the samples of a dwell where the crank really turns steadily at f.

    A sample is disturbed where the stream has a gap (> gap_s: lost samples, a stalled host)
    or the crank speed over ``span`` samples is off f by more than ``tol`` (a watchdog stop),
    or the drive is saturated (|duty| >= max_duty: the crank cannot follow the load, the
    shoulder path is no longer the twin's cosine). Samples from 0.1 s before a disturbance to
    settle_s after it are dropped: the wing needs that long to return to its orbit.
    """
    n = t.size
    bad = np.zeros(n, dtype=bool)
    if n > 1:
        bad[1:] |= np.diff(t) > gap_s
    if duty is not None:
        bad |= np.abs(duty) >= max_duty
    if check_speed and n > span:
        phu = np.unwrap(ph)
        sp = np.empty(n)
        sp[:-span] = (phu[span:] - phu[:-span]) / (t[span:] - t[:-span]) / TWO_PI
        sp[-span:] = sp[-span - 1]
        bad |= np.abs(sp / f - 1.0) > tol
    if not bad.any():
        return np.ones(n, dtype=bool)
    last = np.maximum.accumulate(np.where(bad, t, -np.inf))
    nxt = np.minimum.accumulate(np.where(bad, t, np.inf)[::-1])[::-1]
    return (t - last > settle_s) & (nxt - t > 0.1)


class Problem:
    """Residuals of a set of windows for parameter values (names relative to start)."""

    def __init__(self, model: TwinModel, wins: Sequence[Window], start: Mapping[str, float],
                 names: Sequence[str]) -> None:
        self.model = model
        self.wins = list(wins)
        self.start = dict(start)
        self.names = list(names)          # fitted model names (time offset handled apart)
        self.evaluations = 0
        self.rejected = 0                 # evaluations where the twin had no valid orbit
        self.last_rejected = ''

    def values(self, x: np.ndarray) -> tuple[dict[str, float], float]:
        vals = dict(self.start)
        for name, xi in zip(self.names, x[:-1]):
            vals[name] = self.start[name] * xi if self.start[name] != 0.0 else xi
        return vals, float(x[-1]) * 1e-3

    def invalid(self, values: Mapping[str, float]) -> str:
        """Why the twin has no valid orbit for some window at these values ('' if it has)."""
        for w in self.wins:
            c = self.model.cycle(values, w.frequency_hz, w.path, w.orbit_hold)
            if not c.valid:
                return c.invalid
        return ''

    def predict(self, w: Window, values: Mapping[str, float], delta_s: float,
                cycle: Cycle | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The window's predicted bin means (``cycle``: on that cycle instead of its own)."""
        ph, up, down = self.model.currents(values, w.frequency_hz, w.path, w.orbit_hold,
                                           cycle)
        at = (w.phase_rad - TWO_PI * w.frequency_hz * delta_s) % TWO_PI
        pu = np.interp(at, ph, up, period=TWO_PI)
        pd = np.interp(at, ph, down, period=TWO_PI)
        return w.bin_mean(pu), w.bin_mean(pd)

    def predict_duty(self, w: Window, values: Mapping[str, float]) -> np.ndarray:
        """The twin's duty in the window's bins (the drive's own timing: no sensor offset)."""
        ph, d = self.model.duty(values, w.frequency_hz, w.path, w.orbit_hold)
        return w.bin_mean(np.interp(w.phase_rad % TWO_PI, ph, d, period=TWO_PI))

    def residuals_at(self, values: Mapping[str, float], delta_s: float,
                     duty: bool = True) -> np.ndarray:
        """Current residuals of every window [A], then (``duty``) the duty residuals times
        DUTY_WEIGHT_A of the windows that have a duty."""
        parts = []
        for w in self.wins:
            pu, pd = self.predict(w, values, delta_s)
            parts += [w.up_a - pu, w.down_a - pd]
        if duty:
            for w in self.wins:
                if w.duty.size:
                    parts.append((w.duty - self.predict_duty(w, values)) * DUTY_WEIGHT_A)
        return np.concatenate(parts)

    def window_rms(self, w: Window, values: Mapping[str, float], delta_s: float,
                   cycle: Cycle | None = None) -> float:
        """The current residual RMS of one window [A] (``cycle``: predicted on that one)."""
        pu, pd = self.predict(w, values, delta_s, cycle)
        return _rms(np.r_[w.up_a - pu, w.down_a - pd])

    def duty_rms(self, values: Mapping[str, float]) -> float:
        """RMS of the duty residuals (NaN where no window has a duty)."""
        r = [w.duty - self.predict_duty(w, values) for w in self.wins if w.duty.size]
        return _rms(np.concatenate(r)) if r else math.nan

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The residuals; all NaN where the twin has no valid orbit (a rejected step)."""
        self.evaluations += 1
        vals, delta = self.values(x)
        r = self.residuals_at(vals, delta)
        if not np.all(np.isfinite(r)):
            self.rejected += 1
            self.last_rejected = self.invalid(vals) or 'residual not finite'
            return np.full(r.size, np.nan)
        return r

    def scan_offset(self, values: Mapping[str, float]) -> tuple[float, float]:
        """Global search of the time offset over TIME_OFFSET_RANGE_MS at fixed values:
        (best offset [ms], its residual RMS [A]). Only the interpolation is repeated (the
        orbits are cached), so the whole grid costs about one Jacobian."""
        grid = np.arange(TIME_OFFSET_RANGE_MS[0], TIME_OFFSET_RANGE_MS[1] + 1e-9,
                         TIME_OFFSET_GRID_MS)
        best = (0.0, math.inf)
        for ms in grid:
            r = self.residuals_at(values, ms * 1e-3)
            if np.all(np.isfinite(r)):
                rms = _rms(r)
                if rms < best[1]:
                    best = (float(ms), rms)
        return best


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r * r)))


def _solve(prob: Problem, x0: np.ndarray, progress: Callable[[str], None], label: str,
           max_nfev: int = 200):
    from scipy.optimize import least_squares
    lo, hi = [], []
    for name in prob.names:
        b = bounds_of(name, prob.start[name])
        s = prob.start[name] if prob.start[name] != 0.0 else 1.0
        lo.append(min(b[0] / s, b[1] / s))
        hi.append(max(b[0] / s, b[1] / s))
    lo.append(TIME_OFFSET_RANGE_MS[0])            # time offset [ms]
    hi.append(TIME_OFFSET_RANGE_MS[1])
    lo_a, hi_a = np.array(lo), np.array(hi)
    x0 = np.clip(x0, lo_a + 1e-9, hi_a - 1e-9)
    calls = [0]
    last: dict[str, np.ndarray] = {}

    def fun(x):
        if 'x' in last and np.array_equal(last['x'], x):
            return last['r']
        r = prob(x)
        last['x'], last['r'] = np.array(x, copy=True), r
        calls[0] += 1
        if calls[0] % 10 == 0:
            progress(f'{label}: {calls[0]} evaluations, residual RMS {_rms(r) * 1e3:.1f} mA')
        return r

    def jac(x):
        """Forward differences, backward where the forward point has no valid orbit (near
        the edge of the valid domain), a zero column where neither has."""
        f0 = fun(x)
        J = np.zeros((f0.size, x.size))
        for k in range(x.size):
            h = 1e-3 * max(abs(x[k]), 1.0) if k < x.size - 1 else 0.01
            for sgn in (1.0, -1.0):
                xk = x.copy()
                xk[k] = x[k] + sgn * h
                if not lo_a[k] <= xk[k] <= hi_a[k]:
                    continue
                fk = fun(xk)
                if np.all(np.isfinite(fk)):
                    J[:, k] = (fk - f0) / (sgn * h)
                    break
        return J

    r0 = fun(x0)
    if not np.all(np.isfinite(r0)):
        raise FitInputError(f'{label}: the twin has no valid orbit at the start values: '
                            f'{prob.last_rejected}')
    res = least_squares(fun, x0, jac=jac, bounds=(lo_a, hi_a),
                        method='trf', x_scale='jac', xtol=1e-10, ftol=1e-10,
                        max_nfev=max_nfev)
    res.lo, res.hi = lo_a, hi_a
    return res


def _covariance(res) -> np.ndarray:
    J = res.jac
    m, n = J.shape
    s2 = float(res.fun @ res.fun) / max(m - n, 1)
    JtJ = J.T @ J
    # A tiny ridge keeps an exactly degenerate pair invertible: its inverse is then dominated
    # by the valley direction (correlation -1 for a product, +1 for a ratio), as it should.
    ridge = 1e-12 * max(float(np.trace(JtJ)) / n, 1e-300)
    return s2 * np.linalg.inv(JtJ + ridge * np.eye(n))


def fit(rec: RigRecord, names: Sequence[str] = DEFAULT_FIT, params_path: str | None = None,
        start: Mapping[str, float] | None = None, bins: int = 60, settle_cycles: float = 10.0,
        model: TwinModel | None = None,
        progress: Callable[[str], None] = lambda _msg: None,
        check_model: bool = True, choose_orbits: bool = True) -> FitResult:
    """Identify ``names`` (table1.yaml keys, motor ones as 'motor.x') from a rig record.

    ``choose_orbits`` False: every window on the run along its dwell path (the fit before
    issue #22's orbit choice), for comparison."""
    model = model or TwinModel(params_path)
    p0 = model.params({})
    nominal = {}
    for name in names:
        if name.startswith('motor.'):
            key = name.split('.', 1)[1]
            if not hasattr(p0.motor, key):
                raise FitInputError(f'--fit {name}: not a motor parameter of the wing file')
            nominal[name] = float(getattr(p0.motor, key))
        elif name == LENGTH_SCALE:
            nominal[name] = 1.0
        elif is_rig_key(name):
            if name not in model.rig:
                raise FitInputError(f'--fit {name}: not a drive-train value (known: '
                                    f'{", ".join(sorted(model.rig))})')
            nominal[name] = float(model.rig[name])
        else:
            if name not in model.raw or isinstance(model.raw[name], (bool, str, list)):
                raise FitInputError(f'--fit {name}: not a numeric parameter of the wing file')
            nominal[name] = float(model.raw[name])
    nominal.update(start or {})
    off_up, off_down, n_rest = sensor_offsets(rec)
    progress(f'sensor zero from {n_rest} motors-off samples: up {off_up * 1e3:+.1f} mA, '
             f'down {off_down * 1e3:+.1f} mA')
    wins = windows(rec, settle_cycles=settle_cycles, bins=bins, offsets=(off_up, off_down))
    if not any(w.duty.size for w in wins):
        skip = [n for n in names if n in DUTY_ONLY]
        if skip:
            progress(f'the record has no drive duty: {", ".join(skip)} not fitted (only the '
                     'duty depends on them)')
            names = [n for n in names if n not in DUTY_ONLY]
            nominal = {k: v for k, v in nominal.items() if k not in skip}
    if len(wins) < 2 and len(names) > 1:
        raise FitInputError(f'{rec.source}: {len(wins)} steady dwell(s); fitting {len(names)} '
                            f'parameters needs at least 2 frequencies: too short to fit')
    progress(f'{len(wins)} steady windows at {", ".join(f"{w.frequency_hz:g}" for w in wins)} '
             f'Hz ({sum(w.cycles for w in wins):.0f} cycles, phase from the '
             f'{wins[0].phase_source})')
    # Windows where the twin at the start values has no valid orbit cannot be compared.
    dropped = []
    for w in list(wins):
        c = model.cycle(nominal, w.frequency_hz, w.path)
        if not c.valid:
            dropped.append({'frequency_hz': w.frequency_hz, 'why': c.invalid})
            wins.remove(w)
            progress(f'{w.frequency_hz:g} Hz window dropped: {c.invalid}')
    if not wins:
        raise FitInputError(f'{rec.source}: the twin has no valid orbit at any dwell at the '
                            f'start values: {dropped[0]["why"]}')
    # Nominal twin: only the time offset fitted, searched over its whole range first.
    nom = Problem(model, wins, nominal, [])

    def nominal_offset() -> tuple[float, float]:
        ms0, _ = nom.scan_offset(nominal)
        r0 = _solve(nom, np.array([ms0]), progress, 'nominal')
        d = float(r0.x[-1]) * 1e-3
        return d, _rms(nom.residuals_at(nominal, d, duty=False))

    delta_nom, resid_nom = nominal_offset()
    if choose_orbits and _choose_orbits(model, wins, nominal, delta_nom, progress,
                                        'the start values', apply=True):
        delta_nom, resid_nom = nominal_offset()
    progress(f'nominal twin: residual RMS {resid_nom * 1e3:.1f} mA (time offset '
             f'{delta_nom * 1e3:.2f} ms, searched over {TIME_OFFSET_RANGE_MS[0]:g}..'
             f'{TIME_OFFSET_RANGE_MS[1]:g} ms)')
    rejected = 0
    refits = 0
    settled = True

    def run(warm: tuple[dict[str, float], float] | None):
        """The least squares, then the orbits chosen at the fitted values and refits until
        no window moves (at most MAX_REFITS)."""
        nonlocal rejected, refits, settled
        while True:
            out = _fit_names(model, wins, nominal, names, delta_nom, warm, progress)
            rejected += out[-1]
            if not choose_orbits:
                return out
            vals_f, d_f = out[1].values(out[0].x)
            last = refits >= orbit_choice.MAX_REFITS
            if not _choose_orbits(model, wins, vals_f, d_f, progress, 'the fitted values',
                                  apply=not last):
                return out
            if last:
                settled = False
                progress(f'the orbit choice did not settle after {refits} refit(s): the '
                         'windows stay on the orbits they were fitted on')
                return out
            refits += 1
            warm = (vals_f, d_f)
            progress(f'refitting on the orbits chosen at the fitted values (refit {refits})')

    out = run(None)
    first_rms = _rms(out[1].residuals_at(*out[1].values(out[0].x), duty=False))
    signal = _rms(np.concatenate([np.r_[w.up_a - w.up_a.mean(), w.down_a - w.down_a.mean()]
                                  for w in wins]))
    probe = None
    if choose_orbits and first_rms > orbit_choice.PROBE_RELATIVE * signal:
        probe = _orbit_probe(model, wins, *out[1].values(out[0].x), progress)
    probed: dict = {}
    if probe is not None:
        saved = [(w.orbit_hold, w.orbit_hold and (w.orbit_hold.u_rad, w.orbit_hold.ud_rad_s),
                  w.orbit) for w in wins]
        _choose_orbits(model, wins, probe[0], probe[1], progress, 'the probe values',
                       apply=True)
        alt = run(probe)
        alt_rms = _rms(alt[1].residuals_at(*alt[1].values(alt[0].x), duty=False))
        probed = {'c_v_n_m_s': probe[0]['c_v_n_m_s'], 'residual_rms_a': alt_rms,
                  'first_residual_rms_a': first_rms, 'kept': alt_rms < first_rms}
        if alt_rms < first_rms:
            progress(f'the fit from the probe fits better ({alt_rms * 1e3:.1f} mA against '
                     f'{first_rms * 1e3:.1f} mA): kept')
            out = alt
        else:
            progress(f'the fit from the probe fits no better ({alt_rms * 1e3:.1f} mA against '
                     f'{first_rms * 1e3:.1f} mA): the first fit kept')
            for w, (hold, point, rep) in zip(wins, saved):
                w.orbit_hold, w.orbit = hold, rep
                if hold is not None and point is not None:
                    hold.restart(*point)
    res, prob, fitted, fixed, corr, sd, _ = out
    values, delta = prob.values(res.x)
    ci = {}
    for i, name in enumerate(fitted):
        scale = nominal[name] if nominal[name] != 0.0 else 1.0
        ci[name] = (values[name] - 1.96 * sd[i] * scale, values[name] + 1.96 * sd[i] * scale)
    ci[TIME_OFFSET] = (delta - 1.96 * sd[-1] * 1e-3, delta + 1.96 * sd[-1] * 1e-3)
    correlations = {}
    labels = fitted + [TIME_OFFSET]
    for i, j in itertools.combinations(range(len(labels)), 2):
        correlations[f'{labels[i]}|{labels[j]}'] = float(corr[i, j])
    combos = {}
    for drop, (keep, rho) in fixed.items():
        correlations[f'{drop}|{keep}'] = rho
        if rho < 0:
            name, v = f'{keep}*{drop}', values[keep] * values[drop]
            lo, hi = ci[keep][0] * values[drop], ci[keep][1] * values[drop]
        else:
            name, v = f'{keep}/{drop}', values[keep] / values[drop]
            lo, hi = ci[keep][0] / values[drop], ci[keep][1] / values[drop]
        combos[name] = {'value': v, 'ci95': [lo, hi], 'correlation': rho,
                        'members': [keep, drop]}
    per = []
    for w in wins:
        rn = Problem(model, [w], nominal, []).residuals_at(nominal, delta_nom)
        rf = Problem(model, [w], values, []).residuals_at(values, delta)
        c = model.cycle(values, w.frequency_hz, w.path, w.orbit_hold)
        per.append({'frequency_hz': w.frequency_hz, 't0_s': w.t0_s, 't1_s': w.t1_s,
                    'cycles': w.cycles, 'residual_rms_a': {'nominal': _rms(rn),
                                                           'fitted': _rms(rf)},
                    'twin_q2_deg': [math.degrees(c.q2_min_rad), math.degrees(c.q2_max_rad)],
                    'twin_in_domain': c.valid, 'orbit': w.orbit or None})
    labels = fitted + [TIME_OFFSET]
    finite = np.where(np.isfinite(corr), corr, 0.0)
    try:
        cond = float(np.linalg.cond(finite))
    except np.linalg.LinAlgError:
        cond = math.inf
    resid_fit = _rms(prob.residuals_at(values, delta, duty=False))
    reasons = _verdict(rec, wins, fitted, res, values, delta, nominal, resid_fit)
    result = FitResult(
        names=fitted, values=values, start=dict(nominal), ci95=ci,
        correlations=correlations, not_identifiable=combos, time_offset_s=delta,
        residual_nominal_a=resid_nom, residual_fitted_a=resid_fit,
        nominal_time_offset_s=delta_nom, per_window=per, iterations=int(res.nfev),
        sensor_offsets_a=(off_up, off_down), windows=wins,
        correlation_matrix={'names': labels, 'matrix': finite.tolist()},
        condition_number=cond, reasons=reasons, rejected_steps=rejected,
        dropped_windows=dropped, rig_events=dict(rec.rig_events),
        duty_residual_rms={'nominal': nom.duty_rms(nominal), 'fitted': prob.duty_rms(values)},
        drive_train=model.rig_values(values),
        orbit_choice={
            'enabled': choose_orbits, 'refits': refits, 'settled': settled,
            'off_path_hz': [w.frequency_hz for w in wins if w.orbit.get('off_path')],
            'ambiguous_hz': [w.frequency_hz for w in wins if w.orbit.get('ambiguous')],
            'ambiguous_ratio': orbit_choice.AMBIGUOUS_RATIO,
            'max_refits': orbit_choice.MAX_REFITS, 'probe': probed})
    off = result.orbit_choice['off_path_hz']
    if off:
        progress(f'orbits: the window(s) at {", ".join(f"{f:g}" for f in off)} Hz sit on an '
                 'orbit the dwell path\'s run does not reach (fit.json per_frequency[].orbit)')
    for why in reasons:
        progress(f'REFUSED: {why}')
    if not reasons and check_model:
        result.model_error = model_error_report(model, wins, fitted, res, values, delta,
                                                nominal, progress)
        for why in result.model_error.get('findings', []):
            progress(f'MODEL ERROR: {why}')
    progress(f'fitted: residual RMS {result.residual_fitted_a * 1e3:.1f} mA '
             f'(nominal {resid_nom * 1e3:.1f} mA), {res.nfev} evaluations')
    return result


def _fit_names(model: TwinModel, wins: Sequence[Window], nominal: Mapping[str, float],
               names: Sequence[str], delta_s: float,
               warm: tuple[Mapping[str, float], float] | None,
               progress: Callable[[str], None]):
    """The least squares of ``names`` and the time offset (from the start values and
    ``delta_s``, or from ``warm``: values and offset of an earlier fit), a non-separable pair
    fixed and refitted until none is left: (res, prob, fitted, fixed, corr, sd, rejected)."""
    fitted = [n for n in names]
    fixed: dict[str, tuple[str, float]] = {}
    rejected = 0
    while True:
        prob = Problem(model, wins, nominal, fitted)
        if warm is None:
            x0 = np.array([1.0 if nominal[n] != 0.0 else 0.0 for n in fitted]
                          + [delta_s * 1e3])
        else:
            x0 = np.array([warm[0][n] / nominal[n] if nominal[n] != 0.0 else warm[0][n]
                           for n in fitted] + [warm[1] * 1e3])
        res = _solve(prob, x0, progress, f'fit {len(fitted)} parameters')
        # the offset again over its whole range at the fitted values: a better minimum
        # elsewhere restarts the local search from there
        vals_f, d_f = prob.values(res.x)
        ms, rms = prob.scan_offset(vals_f)
        if rms < 0.98 * _rms(res.fun) and abs(ms - d_f * 1e3) > 2 * TIME_OFFSET_GRID_MS:
            progress(f'time offset {ms:.1f} ms fits better than {d_f * 1e3:.1f} ms: refitting '
                     'from there')
            x1 = res.x.copy()
            x1[-1] = ms
            res2 = _solve(prob, x1, progress, f'fit {len(fitted)} parameters (offset)')
            if _rms(res2.fun) < _rms(res.fun):
                res = res2
        rejected += prob.rejected
        cov = _covariance(res)
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        with np.errstate(invalid='ignore', divide='ignore'):
            corr = cov / np.outer(sd, sd)
        pair = None
        for i, j in itertools.combinations(range(len(fitted)), 2):
            if abs(corr[i, j]) > NON_IDENTIFIABLE_CORR:
                pair = (i, j)
                break
        if pair is None:
            break
        a, b = fitted[pair[0]], fitted[pair[1]]
        drop = next((n for n in FIX_PREFERENCE if n in (a, b)), b)
        keep = a if drop == b else b
        fixed[drop] = (keep, float(corr[pair]))
        progress(f'{a} and {b} not separable (correlation {corr[pair]:+.3f}): {drop} kept at '
                 f'{nominal[drop]:g}, refitting')
        fitted.remove(drop)
    return res, prob, fitted, fixed, corr, sd, rejected


def _orbit_probe(model: TwinModel, wins: Sequence[Window], values: Mapping[str, float],
                 delta_s: float, progress: Callable[[str], None]
                 ) -> tuple[dict[str, float], float] | None:
    """Start values for a second fit where the first may sit on the wrong side of a
    bifurcation (None: no reason to think so).

    An orbit that exists only below some c_v (2.5 Hz: c_v <= 0.00135) is not there at the
    start values, so the first fit cannot choose it and may end above that c_v, on the other
    branch, with a residual it cannot lower. At c_v times each of orbit_choice.PROBE_CV
    (other values as fitted) each window's orbits are found and scored; where a window's best
    orbit there is not the one its held branch runs to, the probe values are returned for a
    second fit, started there on the orbits chosen there."""
    name = 'c_v_n_m_s'
    if name not in values:
        return None
    lo, hi = bounds_of(name, values[name])
    prob = Problem(model, wins, values, [])
    for factor in orbit_choice.PROBE_CV:
        cv = float(np.clip(values[name] * factor, lo, hi))
        if cv == values[name]:
            continue
        probe = {**values, name: cv}
        for w in wins:
            if w.orbit_hold is None:
                continue
            ch = orbit_choice.choose_window(
                model, probe, w.frequency_hz, w.path,
                lambda cyc, w=w, probe=probe: prob.window_rms(w, probe, delta_s, cyc))
            if ch is None or ch.report['orbits_found'] in (None, 0, 1):
                continue
            own = model.run_from(probe, w.frequency_hz, w.orbit_hold.u_rad,
                                 w.orbit_hold.ud_rad_s)
            if not own.valid or orbit_choice.poincare_distance(
                    own.u_end, own.ud_end, ch.chosen.cycle.u_end, ch.chosen.cycle.ud_end,
                    w.frequency_hz) > 10 * orbit_choice.SAME_ORBIT:
                progress(f'{w.frequency_hz:g} Hz window: at c_v {cv:.4g} another orbit '
                         'than its branch fits it best: fitting again from there')
                return probe, delta_s
    return None


def _choose_orbits(model: TwinModel, wins: Sequence[Window], values: Mapping[str, float],
                   delta_s: float, progress: Callable[[str], None], where: str,
                   apply: bool) -> bool:
    """Choose each window's orbit at these values (orbit_choice.choose_window; the report in
    ``w.orbit``); ``apply``: hold the windows on their choices. True if any window's orbit
    changed."""
    prob = Problem(model, wins, values, [])
    moved = False
    for w in wins:
        ch = orbit_choice.choose_window(
            model, values, w.frequency_hz, w.path,
            lambda cyc, w=w: prob.window_rms(w, values, delta_s, cyc), w.orbit_hold)
        if ch is None:
            continue
        moves = orbit_choice.changed(w.orbit_hold, ch)
        if moves:
            moved = True
            k = ch.chosen.index
            side = "the dwell path's run" if ch.chosen.from_path else "not the dwell path's run"
            progress(f'{w.frequency_hz:g} Hz window: on orbit {k if k is not None else "?"} '
                     f'of {ch.report["orbits_found"]} at {where} ({side}, residual '
                     f'{ch.report["chosen"]["residual_rms_a"] * 1e3:.1f} mA)')
        if apply or not moves:
            w.orbit_hold = ch.hold
            w.orbit = ch.report
        if ch.report['ambiguous']:
            progress(f'{w.frequency_hz:g} Hz window: ambiguous orbit at {where} (the second '
                     f'fits within {ch.report["second_best_ratio"]:.3f}x the best residual)')
    return moved


def _verdict(rec: RigRecord, wins: Sequence[Window], fitted: Sequence[str], res,
             values: Mapping[str, float], delta: float, start: Mapping[str, float],
             resid: float) -> list[str]:
    """Why a converged fit is still no answer (each one line; [] = the fit holds)."""
    out = []
    for k, name in enumerate(fitted):
        lo, hi = res.lo[k], res.hi[k]
        span = hi - lo
        x = res.x[k]
        for edge, word in ((lo, 'lower'), (hi, 'upper')):
            if math.isfinite(edge) and abs(x - edge) <= AT_BOUND * span:
                scale = start[name] if start[name] != 0.0 else 1.0
                out.append(f'{name} ends at its {word} bound {edge * scale:.4g} (the data want '
                           'a value outside the physical range)')
    if abs(delta * 1e3 - TIME_OFFSET_RANGE_MS[0]) < 0.1 or \
            abs(delta * 1e3 - TIME_OFFSET_RANGE_MS[1]) < 0.1:
        out.append(f'time offset ends at its bound ({delta * 1e3:.1f} ms)')
    signal = _rms(np.concatenate([np.r_[w.up_a - w.up_a.mean(), w.down_a - w.down_a.mean()]
                                  for w in wins]))
    rel = resid / signal if signal > 0 else math.inf
    if rel > MAX_RELATIVE_RESIDUAL:
        out.append(f'residual RMS {resid * 1e3:.1f} mA is {rel:.0%} of the rig\'s '
                   f'waveform variation ({signal * 1e3:.1f} mA RMS; at most '
                   f'{MAX_RELATIVE_RESIDUAL:.0%}): the twin cannot reproduce these currents')
    low = [n for n in ('motor.efficiency', 'motor.torque_constant_n_m_per_a')
           if n in fitted and res.x[fitted.index(n)] >= res.hi[fitted.index(n)] * (1 - AT_BOUND)]
    if low:
        out.insert(0, 'the rig\'s currents are below those of any physical twin (the fit '
                   'pushes ' + ' and '.join(low) + ' to their upper bounds): its wing is '
                   'likely off the model\'s branch, folded through the valid fold range '
                   '(a start from rest at low joint damping does that; batwing_fit README)')
    ev = rec.rig_events
    if ev.get('wing_domain_exits', 0) or ev.get('wing_resets', 0):
        out.append(f'the rig reports its wing left the model\'s valid domain '
                   f'{ev.get("wing_domain_exits", 0)} time(s) and reset '
                   f'{ev.get("wing_resets", 0)} time(s): its currents are not the model\'s')
    return out


#: model-error findings (issue #22 section 5): a length scale of the links that would remove at
#: least this share of the fitted residual's sum of squares (first order, after the fitted
#: parameters took what they can: a score test) says the wing's geometry is not the twin's
GEOMETRY_EXPLAINED = 0.25
#: held-out windows predicted worse than this times the fitted residual: the fitted values
#: depend on which frequencies they were fitted on (the structure absorbs a model error)
HELD_OUT_RATIO = 1.5
#: harmonics of the crank phase in the residual-structure report
HARMONICS = 3


def _harmonics(phase: np.ndarray, r: np.ndarray, k_max: int = HARMONICS) -> list[float]:
    """Amplitudes of harmonics 1..k_max of r over the bin phases (least squares) [A]."""
    cols = [np.ones_like(phase)]
    for k in range(1, k_max + 1):
        cols += [np.cos(k * phase), np.sin(k * phase)]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), r, rcond=None)
    return [float(math.hypot(coef[2 * k - 1], coef[2 * k])) for k in range(1, k_max + 1)]


def _bin_phase(w: Window) -> np.ndarray:
    return (np.arange(w.bins)[w.counts > 0] + 0.5) * TWO_PI / w.bins


def model_error_report(model: TwinModel, wins: Sequence[Window], fitted: Sequence[str], res,
                       values: Mapping[str, float], delta: float,
                       start: Mapping[str, float],
                       progress: Callable[[str], None] = lambda _m: None) -> dict:
    """What the fitted twin does not explain, and whether that is a model error.

    * **structure**: the fitted residual per window and motor against crank phase: its RMS,
      mean and harmonics 1..HARMONICS (least squares over the bins), the share of its sum of
      squares those carry, and the residual's mean over the windows per phase bin;
    * **held_out**: the windows split in two alternating folds (by frequency); each fold
      refitted alone (from the full fit's values) and the other fold's windows predicted:
      per window and overall RMS, and the ratio to the fitted residual;
    * **geometry**: the score test of one length scale of the links (LENGTH_SCALE): its
      Jacobian column at the fitted values with the fitted directions projected out, the
      share of the residual's sum of squares it would remove to first order, and the scale
      it points to.

    ``findings`` (the verdict ``model_error`` where not empty) names each test over its
    threshold (GEOMETRY_EXPLAINED, HELD_OUT_RATIO)."""
    out: dict = {'thresholds': {'geometry_explained': GEOMETRY_EXPLAINED,
                                'held_out_ratio': HELD_OUT_RATIO}}
    findings: list[str] = []
    prob = Problem(model, wins, start, fitted)
    fitted_rms = _rms(prob.residuals_at(values, delta, duty=False))
    # structure against crank phase and frequency
    rows = []
    by_bin: dict[str, list] = {'upstroke_a': [], 'downstroke_a': []}
    for w in wins:
        pu, pd = prob.predict(w, values, delta)
        ph = _bin_phase(w)
        row = {'frequency_hz': w.frequency_hz}
        for key, r in (('upstroke', w.up_a - pu), ('downstroke', w.down_a - pd)):
            h = _harmonics(ph, r)
            ss = float(r @ r)
            low = r.size * (float(np.mean(r)) ** 2 + 0.5 * sum(a * a for a in h))
            row[key] = {'rms_a': _rms(r), 'mean_a': float(np.mean(r)),
                        'harmonics_a': h, 'low_harmonic_share': low / ss if ss > 0 else 0.0}
            if w.counts.min() > 0:
                by_bin[f'{key}_a'].append(r)
        rows.append(row)
    out['structure'] = {
        'per_window': rows,
        'rms_by_frequency_a': {f'{w.frequency_hz:g}': _rms(np.r_[
            w.up_a - prob.predict(w, values, delta)[0],
            w.down_a - prob.predict(w, values, delta)[1]]) for w in wins},
        'by_phase': ({'phase_deg': list(np.degrees(_bin_phase(wins[0]))),
                      'upstroke_a': list(np.mean(by_bin['upstroke_a'], axis=0)),
                      'downstroke_a': list(np.mean(by_bin['downstroke_a'], axis=0))}
                     if by_bin['upstroke_a'] else {}),
    }
    # held-out prediction: alternating folds
    if len(wins) >= 3:
        folds = [list(wins[0::2]), list(wins[1::2])]
        per = []
        refits = []
        for k, train in enumerate(folds):
            test = folds[1 - k]
            pk = Problem(model, train, start, fitted)
            try:
                rk = _solve(pk, res.x.copy(), lambda _m: None, f'held-out fold {k}',
                            max_nfev=40)
            except FitInputError:
                continue
            vk, dk = pk.values(rk.x)
            refits.append({'fitted_on_hz': [w.frequency_hz for w in train],
                           'values': {n: float(vk[n]) for n in fitted},
                           'time_offset_s': dk})
            for w in test:
                r = Problem(model, [w], vk, []).residuals_at(vk, dk, duty=False)
                per.append({'frequency_hz': w.frequency_hz, 'residual_rms_a': _rms(r)})
        per.sort(key=lambda d: d['frequency_hz'])
        if per:
            ho = float(np.sqrt(np.mean([d['residual_rms_a'] ** 2 for d in per])))
            ratio = ho / fitted_rms if fitted_rms > 0 else math.inf
            out['held_out'] = {'per_window': per, 'residual_rms_a': ho,
                               'fitted_residual_rms_a': fitted_rms, 'ratio': ratio,
                               'folds': refits}
            if not math.isfinite(ratio) or ratio > HELD_OUT_RATIO:
                findings.append(f'held-out windows predicted at {ho * 1e3:.1f} mA RMS, '
                                f'{ratio:.2f}x the fitted residual (at most '
                                f'{HELD_OUT_RATIO:g}x): the values depend on the frequencies '
                                'they were fitted on')
    # geometry: score test of one length scale
    if LENGTH_SCALE not in fitted and not any(n in fitted for n in ('l_a_m', 'l_f_m',
                                                                    'l_h_m')):
        h = 0.01
        moved = {**values, LENGTH_SCALE: float(values.get(LENGTH_SCALE, 1.0)) + h}
        r0 = prob.residuals_at(values, delta)
        r1 = Problem(model, wins, start, fitted).residuals_at(moved, delta)
        if np.all(np.isfinite(r1)) and res.jac.shape[0] == r0.size:
            j = (r1 - r0) / h
            J = np.asarray(res.jac)
            coef, *_ = np.linalg.lstsq(J, j, rcond=None)
            q = j - J @ coef
            qq = float(q @ q)
            ss = float(r0 @ r0)
            explained = (float(q @ r0) ** 2 / (qq * ss)) if qq > 0 and ss > 0 else 0.0
            step = -float(q @ r0) / qq if qq > 0 else 0.0
            out['geometry'] = {'parameter': LENGTH_SCALE, 'explained_share': explained,
                               'suggested_scale': float(values.get(LENGTH_SCALE, 1.0)) + step}
            if explained >= GEOMETRY_EXPLAINED:
                findings.append(f'one length scale of the links ({1.0 + step:.3f}x) would '
                                f'remove {explained:.0%} of the residual (at most '
                                f'{GEOMETRY_EXPLAINED:.0%}): the wing\'s geometry is not the '
                                f'twin\'s (try --fit ...,{LENGTH_SCALE})')
    out['findings'] = findings
    progress('model check: ' + ('; '.join(findings) if findings else 'no model error found')
             + (f' (held-out {out["held_out"]["ratio"]:.2f}x fitted' if 'held_out' in out
                else ' (') + (f', length scale explains '
                              f'{out["geometry"]["explained_share"]:.0%})'
                              if 'geometry' in out else ')'))
    return out


def evaluate(rec: RigRecord, values: Mapping[str, float], time_offset_s: float | None = None,
             params_path: str | None = None, bins: int = 60, settle_cycles: float = 10.0,
             model: TwinModel | None = None,
             choose_orbits: bool = True) -> tuple[float, float]:
    """Residual RMS [A] of the twin with ``values`` on a record, and the time offset used
    (fitted alone when None). The held-out check of a fit. ``choose_orbits``: each window on
    the orbit that fits it best at these values (as :func:`fit` does; the offset fitted again
    if a window is not on its dwell path's run), else on the path's run."""
    model = model or TwinModel(params_path)
    off = sensor_offsets(rec)
    wins = windows(rec, settle_cycles=settle_cycles, bins=bins, offsets=off[:2])
    prob = Problem(model, wins, dict(values), [])

    def offset() -> float:
        ms, _ = prob.scan_offset(dict(values))
        res = _solve(prob, np.array([ms]), lambda _m: None, 'evaluate')
        return float(res.x[-1]) * 1e-3

    d = offset() if time_offset_s is None else time_offset_s
    if choose_orbits and _choose_orbits(model, wins, values, d, lambda _m: None, 'evaluate',
                                        apply=True) and time_offset_s is None:
        d = offset()
    return _rms(prob.residuals_at(values, d, duty=False)), d


def compare_twins(rec: RigRecord, params_path: str | None, bins: int = 60,
                  settle_cycles: float = 10.0) -> tuple[float, float]:
    """Residual RMS [A] of the nominal twin (Table I) and of the twin on ``params_path`` (e.g.
    a batwing-fit params.yaml that sim_node ran on: ``batwing-run --twin-params``) against a
    rig record's steady currents, each with its own time offset fitted; what the main job's
    report prints for a run on fitted parameters."""
    nominal, _ = evaluate(rec, {}, None, bins=bins, settle_cycles=settle_cycles,
                          model=TwinModel(None, rig=SIM_NODE_RIG))
    on_file, _ = evaluate(rec, {}, None, bins=bins, settle_cycles=settle_cycles,
                          model=TwinModel(params_path, rig=SIM_NODE_RIG))
    return nominal, on_file
