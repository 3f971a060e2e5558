"""The per-sample low-pass (driver_node's) equals the chunked StreamingLowPass (analysis')."""

from __future__ import annotations

import numpy as np
import pytest

from batwing_common.filters import SampleLowPass, StreamingLowPass, design_lowpass


@pytest.mark.parametrize('order,cutoff_hz,rate_hz', [(4, 20.0, 500.0), (1, 5.0, 2000.0),
                                                     (7, 100.0, 1000.0)])
def test_per_sample_output_equals_the_streaming_filter(order, cutoff_hz, rate_hz):
    rng = np.random.default_rng(5)
    t = np.arange(3000) / rate_hz
    up = 0.8 + 0.5 * np.sin(2 * np.pi * 2.5 * t) + 0.05 * rng.standard_normal(t.size)
    down = -0.2 + 0.3 * np.cos(2 * np.pi * 5.0 * t) + 0.05 * rng.standard_normal(t.size)
    design = design_lowpass(cutoff_hz, rate_hz, order)
    ref_up = StreamingLowPass(design).process(up)
    ref_down = StreamingLowPass(design).process(down)
    lp = SampleLowPass(design, channels=2)
    got = np.array([lp.step((a, b)) for a, b in zip(up, down)])
    assert np.max(np.abs(got[:, 0] - ref_up)) < 1e-12
    assert np.max(np.abs(got[:, 1] - ref_down)) < 1e-12
    # Starts at steady state: a constant input comes out unchanged from the first sample.
    flat = SampleLowPass(design, channels=1)
    assert [flat.step((0.7,))[0] for _ in range(5)] == pytest.approx([0.7] * 5, abs=1e-12)


def test_channel_count_is_checked():
    lp = SampleLowPass(design_lowpass(20.0, 500.0, 2), channels=2)
    with pytest.raises(ValueError, match='expected 2 channels'):
        lp.step((1.0,))
