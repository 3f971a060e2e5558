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


@pytest.mark.slow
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


# ---- issue #24 section 4: a stall of the link or of the rig process ------------------------
def _feed(clock, k0, k1, rate_hz, offset_s, rng, drift=0.0):
    """Samples k0..k1-1 of a device started at host time offset_s; (device_s, stamp) pairs."""
    out = []
    for k in range(k0, k1):
        host_true = offset_s + k / rate_hz
        device_us = int(round(k / rate_hz * (1.0 + drift) * 1e6)) % DEVICE_US_MODULUS
        rx = host_true + 150e-6 + rng.expovariate(1.0 / 300e-6)
        host, device_s = clock.observe(device_us, rx)
        out.append((device_s, host, host_true))
    return out


@pytest.mark.parametrize('stall_s', [1.0, 5.0])
def test_a_reconnection_of_the_same_device_keeps_the_stamps_true(stall_s):
    # Before: the link reset the mapping on every reconnection; the first samples after it were
    # stamped at their (late) arrival and the offset then swung back over ~1000 samples.
    rate, offset, rng = 500.0, 100.0, random.Random(5)
    clock = DeviceClock()
    before = _feed(clock, 0, 5000, rate, offset, rng, drift=40e-6)
    k_resume = 5000 + int(stall_s * rate)
    hello_device_us = int(round((k_resume - 0.5) / rate * (1 + 40e-6) * 1e6))
    assert clock.reconnect(hello_device_us, offset + (k_resume - 0.5) / rate + 0.4e-3)
    assert clock.resets == 0 and clock.continued == 1
    after = _feed(clock, k_resume, k_resume + 2000, rate, offset, rng, drift=40e-6)
    (d0, h0, _), (d1, h1, _) = before[-1], after[0]
    # the stamp step across the stall is the device's (within the fit's error)
    assert h1 - h0 == pytest.approx((d1 - d0) * (1 + 40e-6) ** -1, abs=2e-4)
    stamps = [h for _, h, _ in before + after]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert max(abs(h - true) for _, h, true in after) < 1e-3   # no swing of the offset


def test_a_reconnection_to_a_restarted_clock_starts_over_and_stays_monotonic():
    rate, rng = 500.0, random.Random(6)
    clock = DeviceClock()
    before = _feed(clock, 0, 2000, rate, 100.0, rng)
    # a board reset while away: its clock restarted near zero, 1 s later
    assert not clock.reconnect(1000, 100.0 + 2000 / rate + 1.0)
    assert clock.resets == 1 and clock.continued == 0
    after = _feed(clock, 0, 500, rate, 100.0 + 2000 / rate + 1.0, rng)
    stamps = [h for _, h, _ in before + after]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_a_device_far_from_the_mapping_on_reconnection_starts_over():
    rate, rng = 500.0, random.Random(7)
    clock = DeviceClock()
    before = _feed(clock, 0, 2000, rate, 100.0, rng)
    # another board, whose clock happens to be ahead of this one's by 30 s
    d_last = before[-1][0]
    assert not clock.reconnect(int((d_last + 31.0) * 1e6), 100.0 + 2000 / rate + 1.0)
    assert clock.resets == 1


def test_after_a_reset_the_first_stamp_is_not_before_the_last():
    clock = DeviceClock()
    h_last, _ = clock.observe(5_000_000, 10.0)
    clock.reset()
    # a frame whose receive time passed in is earlier than the last stamp (a burst bound)
    h, _ = clock.observe(0, 9.5)
    assert h > h_last
