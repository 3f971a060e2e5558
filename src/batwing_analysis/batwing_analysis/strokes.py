"""Peaks per stroke and the stroboscopic section, from the flap phase the sources report.

The rig and the twin stamp each MotorCurrents sample with the crank / flap phase
(``flap_phase_rad`` in [0, 2 pi), NaN where not known). With the shoulder at
q1 = -A cos(phase) + q1_mean (batwing_sim's and the rig's convention) the wing rises while the
phase is in [0, pi) (the upstroke) and falls in [pi, 2 pi) (the downstroke).

- :class:`PhaseTrack` keeps, per source, the runs of consecutive samples in one stroke (a new
  run each time the stroke changes or the phase becomes unknown) and the times at which the
  phase passes the section phase.
- :class:`StrokePicker` keeps one peak per stroke run: the largest of the detector's peaks whose
  (delay-corrected) time falls in that run. A run's peak is decided once the run has ended and
  the detector has decided every peak up to its end, so that each stroke's return map has one
  point per flap cycle.
- :class:`SectionSampler` takes the filtered signal at each section crossing (shifted by the
  low-pass's group delay, so the value is that of the signal at the phase, not of the filter
  lag): the stroboscopic Poincare section of a periodically forced system, one value per cycle.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from batwing_analysis.peaks import Peaks

TWO_PI = 2.0 * math.pi
UPSTROKE = 'upstroke'
DOWNSTROKE = 'downstroke'
STROKES = (UPSTROKE, DOWNSTROKE)
SECTION = 'section'
UNPHASED = ''          # flap phase unknown: peaks picked by the dominance rule
KINDS = (UPSTROKE, DOWNSTROKE, SECTION, UNPHASED)
UNKNOWN = -1           # stroke index where the phase is not known


def stroke_index(phase_rad: ArrayLike) -> NDArray[np.int64]:
    """0 (upstroke) where the phase is in [0, pi) mod 2 pi, 1 (downstroke) in [pi, 2 pi),
    UNKNOWN where it is not finite."""
    ph = np.asarray(phase_rad, dtype=np.float64)
    out = np.full(ph.shape, UNKNOWN, dtype=np.int64)
    ok = np.isfinite(ph)
    out[ok] = (np.mod(ph[ok], TWO_PI) >= math.pi).astype(np.int64)
    return out


class PhaseTrack:
    """The strokes and section crossings of one source, as its samples arrive.

    Memory is bounded: runs and crossings older than ``keep_s`` behind the newest sample are
    dropped (run ids keep counting).
    """

    def __init__(self, section_phase_rad: float = 0.0, keep_s: float = 60.0) -> None:
        if not math.isfinite(section_phase_rad):
            raise ValueError(f'section_phase_rad {section_phase_rad!r} must be finite')
        self.section_phase_rad = float(section_phase_rad) % TWO_PI
        self.keep_s = float(keep_s)
        self._start = np.empty(0)                 # run start times [s]
        self._stroke = np.empty(0, dtype=np.int64)
        self._first_id = 0                        # run id of _start[0]
        self._cross = np.empty(0)                 # section crossing times [s]
        self.crossings_dropped = 0                # crossings trimmed away (count offset)
        self.last_t = -math.inf
        self._last_phase = math.nan
        self.samples = 0
        self.phased_samples = 0

    @property
    def known(self) -> bool:
        """Has any sample carried a finite phase?"""
        return self.phased_samples > 0

    def add(self, t: ArrayLike, phase_rad: ArrayLike) -> None:
        """Append samples (times [s], increasing; phase [rad], NaN where unknown)."""
        ts = np.asarray(t, dtype=np.float64)
        ph = np.asarray(phase_rad, dtype=np.float64)
        if ts.shape != ph.shape or ts.ndim != 1:
            raise ValueError(f'times {ts.shape} and phases {ph.shape} must be equal 1-D shapes')
        ok = np.isfinite(ts)
        ts, ph = ts[ok], ph[ok]
        if ts.size == 0:
            return
        self.samples += ts.size
        st = stroke_index(ph)
        self.phased_samples += int(np.count_nonzero(st != UNKNOWN))
        prev = int(self._stroke[-1]) if self._stroke.size else None
        change = np.empty(st.size, dtype=bool)
        change[0] = prev is None or st[0] != prev
        change[1:] = st[1:] != st[:-1]
        # a finite phase after an unknown one always starts a new run (change above), and two
        # runs of one stroke never touch, so a run is one stroke of one cycle
        self._start = np.concatenate((self._start, ts[change]))
        self._stroke = np.concatenate((self._stroke, st[change]))
        self._add_crossings(ts, ph)
        self.last_t = float(ts[-1])
        self._trim()

    def _add_crossings(self, ts: NDArray[np.float64], ph: NDArray[np.float64]) -> None:
        p = np.concatenate(([self._last_phase], ph))
        tt = np.concatenate(([self.last_t], ts))
        self._last_phase = float(ph[-1])
        p0, p1 = p[:-1], p[1:]
        ok = np.isfinite(p0) & np.isfinite(p1) & np.isfinite(tt[:-1])
        step = np.mod(p1 - p0, TWO_PI)        # forward phase advance per sample
        to = np.mod(self.section_phase_rad - p0, TWO_PI)
        # crossed when the section lies in (p0, p0 + step], for a forward step under pi
        hit = ok & (step > 0.0) & (step < math.pi) & (to > 0.0) & (to <= step)
        if hit.any():
            frac = to[hit] / step[hit]
            tc = tt[:-1][hit] + frac * (tt[1:][hit] - tt[:-1][hit])
            self._cross = np.concatenate((self._cross, tc))

    def _trim(self) -> None:
        horizon = self.last_t - self.keep_s
        if self._start.size > 1 and self._start[1] < horizon:
            i = int(np.searchsorted(self._start, horizon, side='right')) - 1
            self._start, self._stroke = self._start[i:], self._stroke[i:]
            self._first_id += i
        if self._cross.size and self._cross[0] < horizon:
            i = int(np.searchsorted(self._cross, horizon))
            self._cross = self._cross[i:]
            self.crossings_dropped += i

    def lookup(self, times_s: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(stroke index, run id) at each time; UNKNOWN stroke (and run id -1) where the
        phase is unknown there, or the time lies outside the samples seen (or kept)."""
        t = np.asarray(times_s, dtype=np.float64)
        stroke = np.full(t.shape, UNKNOWN, dtype=np.int64)
        run = np.full(t.shape, -1, dtype=np.int64)
        if self._start.size == 0:
            return stroke, run
        i = np.searchsorted(self._start, t, side='right') - 1
        inside = (i >= 0) & (t <= self.last_t)
        stroke[inside] = self._stroke[i[inside]]
        run[inside] = i[inside] + self._first_id
        run[stroke == UNKNOWN] = -1
        return stroke, run

    def run_end_s(self, run_id: int) -> float:
        """Start of the run after ``run_id`` (inf while ``run_id`` is the current run)."""
        k = run_id - self._first_id + 1
        if k < 0:
            return -math.inf
        return float(self._start[k]) if k < self._start.size else math.inf

    def crossings(self, since: int) -> tuple[NDArray[np.float64], int]:
        """Section crossing times with global number >= ``since``; and the next number."""
        k = max(0, since - self.crossings_dropped)
        return self._cross[k:], self.crossings_dropped + self._cross.size


class StrokePicker:
    """One peak per stroke run: the largest detector peak inside it (ties: the earliest)."""

    def __init__(self) -> None:
        self._cand: dict[int, tuple[int, float, float]] = {}   # run -> (stroke, t, value)

    def add(self, peaks: Peaks, stroke: NDArray[np.int64], run: NDArray[np.int64]) -> None:
        """Candidates: peaks (in order) with their stroke and run from :meth:`PhaseTrack.lookup`
        (only those with a known stroke)."""
        for t, v, s, r in zip(peaks.time_s, peaks.value, stroke, run):
            if s == UNKNOWN:
                continue
            old = self._cand.get(int(r))
            if old is None or v > old[2]:
                self._cand[int(r)] = (int(s), float(t), float(v))

    def ready(self, track: PhaseTrack, decided_until_s: float
              ) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """The runs whose every candidate is known (run ended, peaks decided up to its end),
        as {stroke name: (times, values)}, oldest first; they are removed."""
        out: dict[str, tuple[list[float], list[float]]] = {}
        for r in sorted(self._cand):
            if not track.run_end_s(r) <= decided_until_s:
                break
            s, t, v = self._cand.pop(r)
            lst = out.setdefault(STROKES[s], ([], []))
            lst[0].append(t)
            lst[1].append(v)
        return {k: (np.asarray(a), np.asarray(b)) for k, (a, b) in out.items()}

    def flush(self) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """End of the record: the remaining runs, their peaks as they stand."""
        out: dict[str, tuple[list[float], list[float]]] = {}
        for r in sorted(self._cand):
            s, t, v = self._cand.pop(r)
            lst = out.setdefault(STROKES[s], ([], []))
            lst[0].append(t)
            lst[1].append(v)
        return {k: (np.asarray(a), np.asarray(b)) for k, (a, b) in out.items()}


class SectionSampler:
    """The filtered signal at each section crossing of a :class:`PhaseTrack`.

    The value is interpolated linearly between the two filtered samples around the crossing
    time plus ``delay_s`` (the low-pass's group delay). A tail of ``keep_samples`` filtered
    samples is kept, so the track may run ahead of or behind the signal by that much.
    """

    def __init__(self, delay_s: float, keep_samples: int = 4096) -> None:
        self.delay_s = float(delay_s)
        self.keep = int(keep_samples)
        self._t = np.empty(0)
        self._y = np.empty(0)
        self._next = 0          # global number of the next crossing to sample
        self.missed = 0         # crossings whose samples were no longer kept (or NaN)

    def process(self, track: PhaseTrack, t: NDArray[np.float64], y: NDArray[np.float64],
                final: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Add filtered samples (finite ones only); return (crossing times, values) decided."""
        ok = np.isfinite(y) & np.isfinite(t)
        if ok.any():
            self._t = np.concatenate((self._t, t[ok]))
            self._y = np.concatenate((self._y, y[ok]))
        try:
            return self._decide(track, final)
        finally:
            self._t, self._y = self._t[-self.keep:], self._y[-self.keep:]

    def _decide(self, track: PhaseTrack, final: bool
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self._next < track.crossings_dropped:
            self.missed += track.crossings_dropped - self._next
            self._next = track.crossings_dropped
        tc, _ = track.crossings(self._next)
        if tc.size == 0 or self._t.size < 2:
            return np.empty(0), np.empty(0)
        target = tc + self.delay_s
        done = np.ones(tc.size, dtype=bool) if final else target <= self._t[-1]
        n = done.size if done.all() else int(np.argmin(done))  # crossings are in order
        target, times = target[:n], tc[:n]
        inside = (target >= self._t[0]) & (target <= self._t[-1])
        self.missed += int(np.count_nonzero(~inside))
        self._next += n
        return times[inside], np.interp(target[inside], self._t, self._y)
