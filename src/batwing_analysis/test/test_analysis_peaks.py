"""Streaming peaks equal find_peaks on the whole series, whatever the chunking."""

import numpy as np
import pytest
from scipy import signal as sps

from batwing_analysis.errors import PeakSettingsError
from batwing_common.filters import design_lowpass, lowpass
from batwing_analysis.peaks import Peaks, PeakSettings, StreamingPeakDetector, detect_peaks


def _noisy_cycle(n=30_000, fs=500.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    x = (0.3 + 0.2 * np.sin(2 * np.pi * 2.5 * t) + 0.05 * np.sin(2 * np.pi * 7.5 * t + 1)
         + 0.03 * rng.standard_normal(n))
    return t, x


def _stream(det, t, x, rng, max_chunk=200):
    parts, i = [], 0
    while i < x.size:
        n = int(rng.integers(0, max_chunk))
        parts.append(det.process(t[i:i + n], x[i:i + n]))
        i += n
    parts.append(det.flush())
    return Peaks.concat(parts)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize('wlen', [51, 200, 401])
def test_streaming_equals_find_peaks(seed, wlen):
    t, raw = _noisy_cycle(seed=seed)
    x = lowpass(raw, design_lowpass(15.0, 500.0, 4))
    s = PeakSettings(prominence=0.05, wlen=wlen)
    ref, props = sps.find_peaks(x, **s.find_peaks_kwargs())
    got = _stream(StreamingPeakDetector(s), t, x, np.random.default_rng(seed))
    np.testing.assert_array_equal(got.index, ref)
    np.testing.assert_allclose(got.prominence, props['prominences'], rtol=0, atol=0)
    np.testing.assert_array_equal(got.value, x[ref])
    assert ref.size > 50


def test_raw_noise_is_not_double_counted():
    t, raw = _noisy_cycle(seed=5)
    s = PeakSettings(prominence=0.15, wlen=200)
    peaks = detect_peaks(t, lowpass(raw, design_lowpass(15.0, 500.0, 4)), s)
    # 2.5 Hz for 60 s: one peak per cycle, never a noise ripple.
    assert peaks.index.size in (149, 150)
    assert np.all(np.diff(peaks.time_s) > 0.3)


def test_plateaus_and_heights_match_scipy():
    rng = np.random.default_rng(3)
    x = np.round(rng.standard_normal(5000).cumsum() * 2) / 2  # many flat tops
    t = np.arange(x.size) * 1.0
    s = PeakSettings(prominence=1.0, wlen=31, height=0.0)
    ref, _ = sps.find_peaks(x, **s.find_peaks_kwargs())
    got = _stream(StreamingPeakDetector(s), t, x, rng, max_chunk=17)
    np.testing.assert_array_equal(got.index, ref)
    np.testing.assert_array_equal(detect_peaks(t, x, s).index, ref)


def test_group_delay_corrects_peak_times():
    fs = 1000.0
    d = design_lowpass(20.0, fs, 4)
    t = np.arange(10_000) / fs
    x = np.cos(2 * np.pi * 1.0 * t)  # peaks at whole seconds
    peaks = detect_peaks(t, lowpass(x, d), PeakSettings(0.5, 500), delay_s=d.group_delay_s)
    err = peaks.time_s - np.round(peaks.time_s)
    assert peaks.index.size >= 8
    assert np.abs(err[1:]).max() <= 1.5 / fs


def test_memory_bounded():
    s = PeakSettings(prominence=0.05, wlen=100)
    det = StreamingPeakDetector(s)
    t, x = _noisy_cycle(n=50_000)
    for i in range(0, x.size, 10):
        det.process(t[i:i + 10], x[i:i + 10])
        assert det._x.size <= 3 * s.wlen


@pytest.mark.parametrize('kw', [dict(prominence=0.0, wlen=10), dict(prominence=1.0, wlen=2),
                                dict(prominence=float('nan'), wlen=10)])
def test_bad_settings(kw):
    with pytest.raises(PeakSettingsError):
        PeakSettings(**kw)


def _double_hump(n=20_000, fs=500.0, f0=2.0, seed=0):
    """Two humps per cycle (a major and a minor one), like the motor currents of a stroke."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    ph = 2 * np.pi * f0 * t
    env = 1.0 + 0.8 * np.exp(-t / 1.0)
    x = 0.3 + env * (0.5 * np.maximum(np.sin(ph), 0) ** 2
                     + 0.2 * np.maximum(np.sin(ph + np.pi), 0) ** 2)
    return t, x + 0.005 * rng.standard_normal(n)


@pytest.mark.parametrize('seed', [0, 1])
def test_dominance_stage_equals_its_whole_series_rule_and_keeps_one_peak_per_cycle(seed):
    from batwing_analysis.peaks import select_dominant
    t, raw = _double_hump(seed=seed)
    x = lowpass(raw, design_lowpass(20.0, 500.0, 4))
    s = PeakSettings(prominence=0.02, wlen=250, relative_prominence=0.6)
    ref, props = sps.find_peaks(x, **s.find_peaks_kwargs())
    assert ref.size >= 158  # 40 s at 2 Hz: both humps of the 80 cycles pass the first stage
    keep = select_dominant(ref, props['prominences'], s.wlen // 2, s.relative_prominence)
    got = _stream(StreamingPeakDetector(s), t, x, np.random.default_rng(seed))
    np.testing.assert_array_equal(got.index, ref[keep])
    # one (major) peak per 0.5 s cycle, the transient included (away from the record's end,
    # where a minor hump may lack its major neighbour)
    inner = got.index < x.size - s.wlen
    assert np.count_nonzero(inner) in (78, 79)
    np.testing.assert_allclose(np.diff(got.time_s[inner]), 0.5, atol=0.01)
    assert got.value[inner].min() > 0.75  # majors only: minor humps peak below 0.3 + 0.2 * 1.8


def test_bad_relative_prominence():
    with pytest.raises(PeakSettingsError, match='relative_prominence'):
        PeakSettings(0.1, 10, relative_prominence=1.0)


def test_neighbourhood_max_matches_brute_force():
    from batwing_analysis.peaks import neighbourhood_max
    rng = np.random.default_rng(7)
    idx = np.sort(rng.choice(5000, 400, replace=False))
    prom = rng.random(400)
    for half in (0, 3, 40, 300):
        brute = [prom[np.abs(idx - i) <= half].max() for i in idx]
        np.testing.assert_array_equal(neighbourhood_max(idx, prom, half), brute)
