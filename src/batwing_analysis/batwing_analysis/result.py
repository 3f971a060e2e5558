"""The offline analysis' result as types: what :func:`batwing_analysis.offline.analyze` returns
and what ``analysis.json`` is written from.

:class:`AnalysisResult` is the analysis of one bag: per signal ("rig/upstroke", "twin/q2", ...)
its series as analysed (:class:`Series`: raw, zero-phase and causal low-pass) and its peak maps
(:class:`PeakMap`: the points of one stroke, or the section, with their return-map figures),
per motor rig against twin (:class:`MotorComparison`), and the flap commands and tip path the
figures draw. :class:`AnalysisSummary` is ``analysis.json``: the result and what was read
around it (topics, sources, frequency steps, the live peaks against the offline ones).

``as_dict()`` gives each one's JSON (NaN as it is; :func:`json_safe` makes it JSON), and
``from_dict()`` reads that JSON back (null figures as NaN); the series and the figures' inputs
are not in the JSON (a result read back has ``series`` None). No matplotlib, no ROS.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
import math
from typing import Any, Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

from batwing_analysis.frequency import StepFrequency
from batwing_analysis.orbit_check import OrbitCheck
from batwing_analysis.pipeline import MOTORS, AnalysisConfig
from batwing_analysis.return_map import CycleFigures, ReturnMapFigures
from batwing_analysis.strokes import SECTION

#: the sources the rig/twin comparisons and the settling verdicts look at
SOURCES = ('rig', 'twin')


def json_safe(obj: Any) -> Any:
    """JSON-safe: NaN/inf become null, numpy scalars Python ones, tuples lists."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _f(x: Any) -> float:
    """A float figure from JSON: null is NaN."""
    return math.nan if x is None else float(x)


def nanmean(x: Iterable[float] | NDArray[np.float64]) -> float:
    """Mean of the finite values, NaN (no warning) where there are none."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def return_map_figures_from_dict(d: Mapping[str, Any]) -> ReturnMapFigures:
    """:class:`ReturnMapFigures` from its ``as_dict()`` or that JSON; KeyError if one is
    missing."""
    ints, flags = {'peak_count', 'period'}, {'settled'}
    kw: dict[str, Any] = {}
    for f in fields(ReturnMapFigures):
        v = d[f.name]
        if f.name in ints:
            kw[f.name] = int(v)
        elif f.name in flags:
            kw[f.name] = bool(v)
        elif f.name.startswith('branch_'):
            kw[f.name] = tuple(_f(x) for x in v)
        else:
            kw[f.name] = _f(v)
    return ReturnMapFigures(**kw)


def cycle_figures_from_dict(d: Mapping[str, Any]) -> CycleFigures:
    """:class:`CycleFigures` from ``dataclasses.asdict`` or that JSON."""
    kw: dict[str, Any] = {}
    for f in fields(CycleFigures):
        v = d[f.name]
        kw[f.name] = (str(v) if f.name == 'waveform_basis' else
                      int(v) if f.name == 'waveform_points' else _f(v))
    return CycleFigures(**kw)


@dataclass(frozen=True, eq=False)
class Series:
    """One signal's samples as analysed, on its own stamps [s]: as recorded, the zero-phase
    low-pass (the figures' "filtered") and the causal one the peaks come from (NaN where a
    sample was skipped)."""

    t: NDArray[np.float64]
    raw: NDArray[np.float64]
    filtered: NDArray[np.float64]
    causal: NDArray[np.float64]

    def as_dict(self) -> dict[str, NDArray[np.float64]]:
        return {'t': self.t, 'raw': self.raw, 'filtered': self.filtered, 'causal': self.causal}


@dataclass(frozen=True, eq=False)
class PeakMap:
    """The points of one map of a signal (a stroke's peaks, the peaks of unknown phase, or the
    section) and their return-map figures (None without points)."""

    time_s: NDArray[np.float64]
    value: NDArray[np.float64]
    figures: ReturnMapFigures | None
    peaks_before_end: int = 0        # decided while the record ran
    peaks_decided_at_end: int = 0    # decided by the end-of-record flush

    @classmethod
    def empty(cls) -> PeakMap:
        return cls(np.empty(0), np.empty(0), None)

    @property
    def count(self) -> int:
        return int(self.value.size)

    def as_dict(self) -> dict[str, Any]:
        return {'peaks': {'time_s': self.time_s.tolist(), 'value': self.value.tolist()},
                'figures': self.figures.as_dict() if self.figures is not None else None,
                'peaks_before_end': self.peaks_before_end,
                'peaks_decided_at_end': self.peaks_decided_at_end}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PeakMap:
        fig = d.get('figures')
        return cls(np.asarray([_f(x) for x in d['peaks']['time_s']], dtype=float),
                   np.asarray([_f(x) for x in d['peaks']['value']], dtype=float),
                   return_map_figures_from_dict(fig) if fig is not None else None,
                   int(d['peaks_before_end']), int(d['peaks_decided_at_end']))


@dataclass(frozen=True, eq=False)
class SignalResult:
    """One signal through the analysis: counts, its maps by kind (strokes.KINDS, those with
    points), the primary one (the map that stands for the signal), and its series."""

    name: str                        # "source/what": "rig/upstroke", "twin/q2"
    unit: str
    samples: int
    nan_skipped: int
    sample_rate_hz_measured: float
    flap_phase_known: bool
    primary: str
    section_phase_rad: float
    maps: dict[str, PeakMap]
    series: Series | None = None     # not in the JSON

    @property
    def source(self) -> str:
        return self.name.split('/', 1)[0]

    @property
    def what(self) -> str:
        """The motor or joint: "upstroke", "q2"."""
        return self.name.split('/', 1)[-1]

    @property
    def primary_map(self) -> PeakMap:
        """The primary map (an empty one where it has no points)."""
        return self.maps.get(self.primary) or PeakMap.empty()

    @property
    def peak_picking(self) -> str:
        return ('one peak per stroke per cycle, by flap phase' if self.flap_phase_known else
                'flap phase unknown: dominance rule (relative_prominence)')

    def stroke_values(self) -> dict[str, NDArray[np.float64]]:
        """The peak values of each map but the section (the return-map figure's input)."""
        return {k: m.value for k, m in self.maps.items() if k != SECTION}

    def as_dict(self) -> dict[str, Any]:
        main = self.primary_map.as_dict()
        return {
            'unit': self.unit, 'samples': self.samples, 'nan_skipped': self.nan_skipped,
            'sample_rate_hz_measured': self.sample_rate_hz_measured,
            'flap_phase_known': self.flap_phase_known,
            'peak_picking': self.peak_picking,
            'primary': self.primary,
            'peaks_before_end': main['peaks_before_end'],
            'peaks': main['peaks'], 'figures': main['figures'],
            'peaks_decided_at_end': main['peaks_decided_at_end'],
            'section_phase_rad': self.section_phase_rad,
            'maps': {k: m.as_dict() for k, m in self.maps.items()},
        }

    @classmethod
    def from_dict(cls, name: str, d: Mapping[str, Any]) -> SignalResult:
        return cls(name, str(d['unit']), int(d['samples']), int(d['nan_skipped']),
                   _f(d['sample_rate_hz_measured']), bool(d['flap_phase_known']),
                   str(d['primary']), _f(d['section_phase_rad']),
                   {k: PeakMap.from_dict(m) for k, m in d['maps'].items()})


@dataclass(frozen=True, eq=False)
class MotorComparison:
    """Rig against twin for one motor: the figures of each twin cycle compared."""

    cycles: tuple[CycleFigures, ...] = ()

    def in_window(self, t_from: float, t_to: float) -> list[CycleFigures]:
        """The cycles that start in [t_from, t_to)."""
        return [c for c in self.cycles if t_from <= c.cycle_start_s < t_to]

    def as_dict(self) -> dict[str, Any]:
        cycles = self.cycles
        if not cycles:
            return {'cycles': 0}
        lag = np.array([c.phase_lag_s for c in cycles])
        bases: dict[str, int] = {}
        for c in cycles:
            bases[c.waveform_basis or 'none'] = bases.get(c.waveform_basis or 'none', 0) + 1
        return {'cycles': len(cycles), 'phase_lag_s_mean': float(lag.mean()),
                'phase_lag_s_std': float(lag.std()),
                'phase_lag_rad_mean': float(np.mean([c.phase_lag_rad for c in cycles])),
                'amplitude_ratio_mean': nanmean([c.amplitude_ratio for c in cycles]),
                'rms_difference_a_mean': nanmean([c.rms_difference_a for c in cycles]),
                'correlation_mean': nanmean([c.correlation for c in cycles]),
                'waveform_basis_cycles': bases,
                'per_cycle': [asdict(c) for c in cycles]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MotorComparison:
        return cls(tuple(cycle_figures_from_dict(c) for c in d.get('per_cycle') or ()))


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """The analysis of one bag (:func:`batwing_analysis.offline.analyze`)."""

    config: AnalysisConfig
    signals: dict[str, SignalResult]
    comparisons: dict[str, MotorComparison] = field(default_factory=dict)   # by motor
    title: str = ''                  # the bag's name, for the figures
    #: the bag's flap commands (t [s], on, frequency [Hz]) and the twin's tip path (n, 4: t, x,
    #: y, z), for the figures (not in the JSON)
    flap_commands: list[tuple[float, bool, float]] = field(default_factory=list)
    tip: NDArray[np.float64] | None = None

    def series(self) -> dict[str, Series]:
        """The series of the signals that have them, by signal."""
        return {n: s.series for n, s in self.signals.items() if s.series is not None}

    def currents(self) -> dict[str, Series]:
        """The series of the motor currents (unit A), by signal."""
        return {n: s.series for n, s in self.signals.items()
                if s.unit == 'A' and s.series is not None}

    def t0(self) -> float:
        """The first stamp of any series [s] (the figures' time origin)."""
        starts = [float(s.t[0]) for s in self.series().values() if s.t.size]
        return min(starts) if starts else 0.0

    def signals_doc(self) -> dict[str, Any]:
        """analysis.json's "signals"."""
        return {n: s.as_dict() for n, s in self.signals.items()}

    def comparison_doc(self) -> dict[str, Any]:
        """analysis.json's "comparison"."""
        return {m: c.as_dict() for m, c in self.comparisons.items()}


@dataclass(frozen=True)
class TopicInfo:
    type: str
    messages: int
    rate_hz: float | None            # over the topic's own span (None: under two messages)

    def as_dict(self) -> dict[str, Any]:
        return {'type': self.type, 'messages': self.messages, 'rate_hz': self.rate_hz}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TopicInfo:
        rate = d.get('rate_hz')
        return cls(str(d['type']), int(d['messages']), None if rate is None else float(rate))


@dataclass(frozen=True)
class SourceSummary:
    """One source's current stream as read from the bag."""

    topic: str
    samples: int
    sequence_gaps: int
    sample_rate_hz_measured: float
    duration_s: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SourceSummary:
        return cls(str(d['topic']), int(d['samples']), int(d['sequence_gaps']),
                   _f(d['sample_rate_hz_measured']), _f(d['duration_s']))


@dataclass(frozen=True)
class StepMotorComparison:
    """Rig against twin over one frequency step's settled part, one motor: the means of the
    cycles that start in it (NaN without any)."""

    cycles: int
    phase_lag_s: float
    amplitude_ratio: float
    rms_difference_a: float
    correlation: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def of(cls, cycles: list[CycleFigures]) -> StepMotorComparison:
        return cls(len(cycles), *(nanmean([getattr(c, k) for c in cycles]) for k in
                                  ('phase_lag_s', 'amplitude_ratio', 'rms_difference_a',
                                   'correlation')))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StepMotorComparison:
        return cls(int(d['cycles']), _f(d['phase_lag_s']), _f(d['amplitude_ratio']),
                   _f(d['rms_difference_a']), _f(d['correlation']))


@dataclass(frozen=True)
class StepComparison:
    """One frequency step's settled part: rig against twin per motor, and whether each source
    settled there (both motors)."""

    commanded_hz: float
    settled_from_s: float
    settled_to_s: float
    motors: dict[str, StepMotorComparison]
    settled: dict[str, bool]

    def as_dict(self) -> dict[str, Any]:
        return {'commanded_hz': self.commanded_hz, 'settled_from_s': self.settled_from_s,
                'settled_to_s': self.settled_to_s,
                'motors': {m: c.as_dict() for m, c in self.motors.items()},
                'settled': dict(self.settled)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StepComparison:
        return cls(_f(d['commanded_hz']), _f(d['settled_from_s']), _f(d['settled_to_s']),
                   {m: StepMotorComparison.from_dict(c) for m, c in d['motors'].items()},
                   {s: bool(v) for s, v in d['settled'].items()})


@dataclass(frozen=True)
class PublishedMatch:
    """The peaks analysis_node published live for one map against the offline ones."""

    published: int
    offline: int | None              # None: the offline analysis has no such map
    matched: int | None = None       # live peaks at an offline peak's time (None: no map)

    def as_dict(self) -> dict[str, Any]:
        if self.offline is None:
            return {'published': self.published, 'offline': None}
        return {'published': self.published, 'offline': self.offline, 'matched': self.matched}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PublishedMatch:
        off = d.get('offline')
        return cls(int(d['published']), None if off is None else int(off),
                   None if off is None else int(d['matched']))


@dataclass(frozen=True, eq=False)
class AnalysisSummary:
    """``analysis.json``: what was read, the analysis, and what was written."""

    bag: str
    storage: str
    recording: dict[str, Any]        # html_report.recording_info: the bag's custom data
    topics: dict[str, TopicInfo]
    missing_topics: list[str]
    stream_notes: list[str]          # bagio: duplicates dropped, sorted, out of range
    twin_source: str                 # "recorded", "replayed" or "none"
    twin_replay: dict[str, Any] | None
    sources: dict[str, SourceSummary]
    result: AnalysisResult
    frequency_steps: list[StepFrequency]
    step_comparison: list[StepComparison]
    published_peaks: dict[str, PublishedMatch]
    figures: list[str] = field(default_factory=list)    # the PNGs written, by file name
    #: per frequency step with two orbits or more judged: which orbit rig and twin sit on
    #: (batwing_analysis.orbit_check; issue #22 §2)
    orbit_check: list[OrbitCheck] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            'bag': self.bag, 'storage': self.storage,
            'recording': self.recording,
            'topics': {t: i.as_dict() for t, i in self.topics.items()},
            'missing_topics': list(self.missing_topics),
            'stream_notes': list(self.stream_notes),
            'twin_source': self.twin_source,
            'twin_replay': self.twin_replay,
            'sources': {s: x.as_dict() for s, x in self.sources.items()},
            'config': asdict(self.result.config),
            'signals': self.result.signals_doc(),
            'comparison': self.result.comparison_doc(),
            'frequency_steps': [s.as_dict() for s in self.frequency_steps],
            'step_comparison': [s.as_dict() for s in self.step_comparison],
            'published_peaks': {k: p.as_dict() for k, p in self.published_peaks.items()},
            'figures': list(self.figures),
            'orbit_check': [c.as_dict() for c in self.orbit_check],
            'orbits_differ': any(c.differ for c in self.orbit_check),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AnalysisSummary:
        """From :meth:`as_dict` or analysis.json (the result without series)."""
        result = AnalysisResult(
            AnalysisConfig(**d['config']),
            {n: SignalResult.from_dict(n, s) for n, s in d['signals'].items()},
            {m: MotorComparison.from_dict(c) for m, c in d['comparison'].items()})
        return cls(str(d['bag']), str(d['storage']), dict(d['recording']),
                   {t: TopicInfo.from_dict(i) for t, i in d['topics'].items()},
                   list(d['missing_topics']), list(d['stream_notes']), str(d['twin_source']),
                   d['twin_replay'],
                   {s: SourceSummary.from_dict(x) for s, x in d['sources'].items()},
                   result, [StepFrequency.from_dict(s) for s in d['frequency_steps']],
                   [StepComparison.from_dict(s) for s in d['step_comparison']],
                   {k: PublishedMatch.from_dict(p) for k, p in d['published_peaks'].items()},
                   list(d['figures']),
                   [OrbitCheck.from_dict(c) for c in d.get('orbit_check') or []])


__all__ = ['SOURCES', 'MOTORS', 'AnalysisResult', 'AnalysisSummary', 'MotorComparison',
           'PeakMap', 'PublishedMatch', 'Series', 'SignalResult', 'SourceSummary',
           'StepComparison', 'StepMotorComparison', 'TopicInfo', 'json_safe', 'nanmean']
