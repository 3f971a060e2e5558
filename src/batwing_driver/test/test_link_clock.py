"""Device clock mapping: offset and drift recovered under one-sided delay, 32-bit wrap, resets."""

from __future__ import annotations

import random

import pytest

from batwing_driver.clock import DEVICE_US_MODULUS, DeviceClock, DeviceClockUnwrapper


def _simulate(clock: DeviceClock, seconds: float, rate_hz: float, drift: float,
              offset_s: float, start_us: int = 0, seed: int = 3, spikes: float = 0.02):
    """Feed a device whose crystal runs (1 + drift) fast; return (errors [s], arrivals)."""
    rng = random.Random(seed)
    errors = []
    late = []
    n = int(seconds * rate_hz)
    for k in range(n):
        host_true = offset_s + k / rate_hz                   # when the sample was taken
        device_us = (start_us + int(round(k / rate_hz * (1.0 + drift) * 1e6))) \
            % DEVICE_US_MODULUS
        delay = 150e-6 + rng.expovariate(1.0 / 300e-6)      # USB + scheduler: never < 0
        if rng.random() < spikes:
            delay += rng.uniform(5e-3, 40e-3)                # a stalled reader
        rx = host_true + delay
        mapped, _ = clock.observe(device_us, rx)
        errors.append(mapped - host_true)
        late.append(mapped - rx)
    return errors, late


def _p99(values):
    s = sorted(abs(v) for v in values)
    return s[int(0.99 * (len(s) - 1))]


@pytest.mark.parametrize('drift_ppm', [0.0, 80.0, -250.0])
def test_offset_and_drift_are_recovered_despite_delays(drift_ppm):
    clock = DeviceClock()
    drift = drift_ppm * 1e-6
    errors, late = _simulate(clock, 60.0, 500.0, drift, offset_s=1.7e9)
    settled = errors[5 * 500:]
    # The mapping sits on the lower envelope: within the minimum delay (150 us) plus a little.
    assert _p99(settled) < 300e-6, _p99(settled)
    # A stamp never lies after the frame's arrival.
    assert max(late) <= 0.0
    # host seconds per device second = 1 / (1 + drift): the fit's slope has the opposite sign.
    est = clock.estimate().drift
    assert est == pytest.approx(1.0 / (1.0 + drift) - 1.0, abs=3e-6)


def test_mapping_is_continuous_across_the_32_bit_wrap():
    clock = DeviceClock()
    start = DEVICE_US_MODULUS - 10_000_000        # wraps 10 s in
    errors, _ = _simulate(clock, 20.0, 500.0, 30e-6, offset_s=1000.0, start_us=start,
                          spikes=0.0)
    assert clock.unwrapper.wraps == 1
    assert clock.step_backs == 0
    around_wrap = errors[9 * 500:11 * 500]
    assert _p99(around_wrap) < 300e-6


def test_a_device_reset_restarts_the_mapping():
    clock = DeviceClock()
    _simulate(clock, 5.0, 500.0, 0.0, offset_s=100.0, spikes=0.0)
    # The board restarts: its counter begins again near zero, 5 s of host time later.
    errors, _ = _simulate(clock, 5.0, 500.0, 0.0, offset_s=105.0, spikes=0.0, seed=4)
    assert clock.step_backs == 1
    assert _p99(errors[500:]) < 300e-6


def test_unwrapper_distinguishes_wrap_from_step_back():
    u = DeviceClockUnwrapper()
    assert u.unwrap(DEVICE_US_MODULUS - 5) == DEVICE_US_MODULUS - 5
    assert u.unwrap(3) == DEVICE_US_MODULUS + 3          # wrapped
    assert u.unwrap(10) == DEVICE_US_MODULUS + 10
    assert u.unwrap(5) is None                           # stepped back: not a wrap
    with pytest.raises(ValueError, match='outside'):
        u.unwrap(DEVICE_US_MODULUS)


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match='window_s'):
        DeviceClock(window_s=0.0)
    with pytest.raises(ValueError, match='history'):
        DeviceClock(history=1)


def _bursty_reads(seconds: float, rate_hz: float, drift: float, seed: int = 5):
    """A reader that wakes late (2 ms period, heavy-tailed latency up to 80 ms, like this
    loaded VM): each read returns every frame that arrived by then, all at one read time."""
    rng = random.Random(seed)
    n = int(seconds * rate_hz)
    arrivals = [k / rate_hz + 150e-6 + rng.expovariate(1.0 / 300e-6) for k in range(n)]
    for k in range(1, n):
        arrivals[k] = max(arrivals[k], arrivals[k - 1])   # a serial line keeps the order
    devices = [int(round(k / rate_hz * (1.0 + drift) * 1e6)) for k in range(n)]
    reads, k, t = [], 0, 0.0
    while k < n:
        t += 2e-3 + (rng.uniform(5e-3, 80e-3) if rng.random() < 0.05 else 0.0)
        burst = []
        while k < n and arrivals[k] <= t:
            burst.append(devices[k])
            k += 1
        if burst:
            reads.append((t, burst))
    return reads


@pytest.mark.parametrize('drift_ppm', [0.0, 300.0, -250.0])
def test_host_stamps_strictly_increase_when_frames_come_in_bursts(drift_ppm):
    """Frames read at once share a receive time: mapping each against that same time used to
    clamp them all to it (equal stamps). Host stamps must keep increasing with device time,
    and, given the link's arrival bounds within a burst, never lie after the read."""
    from batwing_driver import protocol as proto
    from batwing_driver.link import _burst_arrivals

    reads = _bursty_reads(20.0, 500.0, drift_ppm * 1e-6)
    assert max(len(b) for _, b in reads) >= 10           # there are real bursts
    same_rx, bounded = DeviceClock(), DeviceClock()
    stamps_same, stamps_bounded, late = [], [], []
    for t, burst in reads:
        frames = [proto.Sample(seq, d, 512, 512, 0.0, None) for seq, d in enumerate(burst)]
        for d, rx in zip(burst, _burst_arrivals(frames, t)):
            stamps_same.append(same_rx.observe(d, t)[0])
            host, _ = bounded.observe(d, rx)
            stamps_bounded.append(host)
            late.append(host - t)
    for stamps in (stamps_same, stamps_bounded):
        steps = [b - a for a, b in zip(stamps, stamps[1:])]
        assert min(steps) > 0.0
    assert max(late) <= 0.0
    # The rate is still followed: after 5 s the bounded mapping's steps average the 2 ms of
    # host time between samples (the device counts 2 ms * (1 + drift) for each).
    steps = [b - a for a, b in zip(stamps_bounded[2500:], stamps_bounded[2501:])]
    assert sum(steps) / len(steps) == pytest.approx(2e-3, rel=1e-4)
