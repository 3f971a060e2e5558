"""Return-map figures against maps whose answers are known."""

import math

import numpy as np
import pytest

from batwing_analysis.errors import EmptySignalError
from batwing_analysis.return_map import (compare_cycle, cycle_frequencies, fixed_point_slope,
                                         pairs, return_map_figures, settling_index)


def _linear_map(lam, x0, xstar, n, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    v = [x0]
    for _ in range(n - 1):
        v.append(xstar + lam * (v[-1] - xstar) + noise * rng.standard_normal())
    return np.array(v)


@pytest.mark.parametrize('lam', [-0.6, 0.2, 0.8])
def test_slope_recovers_multiplier(lam):
    v = _linear_map(lam, 2.0, 1.0, 40)
    assert fixed_point_slope(v) == pytest.approx(lam, abs=1e-9)


def test_slope_nan_when_undetermined():
    assert math.isnan(fixed_point_slope([1.0, 1.0, 1.0, 1.0, 1.0]))
    assert math.isnan(fixed_point_slope([1.0, 2.0]))


def test_pairs_and_frequencies():
    x, y = pairs([1, 2, 3])
    np.testing.assert_array_equal(x, [1, 2])
    np.testing.assert_array_equal(y, [2, 3])
    np.testing.assert_allclose(cycle_frequencies([0.0, 0.5, 1.0, 1.25]), [2, 2, 4])


def test_settling_index():
    v = np.r_[[5.0, 3.0, 2.0, 1.5], np.ones(20)]
    k = settling_index(v, threshold=0.01, window=3)
    # The window starting at 3 still holds 1.5; from 4 on all windows are flat.
    assert k == 4
    assert np.all([np.std(v[j:j + 3]) < 0.01 for j in range(k, v.size - 2)])
    assert settling_index(v + np.r_[np.zeros(23), 1.0], 0.01, 3) is None


def test_figures_of_settling_cycle():
    v = _linear_map(0.5, 1.5, 1.0, 60, noise=1e-4)
    t = np.arange(60) * 0.4  # 2.5 Hz
    f = return_map_figures(t, v, recent=30, settle_threshold=0.01, settle_window=5)
    assert f.peak_count == 60
    assert f.mean == pytest.approx(1.0, abs=1e-3)
    assert f.spread < 1e-3
    assert f.diagonal_distance < 1e-3
    assert f.settled and 0.0 < f.settling_time_s < 5.0
    assert f.first_half_spread > f.second_half_spread
    assert f.cycle_frequency_hz == pytest.approx(2.5)
    with pytest.raises(EmptySignalError):
        return_map_figures([], [])


def test_compare_cycle_known_lag_and_ratio():
    fs, f0, lag = 500.0, 2.0, 0.03
    t = np.arange(2000) / fs
    twin = 0.5 + 0.2 * np.cos(2 * np.pi * f0 * t)
    rig = 0.6 + 0.3 * np.cos(2 * np.pi * f0 * (t - lag))
    c = compare_cycle(1.0, 1.5, [0.53, 1.03, 1.53], t, rig, t, twin)
    assert c.phase_lag_s == pytest.approx(lag)
    assert c.phase_lag_rad == pytest.approx(2 * np.pi * lag * f0)
    assert c.amplitude_ratio == pytest.approx(1.5, rel=1e-3)
    assert c.rig_mean_a == pytest.approx(0.6, abs=2e-3)
    assert c.twin_mean_a == pytest.approx(0.5, abs=2e-3)
    assert compare_cycle(1.0, 1.5, [], t, rig, t, twin) is None


def test_cycle_comparator_streams_cycles_once_decidable():
    from batwing_analysis.return_map import CycleComparator
    fs, f0, lag = 500.0, 2.0, 0.04
    t = np.arange(int(6 * fs)) / fs
    twin = 0.5 + 0.2 * np.cos(2 * np.pi * f0 * t)
    rig = 0.5 + 0.1 * np.cos(2 * np.pi * f0 * (t - lag))
    twin_peaks = np.arange(0, 6, 0.5)
    rig_peaks = twin_peaks + lag
    cmp = CycleComparator(rig_decision_lag_s=0.3)
    got = []
    for i in range(0, t.size, 50):
        sl = slice(i, i + 50)
        cmp.add_twin(t[sl], twin[sl], twin_peaks[(twin_peaks >= t[sl][0])
                                                  & (twin_peaks <= t[sl][-1])])
        decided = rig_peaks[(rig_peaks >= t[sl][0]) & (rig_peaks <= t[sl][-1])]
        cmp.add_rig(t[sl], rig[sl], decided)
        got += cmp.ready()
    assert len(got) == twin_peaks.size - 1  # every cycle, each once
    starts = [c.cycle_start_s for c in got]
    assert starts == sorted(set(starts))
    for c in got:
        assert c.phase_lag_s == pytest.approx(lag)
        assert c.amplitude_ratio == pytest.approx(0.5, rel=1e-3)
        assert c.cycle_period_s == pytest.approx(0.5)
