"""Streaming peak detection with a prominence rule, equal to ``scipy.signal.find_peaks``.

A peak is a local maximum (the middle of a flat top, rounded down, as scipy does) whose
prominence, measured within a window of ``wlen`` samples centred on it, is at least
``prominence``. The window bounds how far ahead the detector must look: a peak is decided as
soon as ``wlen // 2`` samples after it have arrived, so noise ripples (small prominence) are
never counted and the result is that of ``find_peaks(x, prominence=p, wlen=w, height=h)`` over
the whole series (:meth:`StreamingPeakDetector.flush` decides the last peaks as scipy does at
the end of the series). Peak times are corrected for the group delay of the causal low-pass
that preceded detection.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal as sps

from batwing_analysis.errors import PeakSettingsError


@dataclass(frozen=True)
class PeakSettings:
    """Prominence rule: ``prominence`` in signal units, window ``wlen`` in samples (>= 3)."""

    prominence: float
    wlen: int
    height: float | None = None
    relative_prominence: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.relative_prominence < 1.0:
            raise PeakSettingsError(
                f'relative_prominence {self.relative_prominence!r} must be in [0, 1)')
        if not np.isfinite(self.prominence) or self.prominence <= 0.0:
            raise PeakSettingsError(f'prominence {self.prominence!r} must be finite and > 0')
        if isinstance(self.wlen, bool) or int(self.wlen) != self.wlen or self.wlen < 3:
            raise PeakSettingsError(f'wlen {self.wlen!r} must be an integer >= 3 samples')
        if self.height is not None and not np.isfinite(self.height):
            raise PeakSettingsError(f'height {self.height!r} must be finite or None')

    @classmethod
    def from_seconds(cls, prominence: float, window_s: float, sample_rate_hz: float,
                     height: float | None = None,
                     relative_prominence: float = 0.0) -> PeakSettings:
        """Settings with the prominence window given in seconds."""
        if not np.isfinite(window_s) or window_s * sample_rate_hz < 3:
            raise PeakSettingsError(
                f'window_s {window_s!r} must span at least 3 samples at {sample_rate_hz!r} Hz')
        return cls(prominence, int(round(window_s * sample_rate_hz)), height,
                   relative_prominence)

    def find_peaks_kwargs(self) -> dict[str, float | int | None]:
        """The equivalent keyword arguments of ``scipy.signal.find_peaks`` (the first stage;
        with ``relative_prominence`` > 0 apply :func:`select_dominant` to its result)."""
        return {'prominence': self.prominence, 'wlen': self.wlen, 'height': self.height}


class Peaks(NamedTuple):
    """Peaks found, in order: sample index, delay-corrected time [s], value, prominence."""

    index: NDArray[np.int64]
    time_s: NDArray[np.float64]
    value: NDArray[np.float64]
    prominence: NDArray[np.float64]

    @staticmethod
    def empty() -> Peaks:
        return Peaks(np.empty(0, np.int64), np.empty(0), np.empty(0), np.empty(0))

    @staticmethod
    def concat(parts: list[Peaks]) -> Peaks:
        if not parts:
            return Peaks.empty()
        return Peaks(*(np.concatenate([getattr(p, f) for p in parts]) for f in Peaks._fields))


class StreamingPeakDetector:
    """Feed (time, value) chunks; get the peaks decided by each chunk.

    Memory is bounded: only the samples still needed for undecided peaks are kept (about
    ``wlen`` samples), except along a flat top, which is kept up to ``max_buffer`` samples.
    """

    def __init__(self, settings: PeakSettings, delay_s: float = 0.0,
                 max_buffer: int | None = None) -> None:
        self.settings = settings
        self.delay_s = float(delay_s)
        self.max_buffer = max_buffer or max(8 * settings.wlen, 1 << 16)
        self._half = settings.wlen // 2
        self._x = np.empty(0)
        self._t = np.empty(0)
        self._off = 0            # global index of self._x[0]
        self._next = 0           # peaks at global index < _next are decided
        self.dominance = (DominanceStage(self._half, settings.relative_prominence)
                          if settings.relative_prominence > 0.0 else None)
        self.samples_in = 0
        self.peak_count = 0
        #: every local maximum up to this (delay-corrected) time has been decided [s]
        self.decided_until_s = -math.inf

    def process(self, t: ArrayLike, x: ArrayLike) -> Peaks:
        """Append a chunk (times [s], finite values) and return the peaks it decided."""
        ts = np.asarray(t, dtype=np.float64)
        xs = np.asarray(x, dtype=np.float64)
        if ts.shape != xs.shape or xs.ndim != 1:
            raise ValueError(f'times {ts.shape} and values {xs.shape} must be equal 1-D shapes')
        if xs.size:
            self._x = np.concatenate((self._x, xs)) if self._x.size else xs.copy()
            self._t = np.concatenate((self._t, ts)) if self._t.size else ts.copy()
            self.samples_in += xs.size
        return self._decide(final=False)

    def flush(self) -> Peaks:
        """Decide the remaining peaks as if the series ended here (as find_peaks does)."""
        return self._decide(final=True)

    def _decide(self, final: bool) -> Peaks:
        buf = self._x
        n_total = self._off + buf.size
        if buf.size < 3:
            return Peaks.empty()
        d = np.diff(buf)
        nz = np.flatnonzero(d)
        rising = d[nz] > 0.0
        pairs = np.flatnonzero(rising[:-1] & ~rising[1:])
        rise = nz[pairs]
        peaks_local = (rise + 1 + nz[pairs + 1]) // 2
        pending = peaks_local + self._off >= self._next
        peaks_local, rise = peaks_local[pending], rise[pending]
        if final:
            ready = np.ones(peaks_local.size, dtype=bool)
        else:
            ready = peaks_local + self._off + self._half <= n_total - 1
        out = Peaks.empty()
        chosen = peaks_local[ready]
        if chosen.size:
            s = self.settings
            keep = np.ones(chosen.size, dtype=bool)
            if s.height is not None:
                keep &= buf[chosen] >= s.height
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', RuntimeWarning)  # PeakPropertyWarning
                prom = sps.peak_prominences(buf, chosen, wlen=s.wlen)[0]
            keep &= prom >= s.prominence
            sel = chosen[keep]
            out = Peaks(sel + self._off, self._t[sel] - self.delay_s, buf[sel].copy(),
                        prom[keep])
            self._next = int(chosen[-1]) + self._off + 1
        # every local maximum at or before local index `upto` is decided (a rise still
        # waiting for its fall, a flat top, may end in a peak anywhere after it)
        upto = buf.size - 1 - self._half
        if nz.size and rising[-1]:
            upto = min(upto, int(nz[-1]))
        if final:
            self.decided_until_s = math.inf
        elif upto >= 0:
            self.decided_until_s = max(self.decided_until_s,
                                       float(self._t[upto]) - self.delay_s)
        if self.dominance is not None:
            out = self.dominance.process(out, n_total, final)
        self.peak_count += out.index.size
        # Trim what no future decision needs: the left window of the earliest possible peak.
        waiting = rise[~ready]
        if waiting.size:
            first_rise = int(waiting[0])
        elif nz.size and rising[-1]:
            first_rise = int(nz[-1])       # a rise not yet followed by a fall
        else:
            first_rise = buf.size - 1      # any future rise starts at the last sample or later
        cut = max(0, first_rise - self._half - 1)
        cut = max(cut, buf.size - self.max_buffer)
        if cut > 0:
            self._x = buf[cut:].copy()
            self._t = self._t[cut:].copy()
            self._off += cut
        return out


class DominanceStage:
    """Second stage: keep the first-stage peaks that dominate their neighbourhood.

    A peak is kept when its prominence is at least ``relative`` times the largest prominence
    of the first-stage peaks within ``half`` samples of it (:func:`select_dominant` is the
    whole-series rule). Fed the first-stage peaks in order with the detector's sample count, it
    decides a peak once ``2 * half`` samples have followed it.
    """

    def __init__(self, half: int, relative: float) -> None:
        self.half = int(half)
        self.relative = float(relative)
        self._stage1 = Peaks.empty()  # first-stage peaks kept for the rule
        self._next2 = 0          # first-stage peaks at index < _next2 passed the stage

    def process(self, new: Peaks, n_total: int, final: bool = False) -> Peaks:
        st = Peaks.concat([self._stage1, new]) if new.index.size else self._stage1
        half = self.half
        horizon = math.inf if final else n_total - 1 - 2 * half
        undecided = st.index >= self._next2
        ready = undecided & (st.index <= horizon)
        keep = np.flatnonzero(ready)
        if keep.size:
            ref = neighbourhood_max(st.index, st.prominence, half)
            keep = keep[st.prominence[keep] >= self.relative * ref[keep]]
        if ready.any():
            self._next2 = int(st.index[np.flatnonzero(ready)[-1]]) + 1
        first_needed = st.index[undecided & ~ready]
        limit = (int(first_needed[0]) if first_needed.size else self._next2) - half
        self._stage1 = Peaks(*(getattr(st, f)[st.index >= limit] for f in Peaks._fields))
        return Peaks(st.index[keep], st.time_s[keep], st.value[keep], st.prominence[keep])


def select_dominant(index: ArrayLike, prominence: ArrayLike, half: int,
                    relative: float) -> NDArray[np.bool_]:
    """The dominance rule on a whole series (reference for the streaming second stage): a
    peak is kept when its prominence is at least ``relative`` times the largest prominence
    of the peaks within ``half`` samples of it."""
    idx = np.asarray(index)
    prom = np.asarray(prominence, dtype=np.float64)
    keep = np.zeros(idx.size, dtype=bool)
    for j in range(idx.size):  # deliberately plain: the reference for the vectorised stage
        near = np.abs(idx - idx[j]) <= half
        keep[j] = prom[j] >= relative * prom[near].max()
    return keep


def neighbourhood_max(index: NDArray[np.int64], prominence: NDArray[np.float64],
                      half: int) -> NDArray[np.float64]:
    """For each peak (sorted by index), the largest prominence within ``half`` samples."""
    n = index.size
    ref = prominence.copy()
    if n < 2:
        return ref
    lo = np.searchsorted(index, index - half, side='left')
    hi = np.searchsorted(index, index + half, side='right')
    j = np.arange(n)
    for k in range(1, int(max((hi - j).max(), (j - lo).max() + 1))):
        right = j + k < hi
        ref[right] = np.maximum(ref[right], prominence[(j + k)[right]])
        left = j - k >= lo
        ref[left] = np.maximum(ref[left], prominence[(j - k)[left]])
    return ref


def detect_peaks(t: ArrayLike, x: ArrayLike, settings: PeakSettings,
                 delay_s: float = 0.0) -> Peaks:
    """Peaks of a whole series: the streaming detector fed in one chunk, then flushed."""
    det = StreamingPeakDetector(settings, delay_s, max_buffer=np.asarray(x).size + 1)
    first = det.process(t, x)
    return Peaks.concat([first, det.flush()])
