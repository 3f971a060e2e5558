"""Butterworth low-pass in second-order sections: design, streaming (causal), zero-phase.

The one home of the batwing low-pass (driver_node's published filtered current, the analysis
live and offline): ROS-free, numpy and scipy's public API only, nothing heavier, so that the
driver for a real board can import it.

The design (Butterworth by its poles, the bilinear transform, the sections and their steady
state) is written here in numpy, as ``scipy.signal.butter(..., output='sos')`` and
``sosfilt_zi`` compute it (equal to them at 1e-12, tested): importing ``scipy.signal`` costs a
node ~1 s of CPU at start, and driver_node needs nothing else of it. scipy is imported where
its filters run (long chunks, zero phase).

The streaming filters carry their state explicitly and start from the steady state of the
first sample, so feeding a signal in chunks of any size gives the same output as
``scipy.signal.sosfilt(sos, x, zi=sosfilt_zi(sos) * x[0])`` over the whole signal:

- :class:`StreamingLowPass`: one channel, a chunk (numpy array) at a time; analysis_node and
  the offline analysis call it.
- :class:`SampleLowPass`: several channels, one sample at a time in plain Python; driver_node
  filters each sample as it arrives (500-2000 Hz), where a NumPy/SciPy call per sample and
  channel would cost ~25 us and this loop ~1 us.

Both run the recursion of ``sosfilt`` (transposed direct form II per section); the tests pin
them to it at 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

MAX_ORDER = 12
#: chunks shorter than this are filtered by the per-sample loop, longer ones by sosfilt (whose
#: argument checks cost ~25 us a call: as much as the loop takes for ~40 samples)
SHORT_CHUNK = 40


class SignalError(ValueError):
    """Base class of the filter errors: a bad design or a bad signal, named in the message."""


class FilterDesignError(SignalError):
    """A low-pass that cannot be built (cutoff at or above Nyquist, bad order, bad rate)."""


class EmptySignalError(SignalError):
    """A signal with no samples (or too few for the requested operation)."""


class NonFiniteSampleError(SignalError):
    """A NaN or infinite sample handed to a filter that must not absorb it."""



@dataclass(frozen=True)
class LowPassDesign:
    """A Butterworth low-pass: order, -3 dB cutoff and the sample rate it was designed for."""

    cutoff_hz: float
    sample_rate_hz: float
    order: int
    sos: NDArray[np.float64]

    @property
    def group_delay_s(self) -> float:
        """Group delay at DC [s]: how late the filtered signal's slow features appear."""
        return group_delay_s(self.sos, self.sample_rate_hz, 0.0)


def design_lowpass(cutoff_hz: float, sample_rate_hz: float, order: int) -> LowPassDesign:
    """Design a Butterworth low-pass; raise FilterDesignError naming any bad value."""
    if not np.isfinite(sample_rate_hz) or sample_rate_hz <= 0.0:
        raise FilterDesignError(f'sample_rate_hz {sample_rate_hz!r} must be finite and > 0')
    nyquist = 0.5 * sample_rate_hz
    if not np.isfinite(cutoff_hz) or cutoff_hz <= 0.0 or cutoff_hz >= nyquist:
        raise FilterDesignError(
            f'cutoff_hz {cutoff_hz!r} must be in (0, {nyquist!r}) (the Nyquist frequency of '
            f'sample_rate_hz {sample_rate_hz!r})')
    if isinstance(order, bool) or int(order) != order or not 1 <= order <= MAX_ORDER:
        raise FilterDesignError(f'order {order!r} must be an integer in [1, {MAX_ORDER}]')
    sos = butter_sos(int(order), float(cutoff_hz), float(sample_rate_hz))
    return LowPassDesign(float(cutoff_hz), float(sample_rate_hz), int(order), sos)


def butter_sos(order: int, cutoff_hz: float, sample_rate_hz: float) -> NDArray[np.float64]:
    """The digital Butterworth low-pass in second-order sections, as scipy's ``butter(order,
    cutoff_hz, output='sos', fs=sample_rate_hz)``: the analog prototype's poles, prewarped and
    mapped by the bilinear transform, every zero at z = -1; conjugate pole pairs one section
    each (an odd order's real pole with a pole at 0), the poles nearest the unit circle last,
    two zeros a section (for an odd order one of them at 0, where scipy's pairing puts it), the
    gain in the first section."""
    fs2 = 4.0                                   # bilinear transform at scipy's fs = 2
    warped = fs2 * math.tan(math.pi * cutoff_hz / sample_rate_hz)
    m = np.arange(-order + 1, order, 2)
    p = -np.exp(1j * np.pi * m / (2 * order)) * warped
    gain = warped ** order * float(np.real(1.0 / np.prod(fs2 - p)))
    pz = (fs2 + p) / (fs2 - p)
    # one pole of each conjugate pair, and an odd order's real pole (with a pole at 0)
    poles = [complex(z) for z in pz if z.imag > 0] + [complex(z.real) for z in pz
                                                      if z.imag == 0]
    poles.sort(key=abs)                 # the poles nearest the unit circle last
    sos = np.array([(1.0, 2.0, 1.0, 1.0, -2.0 * z.real, abs(z) ** 2) if z.imag else
                    (1.0, 2.0, 1.0, 1.0, -z.real, 0.0) for z in poles])
    if order % 2:
        # scipy's 'nearest' pairing: from the pole nearest the unit circle down, each section
        # takes the zeros nearest its pole; the padding zero at 0 goes to the first pole
        # nearer to 0 than to -1, else to the last section paired
        take = next((i for i in range(len(poles) - 1, -1, -1)
                     if abs(poles[i]) < abs(poles[i] + 1.0)), 0)
        sos[take, :3] = (1.0, 1.0, 0.0)
    sos[0, :3] *= gain
    return np.ascontiguousarray(sos)


def sosfilt_zi(sos: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each section's state for a unit step's steady state, as scipy's ``sosfilt_zi``: the
    transposed direct form II state that a constant input 1 leaves (scaled by the DC gain of
    the sections before it)."""
    zi = np.empty((len(sos), 2))
    scale = 1.0
    for i, (b0, b1, b2, a0, a1, a2) in enumerate(np.asarray(sos, dtype=np.float64)):
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        # zi = A zi + B with A = companion(a).T: [[1 + a1, -1], [a2, 1]] zi = B
        r0, r1 = b1 - a1 * b0, b2 - a2 * b0
        det = (1.0 + a1) + a2
        zi[i, 0] = (r0 + r1) / det
        zi[i, 1] = ((1.0 + a1) * r1 - a2 * r0) / det
        zi[i] *= scale
        scale *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    return zi


def group_delay_s(sos: NDArray[np.float64], sample_rate_hz: float, freq_hz: float) -> float:
    """Group delay of a cascade of sections at ``freq_hz`` [s] (sum over the sections): per
    polynomial, Re(sum k c_k e^{-jwk} / sum c_k e^{-jwk}), numerator's minus denominator's."""
    w = 2.0 * np.pi * max(freq_hz, 1e-9 * sample_rate_hz) / sample_rate_hz
    e = np.exp(-1j * w * np.arange(3))
    k = np.arange(3)
    total = 0.0
    for section in np.atleast_2d(np.asarray(sos, dtype=np.float64)):
        b, a = section[:3], section[3:]
        total += float(np.real((k * b) @ e / (b @ e)) - np.real((k * a) @ e / (a @ e)))
    return total / sample_rate_hz


class StreamingLowPass:
    """Causal SOS low-pass with explicit state, started at steady state on the first sample.

    ``state`` is ``None`` before the first sample, then the ``(n_sections, 2)`` array ``zi``
    that scipy's ``sosfilt`` takes and returns. Non-finite samples raise
    NonFiniteSampleError before the state is touched; callers that want to skip them use
    :func:`finite_only` first.
    """

    def __init__(self, design: LowPassDesign) -> None:
        self.design = design
        self._sections = _sections(design)
        self._zi_unit = sosfilt_zi(design.sos)
        self.state: NDArray[np.float64] | None = None
        self.samples_in = 0

    def reset(self) -> None:
        """Forget the state: the next sample starts the filter at steady state again."""
        self.state = None

    def retune(self, design: LowPassDesign) -> None:
        """Continue with another design (a new cutoff) without a step in the output: the state
        becomes the new design's steady state at the level the old state holds (its least-
        squares fit to the old unit steady state: exact once the filter has settled)."""
        zi_new = sosfilt_zi(design.sos)
        if self.state is not None:
            unit = self._zi_unit.ravel()
            self.state = zi_new * float(self.state.ravel() @ unit / (unit @ unit))
        self.design, self._zi_unit = design, zi_new
        self._sections = _sections(design)      # the short-chunk path steps these

    def process(self, x: ArrayLike) -> NDArray[np.float64]:
        """Filter the next chunk (any length, possibly 0) and return the filtered chunk."""
        xs = np.asarray(x, dtype=np.float64)
        if xs.ndim != 1:
            raise ValueError(f'expected a 1-D chunk, got shape {xs.shape}')
        if xs.size == 0:
            return xs.copy()
        if not np.all(np.isfinite(xs)):
            bad = int(np.flatnonzero(~np.isfinite(xs))[0])
            raise NonFiniteSampleError(
                f'sample {self.samples_in + bad} is {float(xs[bad])!r}; the low-pass takes finite '
                f'samples only (skip them with finite_only())')
        if self.state is None:
            self.state = self._zi_unit * xs[0]
        if xs.size < SHORT_CHUNK:
            zs = self.state.tolist()
            y = np.array([_step(self._sections, zs, x) for x in xs.tolist()])
            self.state = np.array(zs)
        else:
            from scipy.signal import sosfilt
            y, self.state = sosfilt(self.design.sos, xs, zi=self.state)
        self.samples_in += xs.size
        return y


def lowpass(x: ArrayLike, design: LowPassDesign) -> NDArray[np.float64]:
    """Whole-series causal low-pass, identical to streaming it through StreamingLowPass."""
    xs = np.asarray(x, dtype=np.float64)
    if xs.size == 0:
        raise EmptySignalError('cannot low-pass an empty signal')
    return StreamingLowPass(design).process(xs)


def zero_phase_lowpass(x: ArrayLike, design: LowPassDesign) -> NDArray[np.float64]:
    """Zero-phase (forward-backward, ``sosfiltfilt``) low-pass for offline reports.

    The magnitude response is that of the design squared (cutoff at -6 dB) and there is no
    delay. Raises EmptySignalError for a signal too short for the edge padding.
    """
    xs = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(xs)):
        raise NonFiniteSampleError('zero_phase_lowpass takes finite samples only')
    padlen = 3 * (2 * len(design.sos) + 1 - min((design.sos[:, 2] == 0).sum(),
                                                (design.sos[:, 5] == 0).sum()))
    if xs.size <= padlen:
        raise EmptySignalError(
            f'signal of {xs.size} samples is too short for zero-phase filtering '
            f'(needs more than {padlen})')
    from scipy.signal import sosfiltfilt
    return sosfiltfilt(design.sos, xs)


def finite_only(*arrays: ArrayLike) -> tuple[list[NDArray[np.float64]], int]:
    """Drop the samples where any of the parallel arrays is non-finite; return (arrays, count)."""
    arrs = [np.asarray(a, dtype=np.float64) for a in arrays]
    ok = np.ones(arrs[0].shape, dtype=bool)
    for a in arrs:
        ok &= np.isfinite(a)
    dropped = int(ok.size - np.count_nonzero(ok))
    if dropped == 0:
        return arrs, 0
    return [a[ok] for a in arrs], dropped


def _sections(design: LowPassDesign) -> list[tuple[float, ...]]:
    """The SOS rows as plain floats, each checked to be normalised (a0 = 1)."""
    rows = [tuple(float(v) for v in row) for row in design.sos]
    for row in rows:
        if row[3] != 1.0:
            raise FilterDesignError(f'SOS section {row} is not normalised (a0 = {row[3]})')
    return rows


def _step(sections: list[tuple[float, ...]], zs: list[list[float]], x: float) -> float:
    """One sample through the cascade (transposed direct form II, as sosfilt); updates zs."""
    for (b0, b1, b2, _, a1, a2), z in zip(sections, zs):
        y = b0 * x + z[0]
        z[0] = b1 * x - a1 * y + z[1]
        z[1] = b2 * x - a2 * y
        x = y
    return x


class SampleLowPass:
    """Causal SOS low-pass over ``channels`` parallel signals, one sample at a time.

    The same design, recursion and steady-state start as :class:`StreamingLowPass` (equal to
    it at 1e-12, tested), in plain Python floats: no NumPy call per sample. ``state`` is
    ``None`` before the first sample, then per channel, per section, the two delay values.
    """

    def __init__(self, design: LowPassDesign, channels: int) -> None:
        if channels < 1:
            raise ValueError(f'channels must be >= 1, got {channels!r}')
        self.design = design
        self.channels = channels
        self._sections = _sections(design)
        self._zi_unit = [tuple(float(v) for v in row) for row in sosfilt_zi(design.sos)]
        self.state: list[list[list[float]]] | None = None

    def reset(self) -> None:
        """The next sample starts the filter at steady state again."""
        self.state = None

    def retune(self, design: LowPassDesign) -> None:
        """Continue with another design (a new cutoff) without a step in the output, as
        ``StreamingLowPass.retune``: each channel's state becomes the new design's steady state
        at the level its old state holds (least-squares fit to the old unit steady state)."""
        new = SampleLowPass(design, self.channels)
        if self.state is not None:
            unit = [v for row in self._zi_unit for v in row]
            norm = sum(v * v for v in unit)
            levels = [sum(z * u for z, u in zip((v for sec in ch for v in sec), unit)) / norm
                      for ch in self.state]
            new.state = [[[z0 * c, z1 * c] for z0, z1 in new._zi_unit] for c in levels]
        self.design, self._sections = new.design, new._sections
        self._zi_unit, self.state = new._zi_unit, new.state

    def step(self, xs: Sequence[float]) -> list[float]:
        """Filter one sample of every channel; return the filtered values."""
        if len(xs) != self.channels:
            raise ValueError(f'expected {self.channels} channels, got {len(xs)}')
        if self.state is None:
            self.state = [[[z0 * x, z1 * x] for z0, z1 in self._zi_unit] for x in xs]
        out = []
        for x, zs in zip(xs, self.state):
            for (b0, b1, b2, _, a1, a2), z in zip(self._sections, zs):
                y = b0 * x + z[0]
                z[0] = b1 * x - a1 * y + z[1]
                z[1] = b2 * x - a2 * y
                x = y
            out.append(x)
        return out


__all__ = ['EmptySignalError', 'FilterDesignError', 'LowPassDesign', 'MAX_ORDER',
           'NonFiniteSampleError', 'SampleLowPass', 'SignalError', 'StreamingLowPass',
           'butter_sos', 'design_lowpass', 'finite_only', 'group_delay_s', 'lowpass',
           'sosfilt_zi', 'zero_phase_lowpass']
