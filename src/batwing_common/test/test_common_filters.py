"""Streaming low-pass: chunked equals batch, steady-state start, design errors, NaN."""

import numpy as np
import pytest
from scipy import signal as sps

import warnings

from batwing_common.filters import (SHORT_CHUNK, EmptySignalError, FilterDesignError,
                                    NonFiniteSampleError, StreamingLowPass, butter_sos,
                                    design_lowpass, finite_only, group_delay_s, lowpass,
                                    sosfilt_zi, zero_phase_lowpass)


@pytest.mark.parametrize('order', range(1, 13))
def test_the_design_is_scipys_butter(order):
    """The numpy design equals scipy.signal's (independent code: its zpk2sos pairing) at every
    order, across the band, at sample rates from 100 Hz to 48 kHz: the sections, their order
    and the zero at 0 of an odd order where scipy puts it."""
    rng = np.random.default_rng(100 + order)
    for _ in range(60):
        fs = float(rng.choice([100.0, 500.0, 1000.0, 2000.0, 48000.0]))
        fc = float(rng.uniform(1e-4, 0.4999)) * fs
        ref = sps.butter(order, fc, output='sos', fs=fs)
        mine = butter_sos(order, fc, fs)
        assert mine.shape == ref.shape
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize('order', [1, 2, 3, 4, 7, 12])
def test_steady_state_and_group_delay_are_scipys(order):
    """sosfilt_zi and the group delay equal scipy's over the cutoffs a user sets (0.2 % to
    45 % of the sample rate), wherever scipy's own group delay does not warn of a
    near-singular denominator (its polynomial product loses digits there; ours does not form
    it): most points."""
    rng = np.random.default_rng(200 + order)
    compared = 0
    for _ in range(40):
        fs = float(rng.choice([100.0, 500.0, 1000.0, 2000.0]))
        fc = float(rng.uniform(0.002, 0.45)) * fs
        sos = sps.butter(order, fc, output='sos', fs=fs)
        zi = sps.sosfilt_zi(sos)
        np.testing.assert_allclose(sosfilt_zi(sos), zi, rtol=0, atol=1e-10 * np.abs(zi).max())
        for f in (0.0, 0.5 * fc, fc):
            w = 2 * np.pi * max(f, 1e-9 * fs) / fs
            with warnings.catch_warnings():
                warnings.simplefilter('error')
                try:
                    ref = sum(sps.group_delay((s[:3], s[3:]), w=[w])[1][0] for s in sos) / fs
                except UserWarning:
                    continue
            assert group_delay_s(sos, fs, f) == pytest.approx(ref, rel=1e-10)
            compared += 1
    assert compared >= 100, compared



@pytest.mark.parametrize('long_chunks', [0.1, 0.0, 1.0])
@pytest.mark.parametrize('order', [1, 2, 4, 7])
def test_random_chunks_equal_sosfilt(order, long_chunks):
    """Chunks of any size (short ones by the per-sample loop, long ones by sosfilt, mixed)
    give sosfilt's output over the whole signal."""
    rng = np.random.default_rng(order)
    design = design_lowpass(20.0, 500.0, order)
    x = 0.4 + np.sin(2 * np.pi * 3 * np.arange(20_000) / 500.0) + 0.2 * rng.standard_normal(20_000)
    ref = sps.sosfilt(design.sos, x, zi=sps.sosfilt_zi(design.sos) * x[0])[0]
    f = StreamingLowPass(design)
    out, i = [], 0
    while i < x.size:
        n = int(rng.integers(0, SHORT_CHUNK)) if rng.random() >= long_chunks \
            else int(rng.integers(SHORT_CHUNK, 3000))
        out.append(f.process(x[i:i + n]))
        i += n
    y = np.concatenate(out)
    assert y.shape == x.shape
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lowpass(x, design), ref, rtol=0, atol=1e-12)


def test_steady_state_start_constant_stays_constant():
    f = StreamingLowPass(design_lowpass(5.0, 1000.0, 4))
    y = f.process(np.full(1000, 1.25))
    np.testing.assert_allclose(y, 1.25, atol=1e-12)


def test_dc_gain_and_cutoff_attenuation():
    fs, fc = 1000.0, 10.0
    d = design_lowpass(fc, fs, 4)
    w, h = sps.sosfreqz(d.sos, worN=[1e-6, fc], fs=fs)
    assert abs(abs(h[0]) - 1.0) < 1e-9
    assert abs(20 * np.log10(abs(h[1])) + 3.0103) < 0.01


def test_group_delay_matches_measured_shift():
    fs = 1000.0
    d = design_lowpass(30.0, fs, 4)
    t = np.arange(20_000) / fs
    x = np.sin(2 * np.pi * 0.5 * t)
    y = lowpass(x, d)
    # Slow sine: the output is the input delayed by the group delay (within 1 sample).
    lags = np.arange(0, 100)
    err = [np.abs(y[5000 + k:15000 + k] - x[5000:15000]).max() for k in lags]
    assert abs(lags[int(np.argmin(err))] / fs - d.group_delay_s) <= 1.0 / fs


@pytest.mark.parametrize('cutoff', [250.0, 300.0, 0.0, -1.0, float('nan')])
def test_cutoff_at_or_above_nyquist_rejected(cutoff):
    with pytest.raises(FilterDesignError, match='cutoff_hz'):
        design_lowpass(cutoff, 500.0, 4)


@pytest.mark.parametrize('order', [0, 13, 2.5])
def test_bad_order_rejected(order):
    with pytest.raises(FilterDesignError, match='order'):
        design_lowpass(10.0, 500.0, order)


def test_nan_rejected_without_touching_state():
    f = StreamingLowPass(design_lowpass(10.0, 500.0, 2))
    f.process([1.0, 2.0, 3.0])
    before = f.state.copy()
    with pytest.raises(NonFiniteSampleError, match='sample 4 is nan'):
        f.process([4.0, np.nan])
    np.testing.assert_array_equal(f.state, before)


def test_finite_only_skips_and_counts():
    (t, x), n = finite_only([0, 1, 2, 3], [1.0, np.nan, 3.0, np.inf])
    assert n == 2
    np.testing.assert_array_equal(t, [0, 2])
    np.testing.assert_array_equal(x, [1.0, 3.0])


def test_zero_phase_has_no_lag_and_rejects_short():
    fs = 500.0
    d = design_lowpass(20.0, fs, 4)
    t = np.arange(5000) / fs
    x = np.sin(2 * np.pi * 2 * t)
    y = zero_phase_lowpass(x, d)
    np.testing.assert_allclose(y[500:-500], x[500:-500], atol=1e-3)
    with pytest.raises(EmptySignalError, match='too short'):
        zero_phase_lowpass(x[:10], d)
    with pytest.raises(EmptySignalError, match='empty'):
        lowpass([], d)
