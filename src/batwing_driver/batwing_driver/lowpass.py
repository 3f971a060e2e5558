"""Per-sample streaming of batwing_analysis's Butterworth SOS low-pass, several channels at once.

:class:`SampleLowPass` runs the design from :func:`batwing_analysis.filters.design_lowpass`
with the same recursion as ``scipy.signal.sosfilt`` (transposed direct form II per section)
and the same start (``sosfilt_zi * x0``, steady state on the first sample), so its output
equals :class:`batwing_analysis.filters.StreamingLowPass` on the same samples (the test pins
it to 1e-12). It exists because the driver filters one sample at a time at 500-2000 Hz, where
a NumPy call per sample and channel costs ~25 us and this loop ~3 us. The state is explicit
(``state``: per channel, per section, the two delay values).
"""

from __future__ import annotations

from typing import Sequence

from scipy import signal as sps

from batwing_analysis.filters import LowPassDesign


class SampleLowPass:
    """Causal SOS low-pass over ``channels`` parallel signals, one sample at a time."""

    def __init__(self, design: LowPassDesign, channels: int) -> None:
        if channels < 1:
            raise ValueError(f'channels must be >= 1, got {channels!r}')
        self.design = design
        self.channels = channels
        self._sections = [tuple(float(v) for v in row) for row in design.sos]
        for row in self._sections:
            if row[3] != 1.0:
                raise ValueError(f'SOS section {row} is not normalised (a0 = {row[3]})')
        self._zi_unit = [tuple(float(v) for v in row) for row in sps.sosfilt_zi(design.sos)]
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
