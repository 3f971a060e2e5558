"""batwing_sim.timing_trace: the rows, their file, and the summary against values built here
(a latency split known by construction, slow samples bunched at 10 Hz or spread at random)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from batwing_sim.timing_trace import SampleTrace, bunching, main, summarize

T0 = 1_700_000_000_000_000_000


def _trace(n=5000, rate_hz=500.0, slow_at=None, seed=3):
    """n samples at rate_hz: waits 100 us, works 300 us of which 250 us CPU (a step of 120 us
    wall, 100 us CPU, then the publishes); the samples listed in ``slow_at`` (indices) wait
    2 ms instead."""
    rng = np.random.default_rng(seed)
    tr = SampleTrace(capacity=n)
    slow = set() if slow_at is None else set(slow_at)
    for k in range(n):
        received = T0 + int(k * 1e9 / rate_hz) + int(rng.integers(0, 1000))
        wait = 2_000_000 if k in slow else 100_000
        taken = received + wait
        tr.add(received, taken, taken + 120_000, taken + 300_000, 250_000, 100_000)
    return tr


def test_the_parts_of_the_latency_are_what_was_built():
    s = summarize(_trace().array(), skip_s=0.0)
    assert s['samples'] == 5000
    assert s['latency']['p50_us'] == pytest.approx(400.0)
    assert s['wait_for_thread']['p99_us'] == pytest.approx(100.0)
    assert s['cpu']['p50_us'] == pytest.approx(250.0)
    assert s['off_cpu']['p50_us'] == pytest.approx(50.0)
    assert s['step']['p50_us'] == pytest.approx(120.0)
    assert s['step_cpu']['p99_us'] == pytest.approx(100.0)
    assert s['publish']['p50_us'] == pytest.approx(180.0)
    assert s['publish_cpu']['p50_us'] == pytest.approx(150.0)
    assert s['over_1ms_percent'] == 0.0


def test_slow_samples_bunched_at_10_hz_are_told_from_slow_samples_at_random():
    rate = 500.0
    bunched = [k for k in range(5000) if k % 50 == 7]          # once per 0.1 s, same phase
    rng = np.random.default_rng(11)
    spread = sorted(rng.choice(5000, size=len(bunched), replace=False).tolist())
    a = summarize(_trace(slow_at=bunched, rate_hz=rate).array(), skip_s=0.0, slow_quantile=0.97)
    b = summarize(_trace(slow_at=spread, rate_hz=rate).array(), skip_s=0.0, slow_quantile=0.97)
    assert a['slowest']['samples'] == len(bunched) == b['slowest']['samples']
    assert a['slowest']['mean_wait_us'] == pytest.approx(2000.0)
    assert a['slowest']['mean_step_cpu_us'] == pytest.approx(100.0)
    assert a['slowest']['mean_publish_cpu_us'] == pytest.approx(150.0)
    assert a['slowest']['bunching_r']['10_hz'] > 0.9
    assert b['slowest']['bunching_r']['10_hz'] < 5 * b['slowest']['bunching_r_at_random']
    assert a['over_1ms_percent'] == pytest.approx(100.0 * len(bunched) / 5000)


def test_bunching_of_even_and_single_phases():
    period = 100_000_000
    assert bunching(np.arange(10) * period + 123, 10.0) == pytest.approx(1.0)
    assert bunching(np.arange(10) * period // 10, 10.0) == pytest.approx(0.0, abs=1e-9)
    assert bunching(np.array([], dtype=np.int64), 10.0) == 0.0


def test_a_full_trace_counts_what_it_does_not_keep_and_the_file_round_trips(tmp_path, capsys):
    tr = _trace(n=10)
    for _ in range(3):
        tr.add(T0, T0, T0, T0, 0, 0)
    assert tr.n == 10 and tr.dropped == 3
    path = tr.save(str(tmp_path / 'trace'))
    assert path.endswith('trace.npy')
    assert np.array_equal(np.load(path), tr.array())
    assert main([path]) == 0
    assert json.loads(capsys.readouterr().out)['samples'] == 0     # all inside the first 1 s


def test_a_file_that_is_not_a_trace_is_refused_with_why(tmp_path, capsys):
    bad = tmp_path / 'bad.npy'
    np.save(bad, np.zeros((4, 4)))      # a trace of the four fields before the step's split
    assert main([str(bad)]) == 1
    assert 'rows of 6 fields' in capsys.readouterr().err
    assert main([str(tmp_path / 'missing.npy')]) == 1
    assert main([]) == 2
    empty = summarize(np.zeros((0, 6), dtype=np.int64))
    assert empty['samples'] == 0 and empty['latency'] == {} and 'slowest' not in empty
