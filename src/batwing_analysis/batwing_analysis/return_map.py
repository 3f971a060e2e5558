"""Return maps of peak sequences (the paper's Fig. 7) and their steady-state figures.

A return map pairs each peak with the next one, (p_n, p_n+1). A steady limit cycle is a fixed
point on the diagonal; the slope of the map there (a least-squares line through the recent
pairs) estimates the cycle's Floquet multiplier: |slope| < 1 means the cycle attracts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from batwing_analysis.errors import AnalysisError, EmptySignalError


@dataclass(frozen=True)
class ReturnMapFigures:
    """Figures of one signal's return map (NaN where undetermined)."""

    peak_count: int
    mean: float                  # of the recent peaks
    spread: float                # standard deviation of the recent peaks
    diagonal_distance: float     # RMS distance of the recent pairs from the diagonal
    fixed_point_slope: float     # least-squares slope through the recent pairs
    settled: bool
    settling_time_s: float       # first peak to the first peak after which spread stays low
    first_half_mean: float
    second_half_mean: float
    first_half_spread: float
    second_half_spread: float
    cycle_frequency_hz: float    # from the last peak interval
    mean_cycle_frequency_hz: float  # recent peaks: intervals over their total duration

    def as_dict(self) -> dict[str, float | int | bool]:
        return asdict(self)


def pairs(values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The return map: abscissae p_n and ordinates p_n+1."""
    v = np.asarray(values, dtype=np.float64)
    return v[:-1], v[1:]


def fixed_point_slope(values: ArrayLike, rel_tol: float = 1e-9) -> float:
    """Least-squares slope of p_n+1 against p_n; NaN with fewer than 3 pairs or no spread."""
    x, y = pairs(values)
    if x.size < 3:
        return math.nan
    dx = x - x.mean()
    sxx = float(dx @ dx)
    if sxx <= (rel_tol * max(1.0, float(np.abs(x).max()))) ** 2 * x.size:
        return math.nan
    return float(dx @ (y - y.mean()) / sxx)


def diagonal_distance(values: ArrayLike) -> float:
    """RMS perpendicular distance of the pairs from the diagonal p_n+1 = p_n."""
    x, y = pairs(values)
    if x.size == 0:
        return math.nan
    return float(np.sqrt(np.mean((y - x) ** 2) / 2.0))


def settling_index(values: ArrayLike, threshold: float, window: int) -> int | None:
    """First peak k after which the spread (std over ``window`` peaks) stays under threshold.

    Returns None when the record never settles (or is shorter than one window).
    """
    v = np.asarray(values, dtype=np.float64)
    if window < 2:
        raise AnalysisError(f'settling window {window!r} must be >= 2 peaks')
    if v.size < window:
        return None
    w = np.lib.stride_tricks.sliding_window_view(v, window)
    s = w.std(axis=1)
    bad = np.flatnonzero(s >= threshold)
    if bad.size == 0:
        return 0
    k = int(bad[-1]) + 1
    return k if k < s.size else None


def cycle_frequencies(times_s: ArrayLike) -> NDArray[np.float64]:
    """Cycle-by-cycle frequency [Hz] from the intervals between successive peaks."""
    t = np.asarray(times_s, dtype=np.float64)
    dt = np.diff(t)
    with np.errstate(divide='ignore'):
        return np.where(dt > 0.0, 1.0 / np.where(dt > 0.0, dt, 1.0), math.nan)


def _mean_frequency(t: NDArray[np.float64]) -> float:
    """Cycles per second over the peaks: (n - 1) intervals over their total duration."""
    if t.size < 2 or not t[-1] > t[0]:
        return math.nan
    return float((t.size - 1) / (t[-1] - t[0]))


def _mean_std(v: NDArray[np.float64]) -> tuple[float, float]:
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std())


def return_map_figures(times_s: ArrayLike, values: ArrayLike, recent: int = 50,
                       settle_threshold: float | None = None,
                       settle_window: int = 5) -> ReturnMapFigures:
    """Figures of the return map of the peaks (times [s], values) of one signal.

    ``recent``: how many of the latest peaks the mean, spread, diagonal distance, slope and
    mean frequency use. ``settle_threshold``: spread (std over ``settle_window`` peaks) under
    which the signal counts as settled, in signal units; None uses 2 % of the mean |peak|.
    The first/second halves split the peaks of the whole record by count, as the paper colours
    its Fig. 7.
    """
    t = np.asarray(times_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise EmptySignalError('no peaks: cannot build a return map of an empty peak series')
    if t.shape != v.shape:
        raise AnalysisError(f'peak times {t.shape} and values {v.shape} differ in shape')
    if recent < 2:
        raise AnalysisError(f'recent {recent!r} must be >= 2 peaks')
    r = v[-recent:]
    mean, spread = _mean_std(r)
    if settle_threshold is None:
        settle_threshold = 0.02 * float(np.mean(np.abs(v)))
    k = settling_index(v, settle_threshold, settle_window)
    half = v.size // 2
    m1, s1 = _mean_std(v[:half])
    m2, s2 = _mean_std(v[half:])
    f = cycle_frequencies(t[-recent:])
    return ReturnMapFigures(
        peak_count=int(v.size), mean=mean, spread=spread,
        diagonal_distance=diagonal_distance(r), fixed_point_slope=fixed_point_slope(r),
        settled=k is not None,
        settling_time_s=float(t[k] - t[0]) if k is not None else math.nan,
        first_half_mean=m1, second_half_mean=m2, first_half_spread=s1, second_half_spread=s2,
        cycle_frequency_hz=float(f[-1]) if f.size else math.nan,
        mean_cycle_frequency_hz=_mean_frequency(t[-recent:]))


class PeakHistory:
    """The peaks of one signal so far (bounded), with their return-map figures on demand."""

    def __init__(self, capacity: int = 100_000) -> None:
        self.capacity = capacity
        self._t = np.empty(0)
        self._v = np.empty(0)
        self.count = 0

    def extend(self, times_s: ArrayLike, values: ArrayLike) -> None:
        self._t = np.concatenate((self._t, np.asarray(times_s, dtype=np.float64)))
        self._v = np.concatenate((self._v, np.asarray(values, dtype=np.float64)))
        self.count += int(np.asarray(values).size)
        if self._v.size > self.capacity:
            self._t, self._v = self._t[-self.capacity:], self._v[-self.capacity:]

    @property
    def times_s(self) -> NDArray[np.float64]:
        return self._t

    @property
    def values(self) -> NDArray[np.float64]:
        return self._v


@dataclass(frozen=True)
class CycleFigures:
    """Rig against twin over one cycle of the twin (its peak to its next peak)."""

    cycle_start_s: float
    cycle_period_s: float
    phase_lag_s: float
    phase_lag_rad: float
    amplitude_ratio: float
    rig_mean_a: float
    twin_mean_a: float


def compare_cycle(twin_peak_t0: float, twin_peak_t1: float, rig_peak_times: ArrayLike,
                  rig_t: ArrayLike, rig_x: ArrayLike, twin_t: ArrayLike,
                  twin_x: ArrayLike) -> CycleFigures | None:
    """Lag and amplitude of the rig against the twin over the twin cycle [t0, t1).

    The lag is the rig peak nearest to t0 (within half a period) minus t0, positive when the
    rig lags. Amplitudes are peak-to-peak of the filtered samples over the twin cycle and over
    the same cycle shifted by the lag for the rig. None when no rig peak matches or a window
    has fewer than 3 samples.
    """
    period = twin_peak_t1 - twin_peak_t0
    if not period > 0.0:
        return None
    rp = np.asarray(rig_peak_times, dtype=np.float64)
    if rp.size == 0:
        return None
    j = int(np.argmin(np.abs(rp - twin_peak_t0)))
    lag = float(rp[j] - twin_peak_t0)
    if abs(lag) > 0.5 * period:
        return None
    rt, rx = np.asarray(rig_t), np.asarray(rig_x)
    tt, tx = np.asarray(twin_t), np.asarray(twin_x)
    twin_sel = (tt >= twin_peak_t0) & (tt < twin_peak_t1)
    rig_sel = (rt >= twin_peak_t0 + lag) & (rt < twin_peak_t1 + lag)
    if np.count_nonzero(twin_sel) < 3 or np.count_nonzero(rig_sel) < 3:
        return None
    twin_ptp = float(np.ptp(tx[twin_sel]))
    rig_ptp = float(np.ptp(rx[rig_sel]))
    return CycleFigures(
        cycle_start_s=float(twin_peak_t0), cycle_period_s=float(period), phase_lag_s=lag,
        phase_lag_rad=2.0 * math.pi * lag / period,
        amplitude_ratio=rig_ptp / twin_ptp if twin_ptp > 0.0 else math.nan,
        rig_mean_a=float(rx[rig_sel].mean()), twin_mean_a=float(tx[twin_sel].mean()))


class CycleComparator:
    """Pairs twin cycles with the rig's samples and peaks as both streams arrive.

    A twin cycle runs from one twin peak to the next. It is compared (:func:`compare_cycle`)
    once the rig's stream has gone half a period past its end and the rig's peak detector has
    decided every peak that could match (``rig_decision_lag_s`` behind its newest sample).
    Cycles that cannot be compared within ``keep_s`` are dropped and counted.
    """

    def __init__(self, rig_decision_lag_s: float, keep_s: float = 10.0) -> None:
        self.rig_decision_lag_s = rig_decision_lag_s
        self.keep_s = keep_s
        self._rig_t = np.empty(0)
        self._rig_x = np.empty(0)
        self._twin_t = np.empty(0)
        self._twin_x = np.empty(0)
        self._rig_peaks = np.empty(0)
        self._last_twin_peak: float | None = None
        self._pending: list[tuple[float, float]] = []
        self.dropped = 0

    @staticmethod
    def _append(t: NDArray[np.float64], x: NDArray[np.float64], tn: ArrayLike, xn: ArrayLike,
                keep_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        tn = np.asarray(tn, dtype=np.float64)
        xn = np.asarray(xn, dtype=np.float64)
        ok = np.isfinite(xn)
        t = np.concatenate((t, tn[ok]))
        x = np.concatenate((x, xn[ok]))
        if t.size and t[0] < t[-1] - keep_s:
            i = int(np.searchsorted(t, t[-1] - keep_s))
            t, x = t[i:], x[i:]
        return t, x

    def add_rig(self, t: ArrayLike, x: ArrayLike, peak_times: ArrayLike) -> None:
        self._rig_t, self._rig_x = self._append(self._rig_t, self._rig_x, t, x, self.keep_s)
        self._rig_peaks = np.concatenate((self._rig_peaks, np.asarray(peak_times, float)))
        if self._rig_t.size:
            self._rig_peaks = self._rig_peaks[self._rig_peaks >= self._rig_t[0] - self.keep_s]

    def add_twin(self, t: ArrayLike, x: ArrayLike, peak_times: ArrayLike) -> None:
        self._twin_t, self._twin_x = self._append(self._twin_t, self._twin_x, t, x,
                                                  self.keep_s)
        for tp in np.asarray(peak_times, dtype=np.float64):
            if self._last_twin_peak is not None:
                self._pending.append((self._last_twin_peak, float(tp)))
            self._last_twin_peak = float(tp)

    def ready(self) -> list[CycleFigures]:
        """The cycles that can be compared now, oldest first."""
        out: list[CycleFigures] = []
        if not self._pending or self._rig_t.size == 0:
            if len(self._pending) > 100:
                self.dropped += len(self._pending) - 100
                del self._pending[:-100]
            return out
        rig_now = float(self._rig_t[-1])
        keep: list[tuple[float, float]] = []
        for t0, t1 in self._pending:
            half = 0.5 * (t1 - t0)
            if rig_now - self.rig_decision_lag_s >= t0 + half and rig_now >= t1 + half:
                c = compare_cycle(t0, t1, self._rig_peaks, self._rig_t, self._rig_x,
                                  self._twin_t, self._twin_x)
                if c is None:
                    self.dropped += 1
                else:
                    out.append(c)
            elif rig_now - t1 > self.keep_s:
                self.dropped += 1
            else:
                keep.append((t0, t1))
        self._pending = keep[-100:]
        return out
