"""Butterworth low-pass in second-order sections: streaming (causal) and zero-phase.

The streaming filter carries its state explicitly between chunks and starts from the steady
state of the first sample, so feeding a signal in chunks of any size gives the same output as
``scipy.signal.sosfilt(sos, x, zi=sosfilt_zi(sos) * x[0])`` over the whole signal. The node and
the offline analysis both call :class:`StreamingLowPass`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal as sps

from batwing_analysis.errors import EmptySignalError, FilterDesignError, NonFiniteSampleError

try:  # scipy's compiled kernel behind sosfilt: same arithmetic, without ~35 us of checks
    from scipy.signal._sosfilt import _sosfilt as _sosfilt_kernel
except ImportError:  # pragma: no cover - other scipy layouts: the public function
    _sosfilt_kernel = None

MAX_ORDER = 12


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
    sos = sps.butter(int(order), cutoff_hz, btype='low', output='sos', fs=sample_rate_hz)
    return LowPassDesign(float(cutoff_hz), float(sample_rate_hz), int(order),
                         np.ascontiguousarray(sos, dtype=np.float64))


def group_delay_s(sos: NDArray[np.float64], sample_rate_hz: float, freq_hz: float) -> float:
    """Group delay of a cascade of sections at ``freq_hz`` [s] (sum over the sections)."""
    total = 0.0
    w = 2.0 * np.pi * max(freq_hz, 1e-9 * sample_rate_hz) / sample_rate_hz
    for section in np.atleast_2d(sos):
        b, a = section[:3], section[3:]
        _, gd = sps.group_delay((b, a), w=[w])
        total += float(gd[0])
    return total / sample_rate_hz


class StreamingLowPass:
    """Causal SOS low-pass with explicit state, started at steady state on the first sample.

    ``state`` is ``None`` before the first sample, then the ``(n_sections, 2)`` array ``zi``
    that scipy's ``sosfilt`` takes and returns. Non-finite samples raise
    NonFiniteSampleError before the state is touched; callers that want to skip them use
    :func:`finite_only` first.
    """

    def __init__(self, design: LowPassDesign, fast: bool = True) -> None:
        self.design = design
        self.fast = fast  # False: always the public scipy.signal.sosfilt
        self._zi_unit = sps.sosfilt_zi(design.sos)
        self.state: NDArray[np.float64] | None = None
        self.samples_in = 0

    def reset(self) -> None:
        """Forget the state: the next sample starts the filter at steady state again."""
        self.state = None

    def retune(self, design: LowPassDesign) -> None:
        """Continue with another design (a new cutoff) without a step in the output: the state
        becomes the new design's steady state at the level the old state holds (its least-
        squares fit to the old unit steady state: exact once the filter has settled)."""
        zi_new = sps.sosfilt_zi(design.sos)
        if self.state is not None:
            unit = self._zi_unit.ravel()
            self.state = zi_new * float(self.state.ravel() @ unit / (unit @ unit))
        self.design, self._zi_unit = design, zi_new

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
        if _sosfilt_kernel is not None and self.fast:
            y2 = np.array(xs.reshape(1, -1), dtype=np.float64, order='C')
            zi = np.array(self.state.reshape(1, -1, 2), dtype=np.float64, order='C')
            _sosfilt_kernel(self.design.sos, y2, zi)
            y, self.state = y2[0], zi[0]
        else:
            y, self.state = sps.sosfilt(self.design.sos, xs, zi=self.state)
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
    return sps.sosfiltfilt(design.sos, xs)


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
