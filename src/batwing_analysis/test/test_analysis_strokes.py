"""Peaks per stroke by flap phase, the stroboscopic section and period-k recognition."""

import math

import numpy as np
import pytest

from batwing_analysis.offline import default_params_file
from batwing_analysis.pipeline import AnalysisConfig, SignalAnalysis, SourceAnalysis
from batwing_analysis.return_map import recognise_period, return_map_figures
from batwing_analysis.strokes import PhaseTrack, stroke_index
from batwing_common.topics import SIM_MOTOR_CURRENTS, full

FS = 500.0


def _config() -> AnalysisConfig:
    return AnalysisConfig.from_params_file(default_params_file())


def _two_humps(f_hz: float, seconds: float, up_a: float = 1.47, down_a: float = 1.40,
               t0: float = 50.0):
    """A current with a hump of up_a in each upstroke (phase [0, pi)) and down_a in each
    downstroke, as the twin's downstroke motor has (issue 16), and its flap phase."""
    t = t0 + np.arange(int(seconds * FS)) / FS
    ph = 2 * np.pi * f_hz * (t - t0)
    s = np.sin(ph)
    x = np.where(s > 0, up_a * s ** 2, down_a * s ** 2) + 0.1
    return t, x, np.mod(ph, 2 * np.pi)


def test_stroke_index_halves_of_the_phase():
    assert stroke_index([0.0, 3.14, math.pi, 6.28, 2 * math.pi + 0.1, math.nan]).tolist() == \
        [0, 0, 1, 1, 0, -1]


def test_two_unequal_humps_give_one_cluster_per_stroke():
    cfg = _config()
    f = 3.5
    t, x, ph = _two_humps(f, 20.0)
    track = PhaseTrack(cfg.section_phase_rad)
    track.add(t, ph)
    sig = SignalAnalysis('rig/downstroke', 'A', cfg, track=track)
    sig.process(t, x)
    sig.flush()
    for stroke, hump in (('upstroke', 1.47), ('downstroke', 1.40)):
        fig = sig.figures(kind=stroke)
        assert fig.peak_count == pytest.approx(20.0 * f, abs=2)   # one per cycle
        assert fig.settled and fig.period == 1, fig
        assert fig.branch_spreads[0] < 0.01 * hump
        assert fig.mean == pytest.approx(hump + 0.1, abs=0.03)
        assert fig.cycle_frequency_hz == pytest.approx(f, rel=0.01)
        assert fig.mean_cycle_frequency_hz == pytest.approx(f, rel=0.01)
    assert sig.primary_kind() == 'downstroke'
    assert sig.histories[''].count == 0        # no peak of unknown phase

    # Without the phase both humps pass the dominance rule (ratio 0.95 > 0.6): the peaks
    # alternate between two clusters, which is reported as a period-2 orbit of the peaks at
    # twice the flap frequency, not as "not settled".
    blind = SignalAnalysis('rig/downstroke', 'A', cfg)
    blind.process(t, x)
    blind.flush()
    fig = blind.figures()
    assert blind.primary_kind() == ''
    assert fig.period == 2 and fig.settled
    assert fig.mean_cycle_frequency_hz == pytest.approx(2 * f, rel=0.01)
    assert sorted(fig.branch_means) == pytest.approx([1.50, 1.57], abs=0.03)


@pytest.fixture(scope='module', params=[1.5, 2.5, 3.5])
def twin_run(request):
    """The twin's own currents and q2 from rest, a 1 s ramp to f, sampled as sim_node does."""
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    f = request.param
    seconds = {1.5: 18.0, 2.5: 12.0, 3.5: 10.0}[f]
    tw = Twin(load_params())
    tw.command(True, f, 1.0, 0.0)
    n = int(seconds * FS)
    out = np.empty((n, 5))
    for k in range(1, n + 1):
        s = tw.advance_to(k / FS)
        out[k - 1] = (s.time_s, s.upstroke_current_a, s.downstroke_current_a,
                      s.phase_rad if s.running else math.nan, s.q[1])
    return f, out


def test_twin_currents_one_cluster_per_stroke_at_the_flap_frequency(twin_run):
    f, a = twin_run
    cfg = _config()
    t = a[:, 0]
    src = SourceAnalysis('twin', cfg)
    src.process(t, np.arange(t.size), a[:, 1], a[:, 2], a[:, 3])
    steady_cycles = (t[-1] - 3.0) * f           # after the ramp and the transient
    for motor, sig in src.signals.items():
        sig.flush()
        assert sig.histories[''].count == 0, motor
        # the settling band of every map of a signal: 2 % of its largest stroke peaks
        band = cfg.settle_spread_rel * max(abs(sig.figures(kind=k).mean)
                                           for k in ('upstroke', 'downstroke'))
        for kind in ('upstroke', 'downstroke', 'section'):
            h = sig.histories[kind]
            fig = sig.figures(kind=kind)
            assert fig is not None, (motor, kind)
            late = np.count_nonzero(h.times_s > 3.0)
            assert abs(late - steady_cycles) <= 1.5, (motor, kind, late, steady_cycles)
            assert fig.settled and fig.period == 1, (f, motor, kind, fig)
            assert fig.branch_spreads[0] < band, (motor, kind)
            assert fig.cycle_frequency_hz == pytest.approx(f, rel=0.01), (motor, kind)
            assert fig.mean_cycle_frequency_hz == pytest.approx(f, rel=0.01), (motor, kind)
    # the twin's joint angle through the section of the twin's phase
    q2 = SignalAnalysis('twin/q2', 'rad', cfg, track=src.track)
    q2.process(t, a[:, 4])
    q2.flush()
    fig = q2.figures(kind='section')
    assert fig.settled and fig.period == 1
    assert fig.mean_cycle_frequency_hz == pytest.approx(f, rel=0.01)


def test_chunked_equals_whole_with_phase(twin_run):
    """The live node feeds batches, batwing-analyze the whole record: the same points."""
    f, a = twin_run
    cfg = _config()
    t = a[:, 0]
    whole = SourceAnalysis('twin', cfg)
    whole.process(t, np.arange(t.size), a[:, 1], a[:, 2], a[:, 3])
    live = SourceAnalysis('twin', cfg)
    got: dict[tuple[str, str], list[np.ndarray]] = {}
    rng = np.random.default_rng(1)
    i = 0
    while i < t.size:
        j = min(t.size, i + int(rng.integers(1, 40)))
        out = live.process(t[i:j], np.arange(i, j), a[i:j, 1], a[i:j, 2], a[i:j, 3])
        for motor, (_, new) in out.items():
            for kind, (tk, _) in new.items():
                got.setdefault((motor, kind), []).append(tk)
        i = j
    for motor, sig in whole.signals.items():
        sig.flush()
        for kind, h in sig.histories.items():
            lt = np.concatenate(got.get((motor, kind), [np.empty(0)]))
            assert lt.size >= h.count - 4, (motor, kind)   # the last half window live
            np.testing.assert_array_equal(lt, h.times_s[:lt.size])
            np.testing.assert_array_equal(live.signals[motor].histories[kind].values,
                                          h.values[:lt.size])


def test_section_samples_the_signal_at_the_phase():
    cfg = _config()
    f, phi0 = 1.0, 0.7
    t = 10.0 + np.arange(int(12 * FS)) / FS
    ph = 2 * np.pi * f * (t - 10.0)
    x = np.sin(ph + phi0)
    track = PhaseTrack(section_phase_rad=0.0)
    track.add(t, np.mod(ph, 2 * np.pi))
    sig = SignalAnalysis('twin/q3', 'rad', cfg, track=track)
    sig.process(t, x)
    sig.flush()
    h = sig.histories['section']
    assert h.count >= 10
    # crossings at whole cycles, the value that of the signal there (low-pass delay removed)
    np.testing.assert_allclose(np.mod(h.times_s - 10.0 + 1e-9, 1.0), 0.0, atol=1e-6)
    np.testing.assert_allclose(h.values[1:], math.sin(phi0), atol=0.01)


def test_unknown_phase_keeps_the_dominance_peaks():
    cfg = _config()
    t, x, ph = _two_humps(2.0, 10.0, 1.5, 0.5)
    half = t.size // 2
    ph[half:] = np.nan                       # phase lost half-way (stopped / crank unsensed)
    src = SourceAnalysis('rig', cfg)
    src.process(t, np.arange(t.size), x, x, ph)
    sig = src.signals['upstroke']
    sig.flush()
    assert sig.histories['upstroke'].count >= 8 and sig.histories['downstroke'].count >= 8
    late = sig.histories['']
    assert late.count >= 8 and np.all(late.times_s > t[half] - 0.1)
    assert np.all(late.values > 1.0)     # the dominance rule keeps the big hump only


def test_period_two_signal_reported_as_period_two():
    """A period-doubled wing: the upstroke hump alternates between two heights cycle by
    cycle. Each stroke's map has two branches, reported as period 2, each settled."""
    cfg = _config()
    f = 2.5
    t = np.arange(int(30 * FS)) / FS
    ph = 2 * np.pi * f * t
    cycle = np.floor(ph / (2 * np.pi))
    amp = np.where(cycle % 2 == 0, 1.2, 0.9)
    s = np.sin(ph)
    x = np.where(s > 0, amp * s ** 2, 0.5 * s ** 2)
    src = SourceAnalysis('twin', cfg)
    src.process(t, np.arange(t.size), x, x, np.mod(ph, 2 * np.pi))
    sig = src.signals['upstroke']
    sig.flush()
    fig = sig.figures(kind='upstroke')
    assert fig.period == 2 and fig.settled, fig
    assert sorted(fig.branch_means) == pytest.approx([0.9, 1.2], abs=0.02)
    assert max(fig.branch_spreads) < 0.005
    assert fig.cycle_frequency_hz == pytest.approx(f, rel=0.01)   # one peak per flap cycle
    down = sig.figures(kind='downstroke')
    assert down.period == 1 and down.settled


@pytest.mark.parametrize('k', [1, 2, 3, 4])
def test_period_k_sequences_and_branch_slopes(k):
    lam = 0.6
    n = np.arange(80)
    levels = np.array([1.0, 1.3, 0.8, 1.6])[:k]
    v = levels[n % k] + 0.2 * lam ** n
    fig = return_map_figures(n * 0.4, v, recent=50, settle_threshold=0.01)
    assert fig.period == k and fig.settled
    assert fig.branch_means == pytest.approx(tuple(levels), abs=1e-3)
    # the k-th iterate contracts each branch by lam ** k (independent of numbering)
    assert fig.branch_slopes == pytest.approx((lam ** k,) * k, rel=1e-6)


def test_no_period_without_a_cycle():
    rng = np.random.default_rng(0)
    v = 1.0 + 0.1 * rng.standard_normal(60)
    assert recognise_period(v, threshold=0.02) == 0
    fig = return_map_figures(np.arange(60.0), v, settle_threshold=0.02)
    assert not fig.settled and fig.period == 0 and fig.branch_spreads == ()


def test_record_longer_than_the_kept_phase_in_one_chunk_keeps_every_stroke():
    """batwing-analyze hands a whole record over at once: the phase of all of it is kept
    (live, the node keeps the last minute, which its lookups never reach behind)."""
    from pathlib import Path

    from batwing_analysis.bagio import BagData, CurrentSeries
    from batwing_analysis.offline import analyze
    t, x, ph = _two_humps(2.0, 90.0)
    nan = np.full(t.size, np.nan)
    data = BagData(path=Path('long'), storage='mcap', topics={}, currents={
        'twin': CurrentSeries(full(SIM_MOTOR_CURRENTS), t, np.arange(t.size), x, x,
                              nan, nan, 0.0, 0, ph)})
    signals = analyze(data, _config()).signals_doc()
    live = SourceAnalysis('twin', _config())        # live: the last 60 s of phase kept
    for i in range(0, t.size, 500):
        live.process(t[i:i + 500], np.arange(i, min(t.size, i + 500)), x[i:i + 500],
                     x[i:i + 500], ph[i:i + 500])
    for motor in ('upstroke', 'downstroke'):
        maps = signals[f'twin/{motor}']['maps']
        assert '' not in maps
        for stroke in ('upstroke', 'downstroke'):
            assert abs(len(maps[stroke]['peaks']['value']) - 180) <= 1, (motor, stroke)
            got = live.signals[motor].histories[stroke].values
            np.testing.assert_array_equal(got, maps[stroke]['peaks']['value'][:got.size])
        assert live.signals[motor].histories[''].count == 0


def test_joint_peaks_wait_for_a_phase_track_that_lags(twin_run):
    """Live, the twin's joint states may arrive ahead of the twin's currents (whose phase
    they use): their peaks wait for the track, and come out as the offline analysis has
    them, never as peaks of unknown phase."""
    f, a = twin_run
    cfg = _config()
    t, q2 = a[:, 0], a[:, 4]
    whole_track = PhaseTrack(cfg.section_phase_rad)
    whole_track.add(t, a[:, 3])
    whole = SignalAnalysis('twin/q2', 'rad', cfg, track=whole_track)
    whole.process(t, q2)
    whole.flush()
    track = PhaseTrack(cfg.section_phase_rad)
    live = SignalAnalysis('twin/q2', 'rad', cfg, track=track)
    lag = int(1.5 * FS)            # the currents (and their phase) 1.5 s behind the joints
    step = 50
    for i in range(0, t.size + lag, step):
        live.process(t[i:i + step], q2[i:i + step])
        j = i - lag
        if j + step > 0:
            track.add(t[max(0, j):j + step], a[max(0, j):j + step, 3])
    live.flush()
    assert live.histories[''].count == 0
    for kind in ('upstroke', 'downstroke', 'section'):
        np.testing.assert_array_equal(live.histories[kind].values, whole.histories[kind].values)
