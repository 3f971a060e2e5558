"""One scalar signal through the analysis: NaN skipping, low-pass, peaks, return-map figures.

The node feeds it message batches; the offline analysis feeds it a whole recorded series in
one chunk. Both run exactly this code, so they find the same peaks.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from batwing_analysis.errors import AnalysisError
from batwing_analysis.filters import StreamingLowPass, design_lowpass
from batwing_analysis.peaks import Peaks, PeakSettings, StreamingPeakDetector
from batwing_analysis.return_map import PeakHistory, ReturnMapFigures, return_map_figures


@dataclass(frozen=True)
class AnalysisConfig:
    """Settings shared by the node and the offline analysis (config/analysis.yaml)."""

    sample_rate_hz: float = 500.0      # nominal rate of the current streams [Hz]
    cutoff_hz: float = 20.0            # -3 dB cutoff of the analysis low-pass [Hz]
    filter_order: int = 4              # Butterworth order
    current_prominence_a: float = 0.02  # minimum peak prominence for currents [A]
    angle_prominence_rad: float = 0.05  # minimum peak prominence for joint angles [rad]
    peak_window_s: float = 1.0         # window over which prominence is measured [s]
    relative_prominence: float = 0.6   # keep peaks >= this x the largest prominence nearby
    recent_peaks: int = 50             # peaks the steady-state figures use
    settle_spread_rel: float = 0.02    # settled: spread under this fraction of mean |peak|
    settle_window: int = 5             # peaks per spread window for settling

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> AnalysisConfig:
        """Take the known keys of a parameter mapping (others are ignored), typed as defaults."""
        out = cls()
        kw: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in values:
                default = getattr(out, f.name)
                value = values[f.name]
                if isinstance(default, float) and isinstance(value, int):
                    value = float(value)
                if type(value) is not type(default):
                    raise AnalysisError(
                        f"analysis setting '{f.name}': {value!r} is not a "
                        f'{type(default).__name__}')
                kw[f.name] = value
        return replace(out, **kw)

    @classmethod
    def from_params_file(cls, path: str | Path,
                         node_name: str = 'analysis_node') -> AnalysisConfig:
        """Read a ROS params file (``node: ros__parameters: {...}``)."""
        import yaml
        data = yaml.safe_load(Path(path).read_text()) or {}
        section = data.get(node_name) or data.get('/**') or {}
        return cls.from_mapping(section.get('ros__parameters', {}))

    def prominence_for(self, unit: str) -> float:
        return self.angle_prominence_rad if unit == 'rad' else self.current_prominence_a


class SignalAnalysis:
    """Streaming analysis of one named scalar signal (e.g. "rig/upstroke", unit "A")."""

    def __init__(self, name: str, unit: str, config: AnalysisConfig,
                 sample_rate_hz: float | None = None) -> None:
        self.name = name
        self.unit = unit
        self.config = config
        fs = sample_rate_hz or config.sample_rate_hz
        self.design = design_lowpass(config.cutoff_hz, fs, config.filter_order)
        self.lowpass = StreamingLowPass(self.design)
        self.settings = PeakSettings.from_seconds(
            config.prominence_for(unit), config.peak_window_s, fs,
            relative_prominence=config.relative_prominence)
        self.detector = StreamingPeakDetector(self.settings, delay_s=self.design.group_delay_s)
        self.history = PeakHistory()
        self.nan_skipped = 0
        self.samples = 0

    def process(self, t: ArrayLike, x: ArrayLike) -> tuple[NDArray[np.float64], Peaks]:
        """Filter a chunk; return the filtered chunk (NaN where the sample was skipped) and
        the peaks it decided. Non-finite samples are counted and skipped: the filter state and
        the peak detector never see them."""
        ts = np.asarray(t, dtype=np.float64)
        xs = np.asarray(x, dtype=np.float64)
        ok = np.isfinite(xs) & np.isfinite(ts)
        n_ok = int(np.count_nonzero(ok))
        self.samples += xs.size
        if n_ok == xs.size:
            y = self.lowpass.process(xs)
            peaks = self.detector.process(ts, y)
        else:
            self.nan_skipped += xs.size - n_ok
            y = np.full(xs.shape, math.nan)
            y[ok] = self.lowpass.process(xs[ok])
            peaks = self.detector.process(ts[ok], y[ok])
        if peaks.index.size:
            self.history.extend(peaks.time_s, peaks.value)
        return y, peaks

    def flush(self) -> Peaks:
        """End of the record: decide the last peaks (offline only)."""
        peaks = self.detector.flush()
        if peaks.index.size:
            self.history.extend(peaks.time_s, peaks.value)
        return peaks

    def figures(self, upto: int | None = None) -> ReturnMapFigures | None:
        """Return-map figures of the peaks so far (the first ``upto`` of those kept); None
        before the first peak."""
        v = self.history.values[:upto]
        if v.size == 0:
            return None
        threshold = self.config.settle_spread_rel * float(np.mean(np.abs(v)))
        t = self.history.times_s[:upto]
        return return_map_figures(t, v, recent=self.config.recent_peaks,
                                  settle_threshold=threshold,
                                  settle_window=self.config.settle_window)
