"""Extreme values and stamps out of order (issue #24 section 4).

Before: three rig samples of 1e308 in a bag gave OverflowError in fixed_point_slope (even with
--no-figures); reversed, all-equal or stepped-back stamps were analysed silently into nonsense
(a negative settling time, a 1.047 Hz cycle for 2.5 Hz, twice the peaks); duplicated samples
were reported as sequence gaps. Live, another publisher's garbage MotorCurrents poisoned the
analysis for good.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from batwing_analysis.bagio import order_samples, read_bag
from batwing_analysis.errors import StampOrderError
from batwing_analysis.offline import main
from batwing_analysis.pipeline import AnalysisConfig, SourceAnalysis
from batwing_analysis.return_map import fixed_point_slope
from batwing_analysis.synthetic import settling_currents, write_currents_bag


@pytest.fixture(scope='module')
def rig():
    return settling_currents(12.0, lag_s=0.03, gain=1.1, seed=1)


def _copy(s):
    return {k: np.array(v, copy=True) for k, v in s.items()}


def _run(tmp_path, capsys, streams, name):
    bag = write_currents_bag(tmp_path / name, streams)
    out = tmp_path / f'{name}_out'
    code = main([str(bag), '--out', str(out), '--no-figures'])
    err = capsys.readouterr().err
    doc = json.loads((out / 'analysis.json').read_text()) if code == 0 else None
    return code, err, doc


def test_fixed_point_slope_of_extreme_values_is_nan_not_overflow():
    assert math.isnan(fixed_point_slope([1.0, 1e308, 1e308, 1e308, 1.0, 2.0]))
    assert fixed_point_slope([1.0, 0.5, 0.25, 0.125, 0.0625]) == pytest.approx(0.5)


@pytest.mark.slow
def test_samples_of_1e308_are_skipped_counted_and_said(tmp_path, capsys, rig):
    s = _copy(rig)
    s['upstroke'][[500, 501, 502]] = 1e308
    code, err, doc = _run(tmp_path, capsys, {'rig': s}, 'huge')
    assert code == 0, err
    assert '3 current values beyond the physical range' in err
    sig = doc['signals']['rig/upstroke']
    assert sig['nan_skipped'] == 3
    assert sig['figures']['peak_count'] >= 20


def test_reversed_stamps_are_refused_in_one_line(tmp_path, capsys, rig):
    s = _copy(rig)
    s['t'] = s['t'][::-1].copy()           # stamps run backwards; log time and seq forward
    s['log_t'] = rig['t']
    code, err, _ = _run(tmp_path, capsys, {'rig': s}, 'reversed')
    assert code == 1
    assert err.count('\n') == 1 and 'sequence numbers disagree' in err


def test_all_equal_stamps_are_refused(tmp_path, capsys, rig):
    s = _copy(rig)
    s['log_t'] = rig['t']
    s['t'] = np.full_like(rig['t'], rig['t'][0])
    code, err, _ = _run(tmp_path, capsys, {'rig': s}, 'equal')
    assert code == 1 and 'do not advance' in err and err.count('\n') == 1


def test_a_third_stepped_back_5_s_is_refused(tmp_path, capsys, rig):
    s = _copy(rig)
    s['log_t'] = rig['t']
    n = s['t'].size
    s['t'][n // 3: 2 * n // 3] -= 5.0
    code, err, _ = _run(tmp_path, capsys, {'rig': s}, 'stepped')
    assert code == 1 and 'largest back' in err and 'refused' in err


@pytest.mark.slow
def test_duplicated_samples_are_dropped_not_gaps(tmp_path, capsys, rig):
    s = _copy(rig)
    n = s['t'].size
    dup = np.repeat(np.arange(n), 2)            # every sample twice, as a doubled publisher
    s = {k: v[dup] for k, v in s.items()}
    s['seq'] = dup
    code, err, doc = _run(tmp_path, capsys, {'rig': s}, 'dup')
    assert code == 0, err
    assert f'{n} duplicated samples' in err and 'sequence gaps in the bag' not in err
    assert doc['sources']['rig']['samples'] == n
    assert doc['sources']['rig']['sequence_gaps'] == 0


def test_samples_only_out_of_bag_order_are_sorted_and_said(rig):
    t = rig['t'].copy()
    seq = np.arange(t.size)
    perm = np.arange(t.size)
    perm[[10, 11]] = perm[[11, 10]]           # two messages logged in the wrong order
    idx, notes = order_samples(t[perm], seq[perm], 'rig')
    np.testing.assert_array_equal(t[perm][idx], t)
    assert len(notes) == 1 and 'sorted by stamp' in notes[0]
    with pytest.raises(StampOrderError):
        order_samples(t[::-1], seq, 'rig')


def test_a_clean_bag_has_no_notes(tmp_path, rig):
    data = read_bag(write_currents_bag(tmp_path / 'clean', {'rig': rig}))
    assert data.notes == []


def test_live_garbage_from_another_publisher_is_dropped_and_the_analysis_recovers():
    cfg = AnalysisConfig()
    clean, dirty = SourceAnalysis('rig', cfg), SourceAnalysis('rig', cfg)
    rng = np.random.default_rng(1)
    t0 = 1000.0
    for k in range(300):                       # 30 s in 0.1 s batches, garbage in 10-20 s
        t = t0 + k * 0.1 + np.arange(50) / 500.0
        ph = (2 * np.pi * 2.5 * (t - t0)) % (2 * np.pi)
        up, down = 1.0 + 0.5 * np.sin(ph), 1.0 + 0.5 * np.cos(ph)
        seq = np.arange(50) + 50 * k
        clean.process(t, seq, up, down, ph, not_after=t[-1] + 1.0)
        dirty.process(t, seq, up, down, ph, not_after=t[-1] + 1.0)
        if 100 <= k < 200:
            g = rng.standard_normal(20) * 10.0 ** rng.integers(-3, 308, 20)
            gt = np.concatenate([rng.integers(0, 2 ** 32, 10) * 1.0,
                                 t[-1] - rng.uniform(0, 0.05, 10)])    # ahead / behind
            out = dirty.process(gt, rng.integers(0, 2 ** 32, 20), g, g[::-1], g * 3,
                                not_after=t[-1] + 1.0)
            assert not dirty.last_keep.any()
            assert all(np.isnan(y).all() for y, _ in out.values())
    assert dirty.stamps_dropped == 2000
    assert dirty.seq_gaps == 0
    for m in ('upstroke', 'downstroke'):
        assert dirty.signals[m].history.count == clean.signals[m].history.count > 50
    # and out-of-range values with good stamps: skipped and counted, the filter unharmed
    t = t0 + 30.0 + np.arange(50) / 500.0
    up = np.ones(50)
    up[5] = 1e308
    y, _ = dirty.process(t, np.arange(50) + 15000, up, np.ones(50), np.zeros(50))['upstroke']
    assert dirty.out_of_range == 1 and np.isnan(y[5]) and np.isfinite(np.delete(y, 5)).all()
