"""Live retuning of the analysis: the low-pass carries its state to a new cutoff, thresholds
change for the peaks not yet decided, structural settings are refused (nothing changed)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from batwing_analysis.errors import AnalysisError
from batwing_common.filters import StreamingLowPass, design_lowpass
from batwing_analysis.pipeline import AnalysisConfig, SignalAnalysis, TUNABLE, retune_all

FS = 500.0


def _humps(n: int, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """1.5 Hz strokes with a big and a small hump per cycle, plus a slow offset."""
    t = t0 + np.arange(n) / FS
    x = (1.0 * np.sin(2 * np.pi * 1.5 * t).clip(0) + 0.15 * np.sin(2 * np.pi * 4.5 * t)
         + 0.3)
    return t, x


def test_retune_of_a_settled_filter_continues_exactly_at_its_level():
    old, new = design_lowpass(20.0, FS, 4), design_lowpass(5.0, FS, 4)
    f = StreamingLowPass(old)
    y0 = f.process(np.full(300, 1.5))
    f.retune(new)
    rest = np.sin(np.linspace(0.0, 6.0, 400)) + 1.5
    fresh = StreamingLowPass(new).process(np.concatenate(([1.5], rest)))[1:]
    np.testing.assert_allclose(y0, 1.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f.process(rest), fresh, rtol=0, atol=1e-12)
    assert f.design is new


@pytest.mark.parametrize('chunk', [1, 7, 39, 40, 400])
def test_a_retuned_filter_is_the_new_design_in_chunks_of_any_length(chunk):
    """Short chunks are stepped section by section in Python, long ones by sosfilt: after a
    retune both must run the new design (a short-chunk path left on the old sections once
    gave 0.5003 for 0.5 through the live node)."""
    old, new = design_lowpass(20.0, FS, 4), design_lowpass(2.0, FS, 4)
    f = StreamingLowPass(old)
    f.process(np.full(300, 0.5))
    f.retune(new)
    rest = 0.5 + np.sin(np.linspace(0.0, 9.0, 400))
    fresh = StreamingLowPass(new).process(np.concatenate(([0.5], rest)))[1:]
    got = np.concatenate([f.process(rest[i:i + chunk]) for i in range(0, rest.size, chunk)])
    np.testing.assert_allclose(got, fresh, rtol=0, atol=1e-12)


def test_retune_mid_signal_leaves_no_step_where_a_reset_would():
    old, new = design_lowpass(20.0, FS, 4), design_lowpass(8.0, FS, 4)
    _, x = _humps(2000)
    k = 1234
    f = StreamingLowPass(old)
    before = f.process(x[:k])
    f.retune(new)
    after = f.process(x[k:])
    largest_step = np.max(np.abs(np.diff(before)))
    assert abs(after[0] - before[-1]) <= 2.0 * largest_step
    restarted = StreamingLowPass(new).process(x[k:])    # what a fresh filter would do
    assert abs(restarted[0] - before[-1]) > 4.0 * abs(after[0] - before[-1])


def test_retune_before_any_sample_is_the_new_filter():
    _, x = _humps(300)
    f = StreamingLowPass(design_lowpass(20.0, FS, 2))
    f.retune(design_lowpass(10.0, FS, 2))
    np.testing.assert_array_equal(
        f.process(x), StreamingLowPass(design_lowpass(10.0, FS, 2)).process(x))


def test_new_prominence_decides_later_peaks_as_a_fresh_analysis_would():
    low = AnalysisConfig(current_prominence_a=0.05, relative_prominence=0.0)
    high = replace(low, current_prominence_a=0.5)
    t, x = _humps(5000)
    k = 2500
    live = SignalAnalysis('rig/upstroke', 'A', low)
    _, first = live.process(t[:k], x[:k])
    live.retune(high)
    y_live, new_live = live.process(t[k:], x[k:])
    ref = SignalAnalysis('rig/upstroke', 'A', high)
    y_ref, _ = ref.process(t[:k], x[:k])
    y_ref2, new_ref = ref.process(t[k:], x[k:])
    np.testing.assert_array_equal(y_live, y_ref2)      # the filter is untouched
    later = t[k] + live.config.peak_window_s
    got = new_live[''][0][new_live[''][0] > later]
    want = new_ref[''][0][new_ref[''][0] > later]
    np.testing.assert_array_equal(got, want)
    assert first[''][0].size > 2 * want.size > 0        # the low threshold took the small humps
    assert live.settings.prominence == 0.5


def test_new_cutoff_moves_the_delay_correction():
    cfg = AnalysisConfig()
    sig = SignalAnalysis('rig/upstroke', 'A', cfg)
    t, x = _humps(1000)
    sig.process(t, x)
    sig.retune(replace(cfg, cutoff_hz=5.0))
    assert sig.design.cutoff_hz == 5.0
    assert sig.detector.delay_s == sig.sampler.delay_s == sig.design.group_delay_s
    assert sig.design.group_delay_s > design_lowpass(20.0, FS, 4).group_delay_s


@pytest.mark.parametrize('change,fragment', [
    ({'peak_window_s': 0.5}, "'peak_window_s'"),
    ({'sample_rate_hz': 1000.0}, "'sample_rate_hz'"),
    ({'cutoff_hz': 300.0}, 'cutoff_hz 300.0'),          # above Nyquist
    ({'relative_prominence': 0.0}, 'restart'),
])
def test_refused_retune_changes_nothing(change, fragment):
    cfg = AnalysisConfig()
    sig = SignalAnalysis('rig/upstroke', 'A', cfg)
    design, settings = sig.design, sig.settings
    with pytest.raises(AnalysisError, match=fragment.replace('(', r'\(')) as info:
        sig.retune(replace(cfg, **change))
    assert fragment in str(info.value)
    assert sig.config is cfg and sig.design is design and sig.settings is settings


def test_retune_all_is_all_or_nothing():
    with_rule = SignalAnalysis('rig/upstroke', 'A', AnalysisConfig(relative_prominence=0.6))
    without = SignalAnalysis('twin/q2', 'rad', AnalysisConfig(relative_prominence=0.0))
    with pytest.raises(AnalysisError, match='restart'):
        retune_all([with_rule, without], AnalysisConfig(relative_prominence=0.3))
    assert with_rule.config.relative_prominence == 0.6
    assert with_rule.dominance is not None and with_rule.dominance.relative == 0.6


def test_the_tunable_fields_are_config_fields():
    assert set(TUNABLE) <= set(AnalysisConfig.__dataclass_fields__)
