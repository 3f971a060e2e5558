"""The typed analysis result (batwing_analysis.result): analysis.json is written from it and
reads back into it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from batwing_analysis.bagio import read_bag
from batwing_analysis.offline import analyze, main
from batwing_analysis.pipeline import AnalysisConfig
from batwing_analysis.result import AnalysisSummary, MotorComparison, PeakMap, SignalResult, \
    json_safe
from batwing_analysis.return_map import CycleFigures

#: a real recording (batwing-run, rig and twin, flap commands, the node's live peaks)
BAG = Path(__file__).resolve().parents[3] / 'bags' / 'ref_low'


@pytest.fixture(scope='module')
def written(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp('ref_low') / 'out'
    assert main([str(BAG), '--out', str(out), '--no-figures']) == 0
    return json.loads((out / 'analysis.json').read_text())


@pytest.mark.slow
def test_analysis_json_reads_back_into_the_typed_summary_and_writes_the_same(written):
    summary = AnalysisSummary.from_dict(written)
    assert json.loads(json.dumps(json_safe(summary.as_dict()))) == written
    # and every part of it was there to compare: nothing passed by being empty
    assert {'rig/upstroke', 'twin/downstroke'} <= set(summary.result.signals)
    assert summary.frequency_steps and summary.step_comparison and summary.published_peaks
    assert all(c.cycles for c in summary.result.comparisons.values())
    assert summary.topics and summary.sources and summary.recording


@pytest.mark.slow
def test_the_typed_result_of_analyze_is_what_analysis_json_holds(written):
    result = analyze(read_bag(BAG), AnalysisConfig(**written['config']))
    assert json_safe(result.signals_doc()) == written['signals']
    assert json_safe(result.comparison_doc()) == written['comparison']
    up = result.signals['rig/upstroke']
    assert up.source == 'rig' and up.what == 'upstroke' and up.unit == 'A'
    assert up.series is not None and up.series.t.size == written['sources']['rig']['samples']
    assert up.primary_map.count == len(written['signals']['rig/upstroke']['peaks']['value'])
    assert set(result.currents()) == set(result.signals)      # no joints asked for


def test_undetermined_figures_are_null_in_json_and_nan_typed():
    fig = {'peak_count': 1, 'mean': 0.5, 'spread': None, 'diagonal_distance': None,
           'fixed_point_slope': None, 'settled': False, 'settling_time_s': None,
           'first_half_mean': 0.5, 'second_half_mean': None, 'first_half_spread': None,
           'second_half_spread': None, 'cycle_frequency_hz': None,
           'mean_cycle_frequency_hz': None, 'period': 0, 'branch_means': [0.5],
           'branch_spreads': [None], 'branch_slopes': []}
    doc = {'peaks': {'time_s': [1.0], 'value': [0.5]}, 'figures': fig, 'peaks_before_end': 0,
           'peaks_decided_at_end': 1}
    m = PeakMap.from_dict(doc)
    assert math.isnan(m.figures.spread) and math.isnan(m.figures.branch_spreads[0])
    assert m.figures.branch_means == (0.5,) and m.count == 1
    assert json_safe(m.as_dict()) == doc


def test_a_signal_without_points_in_its_primary_map_writes_an_empty_one():
    s = SignalResult('twin/q2', 'rad', 10, 0, 500.0, True, 'upstroke', 0.0, {})
    d = s.as_dict()
    assert d['peaks'] == {'time_s': [], 'value': []} and d['figures'] is None
    assert d['peak_picking'] == 'one peak per stroke per cycle, by flap phase'
    assert SignalResult.from_dict('twin/q2', json_safe(d)).as_dict() == d


def test_a_motor_comparison_summarises_its_cycles():
    cyc = [CycleFigures(10.0 + k, 0.5, 0.01 * k, 0.1 * k, 1.0 + k, 0.4, 0.4,
                        rms_difference_a=math.nan if k == 0 else 0.1)
           for k in range(3)]
    d = MotorComparison(tuple(cyc)).as_dict()
    assert d['cycles'] == 3 and d['phase_lag_s_mean'] == pytest.approx(0.01)
    assert d['amplitude_ratio_mean'] == pytest.approx(2.0)
    assert d['rms_difference_a_mean'] == pytest.approx(0.1)       # the NaN cycle left out
    assert d['waveform_basis_cycles'] == {'none': 3}
    back = MotorComparison.from_dict(json.loads(json.dumps(json_safe(d))))
    assert [c.cycle_start_s for c in back.cycles] == [10.0, 11.0, 12.0]
    assert [c.cycle_start_s for c in back.in_window(10.5, 12.0)] == [11.0]
    assert json_safe(back.as_dict()) == json_safe(d)
    assert MotorComparison().as_dict() == {'cycles': 0}
