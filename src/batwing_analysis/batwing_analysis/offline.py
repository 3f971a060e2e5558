"""batwing-analyze BAG: the paper's figures and a JSON of the analysis figures, from a bag.

It reads the bag with rosbags (no ROS runtime), runs the recorded currents through the same
:class:`~batwing_analysis.pipeline.SignalAnalysis` as analysis_node (settings from the node's
params file, config/analysis.yaml), and writes PNGs and ``analysis.json`` into the output
directory (default: ``<bag>_analysis`` next to the bag). Bad input prints one line naming what
is wrong and exits non-zero.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
import math
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np
import yaml

from batwing_common.filters import zero_phase_lowpass
from batwing_common.params_file import installed_config, node_parameters
from batwing_analysis.bagio import CURRENT_TOPICS, BagData, read_bag
from batwing_analysis.errors import AnalysisError, EmptySignalError, SignalError
from batwing_analysis.frequency import StepFrequency, shortfall_line, step_frequencies, \
    steps_of
from batwing_analysis.pipeline import MOTORS, AnalysisConfig, NewPoints, SignalAnalysis, \
    SourceAnalysis
from batwing_analysis.result import SOURCES, AnalysisResult, AnalysisSummary, MotorComparison, \
    PeakMap, PublishedMatch, Series, SignalResult, SourceSummary, StepComparison, \
    StepMotorComparison, TopicInfo, json_safe
from batwing_analysis.return_map import CycleComparator
from batwing_analysis.strokes import KINDS, SECTION

EXIT_BAD_INPUT = 1


def default_params_file() -> Path | None:
    """The installed config/analysis.yaml (or the source tree's)."""
    return installed_config('batwing_analysis', 'analysis.yaml',
                            Path(__file__).resolve().parents[1])


def _peak_map(sig: SignalAnalysis, kind: str, before_end: int) -> PeakMap:
    h = sig.histories[kind]
    return PeakMap(np.array(h.times_s), np.array(h.values), sig.figures(kind=kind), before_end,
                   h.count - before_end)


def _signal_result(sig: SignalAnalysis, first: NewPoints, series: Series) -> SignalResult:
    """One signal: every map with points (those decided before the end of the record counted
    from ``first``, what processing the whole record returned)."""
    maps = {k: _peak_map(sig, k, int(first[k][0].size) if k in first else 0)
            for k in KINDS if sig.histories[k].count}
    return SignalResult(
        sig.name, sig.unit, sig.samples, sig.nan_skipped, _rate(series.t),
        sig.track is not None and sig.track.known, sig.primary_kind(),
        sig.config.section_phase_rad, maps, series)


def _check_finite(name: str, x: np.ndarray) -> None:
    if x.size == 0 or not np.isfinite(x).any():
        raise EmptySignalError(f"signal '{name}' has no finite samples")


def analyze(data: BagData, config: AnalysisConfig, joints: Sequence[str] = ()
            ) -> AnalysisResult:
    """Run the analysis over the bag's series: per signal its series, peaks and return-map
    figures, and rig against twin per motor where the bag has both."""
    signals: dict[str, SignalResult] = {}
    analyses: dict[str, SignalAnalysis] = {}
    if joints:
        if data.joint_positions is None:
            raise AnalysisError(f'joint signals {list(joints)} asked for but the bag has no '
                                f'joint states')
        for j in joints:
            if j not in data.joint_names:
                raise AnalysisError(f"joint '{j}' is not in the bag's joint states "
                                    f'{data.joint_names}')
    sources: dict[str, SourceAnalysis] = {}
    for source, cs in data.currents.items():
        for motor in MOTORS:
            _check_finite(f'{source}/{motor}', getattr(cs, motor))
        src = sources[source] = SourceAnalysis(source, config, keep_s=math.inf)
        phase = cs.phase if cs.phase is not None else np.full(len(cs), math.nan)
        out = src.process(cs.t, cs.seq, cs.upstroke, cs.downstroke, phase)
        for motor, (y, first) in out.items():
            sig = src.signals[motor]
            sig.flush()
            _record(sig, cs.t, getattr(cs, motor), y, first, signals, analyses)
    for j in joints:
        assert data.joint_positions is not None and data.joint_t is not None
        name = f'twin/{j}'
        x = data.joint_positions[:, data.joint_names.index(j)]
        _check_finite(name, x)
        track = sources['twin'].track if 'twin' in sources else None
        sig = SignalAnalysis(name, 'rad', config, track=track)
        y, first = sig.process(data.joint_t, x)
        sig.flush()
        _record(sig, data.joint_t, x, y, first, signals, analyses)
    comparisons: dict[str, MotorComparison] = {}
    if {'rig', 'twin'} <= set(data.currents):
        for motor in MOTORS:
            rig, twin = analyses[f'rig/{motor}'], analyses[f'twin/{motor}']
            rs, tws = signals[f'rig/{motor}'].series, signals[f'twin/{motor}'].series
            assert rs is not None and tws is not None
            cmp = CycleComparator(rig_decision_lag_s=0.0, keep_s=math.inf,
                                  delay_s=rig.design.group_delay_s)
            cmp.add_twin(tws.t, tws.causal, twin.comparison_times(_all_points(twin)),
                         data.currents['twin'].phase)
            cmp.add_rig(rs.t, rs.causal, rig.comparison_times(_all_points(rig)),
                        data.currents['rig'].phase)
            comparisons[motor] = MotorComparison(tuple(cmp.ready()))
    return AnalysisResult(config, signals, comparisons, title=Path(data.path).name,
                          flap_commands=list(data.flap_commands), tip=data.tip)


def _all_points(sig: SignalAnalysis) -> NewPoints:
    return {k: (h.times_s, h.values) for k, h in sig.histories.items() if h.count}


def _record(sig: SignalAnalysis, t: np.ndarray, x: np.ndarray, y: np.ndarray,
            first: NewPoints, signals: dict[str, SignalResult],
            analyses: dict[str, SignalAnalysis]) -> None:
    analyses[sig.name] = sig
    ok = np.isfinite(y)
    try:
        zp = np.full(y.shape, np.nan)
        zp[ok] = zero_phase_lowpass(x[ok], sig.design)
    except EmptySignalError:
        zp = y
    signals[sig.name] = _signal_result(sig, first, Series(t, x, zp, y))


def _rate(t: np.ndarray) -> float:
    if t.size < 2:
        return math.nan
    dt = float(np.median(np.diff(t)))
    return 1.0 / dt if dt > 0 else math.nan


def compare_published(data: BagData, result: AnalysisResult) -> dict[str, PublishedMatch]:
    """Peaks the node published live (ReturnMap) against the offline points of the same
    signal and stroke (keys "signal" or "signal stroke")."""
    out: dict[str, PublishedMatch] = {}
    by_map: dict[tuple[str, str], list[float]] = {}
    for p in data.published_peaks:
        by_map.setdefault((p.signal, p.stroke), []).append(p.time_s)
    for (name, stroke), live in by_map.items():
        key = f'{name} {stroke}' if stroke else name
        sig = result.signals.get(name)
        off = sig.maps.get(stroke) if sig is not None else None
        if off is None:
            out[key] = PublishedMatch(len(live), None)
            continue
        ot = off.time_s
        matched = int(sum(bool(np.any(np.abs(ot - x) < 1e-6)) for x in live))
        out[key] = PublishedMatch(len(live), int(ot.size), matched)
    return out


def _origin(data: BagData) -> float:
    """The record's first current sample [s]: frequency steps count from it."""
    starts = [float(cs.t[0]) for cs in data.currents.values() if len(cs)]
    return min(starts) if starts else 0.0


def step_comparisons(steps: Sequence[StepFrequency], result: AnalysisResult, origin: float
                     ) -> list[StepComparison]:
    """Per frequency step (aligned with ``steps``): rig against twin over the step's settled
    part (the mean lag, amplitude ratio, RMS difference and correlation of the compared
    cycles that start in it, per motor) and whether each source settled there (the step's
    peaks of each motor's primary map form a periodic orbit, as return_map_figures judges a
    map, in the signal's band: settle_spread_rel x its largest mean |peak|; both motors)."""
    from batwing_analysis.return_map import return_map_figures
    config = result.config
    out = []
    for s in steps:
        a, b = origin + s.settled_from_s, origin + s.settled_to_s
        motors = {motor: StepMotorComparison.of(c.in_window(a, b))
                  for motor, c in result.comparisons.items()}
        settled: dict[str, bool] = {}
        for source in SOURCES:
            verdicts = []
            for motor in MOTORS:
                sig = result.signals.get(f'{source}/{motor}')
                if sig is None:
                    continue
                m = sig.maps.get(sig.primary)
                if m is None:
                    verdicts.append(False)
                    continue
                sel = (m.time_s >= a) & (m.time_s < b)
                if np.count_nonzero(sel) < config.settle_window + 1:
                    verdicts.append(False)
                    continue
                scale = max(float(np.mean(np.abs(mm.value)))
                            for k, mm in sig.maps.items() if k != SECTION and mm.count)
                fig = return_map_figures(m.time_s[sel], m.value[sel],
                                         recent=config.recent_peaks,
                                         settle_threshold=config.settle_spread_rel * scale,
                                         settle_window=config.settle_window)
                verdicts.append(bool(fig.settled))
            if verdicts:
                settled[source] = all(verdicts)
        out.append(StepComparison(s.commanded_hz, s.settled_from_s, s.settled_to_s, motors,
                                  settled))
    return out


def topic_rates(bag: Path) -> dict[str, float | None]:
    """Per topic: the mean rate over its own span (first to last message, log time), as
    batwing-run's summary counts it (batwing_analysis.bagio.topic_rates, the one reader)."""
    from batwing_analysis import bagio
    try:
        return {name: rate for name, (_, rate) in bagio.topic_rates(bag).items()}
    except Exception:  # noqa: BLE001 (read_bag has read it already; rates are extras)
        return {}


def frequency_steps_of(data: BagData) -> list[StepFrequency]:
    """Commanded against reached frequency per step of /batwing/flap_command (the rig's from
    its crank phase, the twin's from its own; :mod:`batwing_analysis.frequency`); times from
    the first current sample. Empty without rig currents or flap commands."""
    rig, twin = data.currents.get('rig'), data.currents.get('twin')
    if rig is None or rig.phase is None or not len(rig) or not data.flap_commands:
        return []
    ramps = data.flap_command_ramps_s
    steps = steps_of(data.flap_commands,
                     ramps if len(ramps) == len(data.flap_commands) else None)
    return step_frequencies(steps, rig.t, rig.phase, twin.t if twin is not None else None,
                            twin.phase if twin is not None else None, t_origin=_origin(data))


def frequency_lines(steps: list[dict[str, Any]]) -> list[str]:
    """The summary's lines of the frequency steps: commanded against reached, one line, and
    the shortfall line where the rig did not reach a step."""
    if not steps:
        return []
    from batwing_analysis.frequency import StepFrequency
    objs = [StepFrequency.from_dict(s) for s in steps]
    line = 'frequency steps (commanded -> rig reached / twin): ' + ', '.join(
        f'{s.commanded_hz:g} -> {_num(s.reached_hz)} / {_num(s.twin_hz)} Hz' for s in objs)
    short = shortfall_line(objs)
    return [line] + ([short] if short else [])


def summarize(bag: Path, data: BagData, result: AnalysisResult, twin_source: str,
              twin_replay: dict[str, Any] | None) -> AnalysisSummary:
    """analysis.json of ``result`` (the analysis of ``data``, read from ``bag``), before its
    figures are written."""
    from batwing_analysis import html_report
    sources = {}
    for source, cs in data.currents.items():
        gaps = int(np.count_nonzero((np.diff(cs.seq) - 1) % (1 << 32))) if len(cs) > 1 else 0
        sources[source] = SourceSummary(
            cs.topic, len(cs), gaps, cs.sample_rate_hz(),
            float(cs.t[-1] - cs.t[0]) if len(cs) else 0.0)
    rates = topic_rates(bag)
    steps = frequency_steps_of(data)
    from batwing_analysis.orbit_check import orbit_checks, twin_config
    twin_cfg = twin_config(bag)
    orbit = orbit_checks(data, steps, _origin(data), twin_cfg)
    return AnalysisSummary(
        bag=str(bag), storage=data.storage, recording=html_report.recording_info(bag),
        topics={t: TopicInfo(ty, n, rates.get(t)) for t, (ty, n) in sorted(data.topics.items())},
        missing_topics=[t for t in CURRENT_TOPICS.values() if t not in data.topics],
        stream_notes=data.notes, twin_source=twin_source, twin_replay=twin_replay,
        sources=sources, result=result, frequency_steps=steps,
        step_comparison=step_comparisons(steps, result, _origin(data)),
        published_peaks=compare_published(data, result), orbit_check=orbit)


def run(bag: Path, out_dir: Path, config: AnalysisConfig, joints: Sequence[str] = (),
        figures: bool = True, fit_files: Sequence[Path] = ()) -> dict[str, Any]:
    """Analyse ``bag`` into ``out_dir``; return the JSON document written. With figures, also
    the page (index.html, html_report) and its plot data (plots.json)."""
    from batwing_analysis import html_report
    from batwing_analysis.figures import write_figures
    data = read_bag(bag)
    twin_source, twin_replay = 'recorded' if 'twin' in data.currents else 'none', None
    if 'twin' not in data.currents and 'rig' in data.currents:
        twin_source, twin_replay = replay_twin(bag, data)
    result = analyze(data, config, joints)
    summary = summarize(bag, data, result, twin_source, twin_replay)
    out_dir.mkdir(parents=True, exist_ok=True)
    if figures:
        summary = replace(summary, figures=[f.name for f in write_figures(out_dir, result)])
    doc = summary.as_dict()
    (out_dir / 'analysis.json').write_text(json.dumps(json_safe(doc), indent=1))
    if figures:
        plots = html_report.plots_doc({n: s.as_dict() for n, s in result.series().items()},
                                      doc['signals'])
        (out_dir / html_report.PLOTS).write_text(json.dumps(json_safe(plots)))
        html_report.write_page(out_dir, fit_files=fit_files)
    return doc


def replay_twin(bag: Path, data: BagData) -> tuple[str, dict[str, Any]]:
    """A rig-only bag: the twin recomputed from its rig samples (batwing_analysis.replay, the
    engine of batwing-twin-replay) into ``data`` (twin currents, tip, joint positions).
    ('replayed', what the replay did), or ('none', why not) where the bag cannot drive it."""
    from batwing_analysis.replay import SeriesSink, read_drive, replay_bag
    from batwing_sim.model import JOINT_NAMES
    sink = SeriesSink()
    try:
        res = replay_bag(read_drive(bag), sink=sink)
    except AnalysisError as exc:
        return 'none', {'error': _one_line(exc)}
    if not sink.rows:
        return 'none', {'error': 'the replay gave no twin sample'}
    data.currents['twin'] = sink.currents()
    if data.tip is None:
        data.tip = np.array(sink.tip)
    if data.joint_positions is None:
        data.joint_names = list(JOINT_NAMES)
        data.joint_t = data.currents['twin'].t
        data.joint_positions = np.array(sink.q)
    return 'replayed', {'sim_node_parameters': res.config_source,
                        'parameters': res.config.values, 'start': res.start_note,
                        'summary': res.summary_line()}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='batwing-analyze',
        description='Analyse a batwing rosbag2 bag (MCAP or sqlite3): low-pass series, peaks, '
                    'return maps, rig against twin; writes PNGs and analysis.json.')
    ap.add_argument('bag', type=Path, help='bag directory (with metadata.yaml)')
    ap.add_argument('--out', type=Path, default=None,
                    help='output directory (default: <bag>_analysis next to the bag)')
    ap.add_argument('--params', type=Path, default=None,
                    help='analysis_node params file (default: the installed analysis.yaml)')
    ap.add_argument('--sample-rate-hz', type=float, default=None)
    ap.add_argument('--cutoff-hz', type=float, default=None)
    ap.add_argument('--order', type=int, default=None)
    ap.add_argument('--joints', default=None,
                    help='comma-separated twin joints analysed as signals (default: params)')
    ap.add_argument('--no-figures', action='store_true',
                    help='write the JSON only (no PNGs, no index.html)')
    ap.add_argument('--fit', type=Path, action='append', default=[],
                    help="batwing-fit's fit.json of this bag for the page's parameter table "
                         '(default: one naming the bag in the report or run folder)')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = args.params or default_params_file()
        config = AnalysisConfig.from_params_file(params) if params else AnalysisConfig()
        joints_text = ''
        if params:
            raw = yaml.safe_load(Path(params).read_text()) or {}
            joints_text = str(node_parameters(raw, 'analysis_node').get('joint_signals', ''))
        if args.joints is not None:
            joints_text = args.joints
        overrides = {k: v for k, v in (('sample_rate_hz', args.sample_rate_hz),
                                       ('cutoff_hz', args.cutoff_hz),
                                       ('filter_order', args.order)) if v is not None}
        config = replace(config, **overrides)
        joints = [j.strip() for j in joints_text.split(',') if j.strip()]
        bag = args.bag.resolve() if args.bag.exists() else args.bag
        out = args.out or bag.parent / f'{bag.name}_analysis'
        doc = run(bag, out, config, joints, figures=not args.no_figures, fit_files=args.fit)
    except (AnalysisError, SignalError, OSError, yaml.YAMLError) as exc:
        print(f'batwing-analyze: error: {_one_line(exc)}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for note in doc['stream_notes']:
        print(f'batwing-analyze: warning: {note}', file=sys.stderr)
    replayed = doc['twin_source'] == 'replayed'
    for t in doc['missing_topics']:
        if not (replayed and t == CURRENT_TOPICS['twin']):
            print(f'batwing-analyze: warning: bag has no {t}; analysed without it',
                  file=sys.stderr)
    if replayed:
        r = doc['twin_replay']
        print(f"twin: replayed from the bag's rig samples (a rig-only bag: no recorded twin), "
              f"sim_node parameters {r['sim_node_parameters']}; {r['summary']}")
    elif doc['twin_replay'] is not None:
        print(f"batwing-analyze: warning: no twin to compare with: the bag has none and its "
              f"rig samples cannot drive a replay: {doc['twin_replay']['error']}",
              file=sys.stderr)
    for source, s in doc['sources'].items():
        rate = s['sample_rate_hz_measured']
        if rate and abs(rate / config.sample_rate_hz - 1.0) > 0.05:
            print(f'batwing-analyze: warning: {source} samples arrive at {rate:.1f} Hz but the '
                  f'filter is designed for sample_rate_hz {config.sample_rate_hz} '
                  f'(--sample-rate-hz to change)', file=sys.stderr)
        if s['sequence_gaps']:
            print(f"batwing-analyze: warning: {source} has {s['sequence_gaps']} sequence gaps "
                  f'in the bag', file=sys.stderr)
    for name, s in doc['signals'].items():
        for line in summary_lines(name, s):
            print(line)
    for line in frequency_lines(doc['frequency_steps']):
        print(line)
    for line in orbit_lines(doc.get('orbit_check') or []):
        print(line)
    print(f'wrote {out}/analysis.json' + (f", index.html, plots.json and "
                                          f"{', '.join(doc['figures'])}"
                                          if doc['figures'] else ''))
    return 0


def orbit_lines(checks: list[dict[str, Any]]) -> list[str]:
    """The summary's orbit lines: one per step where the model has two orbits or more (rig
    and twin on different ones said in capitals: batwing_analysis.orbit_check)."""
    from batwing_analysis.orbit_check import OrbitCheck
    return ['orbits: ' + OrbitCheck.from_dict(c).line() for c in checks if c['orbits'] > 1]


def summary_lines(name: str, s: dict[str, Any]) -> list[str]:
    """One line per signal of analysis.json: its primary map in full, the others in brief."""
    unit = s.get('unit', '')
    maps = s.get('maps') or {}
    primary = s.get('primary', '')
    labels = {'': 'peaks', 'section': 'section'}

    def state(f: dict[str, Any]) -> str:
        if f.get('settled'):
            return f"period {f.get('period')}, settled after {_num(f.get('settling_time_s'))} s"
        return 'not periodic (not settled)'

    m = maps.get(primary)
    if m is None:
        return [f'{name}: no peaks']
    f = m['figures'] or {}
    period = f.get('period') or 0
    spread = f"spread {_num(f.get('spread'))} {unit}"       # of the recent peaks
    if period and f.get('branch_spreads'):                  # on the orbit, per branch
        spread = ('spread on the orbit ' + '/'.join(_num(x) for x in f['branch_spreads'])
                  + f' {unit}')
    label = labels.get(primary, f'{primary} peaks')
    line = (f"{name} {label}: {len(m['peaks']['value'])}, mean {_num(f.get('mean'))} {unit}, "
            f"{spread}, fixed-point slope {_num(f.get('fixed_point_slope'))}, {state(f)}, "
            f"cycle {_num(f.get('mean_cycle_frequency_hz'))} Hz")
    others = [f"{labels.get(k, k)} {state(o['figures'] or {})}"
              for k, o in maps.items() if k != primary]
    if others:
        line += '; ' + '; '.join(others)
    if not s.get('flap_phase_known'):
        line += '; flap phase unknown: peaks by the dominance rule, not per stroke'
    if s['nan_skipped']:
        line += f", {s['nan_skipped']} NaN skipped"
    return [line]


def _one_line(exc: BaseException) -> str:
    """An error as one line (a YAML error's message spans several)."""
    text = str(exc) or type(exc).__name__
    return ' '.join(part.strip() for part in text.splitlines() if part.strip())


def _num(value: object) -> str:
    """A figure for the summary: 4 significant digits, 'n/a' where undetermined."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value == value:
        return f'{value:.4g}'
    return 'n/a'


if __name__ == '__main__':
    raise SystemExit(main())
