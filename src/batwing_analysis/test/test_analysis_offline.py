"""Offline analysis of bags written here with rosbags: figures, same peaks, bad input."""

import json
import math

import numpy as np
import pytest
from scipy import signal as sps

from batwing_analysis.bagio import read_bag
from batwing_analysis.errors import (BagNotFoundError, EmptySignalError, MissingTopicError,
                                     TruncatedBagError)
from batwing_common.filters import design_lowpass, lowpass
from batwing_analysis.offline import main
from batwing_analysis.peaks import select_dominant
from batwing_analysis.pipeline import AnalysisConfig
from batwing_analysis.synthetic import flap_command_rows, settling_currents, write_currents_bag
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, SIM_JOINT_STATES, \
    SIM_MOTOR_CURRENTS, SIM_TIP, full


@pytest.fixture(scope='module')
def streams():
    return {'rig': settling_currents(12.0, lag_s=0.03, gain=1.1, seed=1),
            'twin': settling_currents(12.0, seed=2, noise_a=0.0)}


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_roundtrip(tmp_path, streams, storage):
    bag = write_currents_bag(tmp_path / 'run', streams, storage)
    data = read_bag(bag)
    assert data.storage == storage
    assert set(data.currents) == {'rig', 'twin'}
    np.testing.assert_array_equal(data.currents['rig'].upstroke, streams['rig']['upstroke'])
    np.testing.assert_allclose(data.currents['twin'].t, streams['twin']['t'], atol=1e-9)


@pytest.mark.slow
def test_cli_writes_figures_and_json_with_scipy_peaks(tmp_path, streams):
    bag = write_currents_bag(tmp_path / 'run', streams)
    out = tmp_path / 'out'
    assert main([str(bag), '--out', str(out)]) == 0
    doc = json.loads((out / 'analysis.json').read_text())
    assert {'lowpass_timeseries.png', 'return_map.png', 'rig_vs_twin.png', 'settling.png',
            'peak_envelope.png'} <= set(doc['figures'])
    for f in doc['figures']:
        assert (out / f).stat().st_size > 10_000
    cfg = AnalysisConfig()
    d = design_lowpass(cfg.cutoff_hz, cfg.sample_rate_hz, cfg.filter_order)
    for name, s in doc['signals'].items():
        source, motor = name.split('/')
        y = lowpass(streams[source][motor], d)
        wlen = int(round(cfg.peak_window_s * cfg.sample_rate_hz))
        ref, props = sps.find_peaks(y, prominence=cfg.current_prominence_a, wlen=wlen)
        ref = ref[select_dominant(ref, props['prominences'], wlen // 2,
                                  cfg.relative_prominence)]
        expect = streams[source]['t'][ref] - d.group_delay_s
        np.testing.assert_allclose(s['peaks']['time_s'], expect, atol=1e-9)
        fig = s['figures']
        assert fig['peak_count'] == ref.size >= 20
        assert abs(fig['mean_cycle_frequency_hz'] - 2.0) < 0.02
        assert fig['settled']
        assert fig['first_half_spread'] > fig['second_half_spread']
    # The synthetic cycle amplitude decays as exp(-t / 1.5 s): at 2 Hz the map contracts by
    # exp(-0.5 / 1.5) per cycle, which the fixed-point slope must recover (noise-free twin).
    for motor in ('upstroke', 'downstroke'):
        slope = doc['signals'][f'twin/{motor}']['figures']['fixed_point_slope']
        assert abs(slope - np.exp(-0.5 / 1.5)) < 0.03, (motor, slope)
    up = doc['comparison']['upstroke']
    assert up['cycles'] >= 15
    assert abs(up['phase_lag_s_mean'] - 0.03) < 0.004
    assert abs(up['amplitude_ratio_mean'] - 1.1) < 0.05


def test_only_twin_is_analysed_and_rig_reported_missing(tmp_path, streams, capsys):
    bag = write_currents_bag(tmp_path / 'twin_only', {'twin': streams['twin']})
    assert main([str(bag), '--out', str(tmp_path / 'o'), '--no-figures']) == 0
    assert "bag has no /batwing/motor_currents" in capsys.readouterr().err


def _one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('batwing-analyze: error: ')
    return err[0]


def test_bag_without_current_topics(tmp_path, capsys):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'other', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
        w.write(c, 1, store.serialize_cdr(store.types['std_msgs/msg/String'](data='x'),
                                          'std_msgs/msg/String'))
    with pytest.raises(MissingTopicError, match=r"lacks the topics.*motor_currents.*chatter"):
        read_bag(tmp_path / 'other')
    assert main([str(tmp_path / 'other')]) == 1
    assert full(SIM_MOTOR_CURRENTS) in _one_error_line(capsys)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_bag(tmp_path, streams, storage, capsys):
    bag = write_currents_bag(tmp_path / 'cut', streams, storage)
    f = next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))
    raw = f.read_bytes()
    f.write_bytes(raw[:len(raw) // 2])
    with pytest.raises(TruncatedBagError, match='cut'):
        read_bag(bag)
    assert main([str(bag)]) == 1
    assert 'truncated or corrupt' in _one_error_line(capsys)


def test_unclosed_bag_without_metadata(tmp_path, streams):
    bag = write_currents_bag(tmp_path / 'killed', streams)
    (bag / 'metadata.yaml').unlink()
    with pytest.raises(TruncatedBagError, match='no metadata.yaml'):
        read_bag(bag)


def test_missing_path(tmp_path, capsys):
    with pytest.raises(BagNotFoundError, match='does not exist'):
        read_bag(tmp_path / 'nope')
    assert main([str(tmp_path / 'nope')]) == 1
    assert 'does not exist' in _one_error_line(capsys)


def test_cutoff_above_nyquist_cli(tmp_path, streams, capsys):
    bag = write_currents_bag(tmp_path / 'run', {'twin': streams['twin']})
    assert main([str(bag), '--cutoff-hz', '300', '--no-figures']) == 1
    assert 'cutoff_hz 300.0 must be in (0, 250.0)' in _one_error_line(capsys)


@pytest.mark.slow
def test_nan_samples_skipped_and_counted(tmp_path, streams):
    twin = {k: v.copy() for k, v in streams['twin'].items()}
    twin['upstroke'][[100, 2000, 2001]] = np.nan
    bag = write_currents_bag(tmp_path / 'nan', {'twin': twin})
    out = tmp_path / 'o'
    assert main([str(bag), '--out', str(out), '--no-figures']) == 0
    doc = json.loads((out / 'analysis.json').read_text())
    s = doc['signals']['twin/upstroke']
    assert s['nan_skipped'] == 3
    assert s['figures']['peak_count'] >= 20


def test_empty_signal(tmp_path, streams, capsys):
    twin = {k: v.copy() for k, v in streams['twin'].items()}
    twin['downstroke'][:] = np.nan
    bag = write_currents_bag(tmp_path / 'empty', {'twin': twin})
    with pytest.raises(EmptySignalError, match="'twin/downstroke' has no finite samples"):
        from batwing_analysis.offline import analyze
        analyze(read_bag(bag), AnalysisConfig())
    assert main([str(bag), '--no-figures']) == 1
    _one_error_line(capsys)


def _joint_and_tip_rows(t, q2):
    from batwing_analysis.bagio import typestore
    store = typestore()
    T = store.types
    js, tip = [], []
    for ti, qi in zip(t, q2):
        ns = int(round(ti * 1e9))
        hdr = T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
            frame_id='batwing_base')
        m = T['sensor_msgs/msg/JointState'](
            header=hdr, name=['q1', 'q2'], position=np.array([0.0, qi]),
            velocity=np.zeros(2), effort=np.zeros(0))
        js.append((ns, store.serialize_cdr(m, 'sensor_msgs/msg/JointState')))
        p = T['geometry_msgs/msg/PointStamped'](
            header=hdr, point=T['geometry_msgs/msg/Point'](x=0.0, y=np.cos(qi), z=np.sin(2 * qi)))
        tip.append((ns, store.serialize_cdr(p, 'geometry_msgs/msg/PointStamped')))
    return js, tip


@pytest.mark.slow
def test_joint_angle_poincare_section_and_tip_path(tmp_path, streams):
    t = streams['twin']['t']
    q2 = 0.4 + 0.3 * np.sin(2 * np.pi * 2.0 * (t - t[0]))
    js, tip = _joint_and_tip_rows(t, q2)
    bag = write_currents_bag(
        tmp_path / 'twin', {'twin': streams['twin']},
        extra={full(SIM_JOINT_STATES): js, full(SIM_TIP): tip},
        extra_types={full(SIM_JOINT_STATES): 'sensor_msgs/msg/JointState',
                     full(SIM_TIP): 'geometry_msgs/msg/PointStamped'})
    out = tmp_path / 'o'
    assert main([str(bag), '--out', str(out), '--joints', 'q2']) == 0
    doc = json.loads((out / 'analysis.json').read_text())
    assert 'tip_path.png' in doc['figures']
    q = doc['signals']['twin/q2']
    assert q['unit'] == 'rad'
    # a pure sine: every peak at 0.7 rad (the low-pass passes 2 Hz at unit gain), one per cycle
    np.testing.assert_allclose(q['peaks']['value'][2:], 0.7, atol=2e-3)
    assert abs(q['figures']['mean_cycle_frequency_hz'] - 2.0) < 0.01
    assert main([str(bag), '--out', str(out), '--joints', 'q9', '--no-figures']) == 1


def _string_bag(path, topic, storage='mcap'):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        c = w.add_connection(topic, 'std_msgs/msg/String', typestore=store)
        w.write(c, 1, store.serialize_cdr(store.types['std_msgs/msg/String'](data='x'),
                                          'std_msgs/msg/String'))
    return path


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('topic', [full(MOTOR_CURRENTS), full(SIM_JOINT_STATES)])
def test_topic_of_another_type_is_one_line_naming_both_types(tmp_path, streams, capsys,
                                                             storage, topic):
    """Issue 10 item 9: a topic the analysis reads, recorded with another type."""
    if topic == full(MOTOR_CURRENTS):
        bag = _string_bag(tmp_path / 'wrong', topic, storage)
    else:   # a good current stream beside it
        from batwing_analysis.bagio import typestore
        store = typestore()
        raw = store.serialize_cdr(store.types['std_msgs/msg/String'](data='x'),
                                  'std_msgs/msg/String')
        bag = write_currents_bag(tmp_path / 'wrong', {'twin': streams['twin']}, storage,
                                 extra={topic: [(1, raw)]},
                                 extra_types={topic: 'std_msgs/msg/String'})
    assert main([str(bag), '--no-figures']) == 1
    line = _one_error_line(capsys)
    assert topic in line and 'std_msgs/msg/String' in line, line
    expected = ('batwing_msgs/msg/MotorCurrents' if 'motor' in topic
                else 'sensor_msgs/msg/JointState')
    assert expected in line, line


@pytest.mark.parametrize('case', ['directory', 'plain_file', 'storage_file', 'bad_yaml',
                                  'bad_metadata', 'junk_storage'])
def test_bad_bag_paths_are_one_line(tmp_path, streams, capsys, case):
    if case == 'directory':
        path = tmp_path / 'notabag'
        path.mkdir()
        (path / 'notes.txt').write_text('hello')
        want = 'not a rosbag2 bag'
    elif case == 'plain_file':
        path = tmp_path / 'notes.txt'
        path.write_text('hello')
        want = 'not a rosbag2 bag directory'
    elif case == 'storage_file':
        bag = write_currents_bag(tmp_path / 'run', {'twin': streams['twin']})
        path = next(bag.glob('*.mcap'))
        want = 'pass the bag directory'
    elif case in ('bad_yaml', 'bad_metadata'):
        path = tmp_path / case
        path.mkdir()
        (path / 'metadata.yaml').write_text(': : [\n' if case == 'bad_yaml' else 'a: 1\n')
        want = 'cannot be opened'
    else:
        path = write_currents_bag(tmp_path / 'run', {'twin': streams['twin']})
        next(path.glob('*.mcap')).write_bytes(b'not an mcap file at all' * 10)
        want = 'truncated or corrupt'
    assert main([str(path), '--no-figures']) == 1
    line = _one_error_line(capsys)
    assert want in line and str(path) in line, line


def test_output_path_that_is_a_file_is_one_line(tmp_path, streams, capsys):
    bag = write_currents_bag(tmp_path / 'run', {'twin': streams['twin']})
    out = tmp_path / 'taken'
    out.write_text('x')
    assert main([str(bag), '--out', str(out), '--no-figures']) == 1
    assert str(out) in _one_error_line(capsys)


def test_envelope_is_min_and_max_per_column_and_steps_from_commands():
    from batwing_analysis.report import envelope, frequency_steps
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 3600.0, 20000))
    x = np.sin(2 * np.pi * 3.5 * t) + 0.1 * rng.standard_normal(t.size)
    x[::97] = np.nan
    tc, lo, hi = envelope(t, x, bins=200)
    assert tc.size == lo.size == hi.size == 200
    ok = np.isfinite(x)
    edges = np.linspace(t[ok][0], t[ok][-1], 201)
    for k in (0, 57, 199):
        sel = ok & (t >= edges[k]) & ((t < edges[k + 1]) if k < 199 else (t <= edges[k + 1]))
        assert lo[k] == x[sel].min() and hi[k] == x[sel].max()
    cmds = [(3.0, True, 3.0), (1.0, True, 2.0), (2.0, True, 2.0), (4.0, False, 3.0)]
    assert frequency_steps(cmds, 0.0) == [(1.0, 2.0), (3.0, 3.0), (4.0, 0.0)]
    (t0, f0), = frequency_steps([], 5.0)
    assert t0 == 5.0 and np.isnan(f0)


@pytest.mark.slow
def test_saturated_rig_at_equal_crank_angle_and_commanded_against_reached(tmp_path, capsys):
    """A rig whose crank turns at 3.38 Hz when 3.5 Hz is commanded, the twin at 3.5 Hz, both
    reporting their crank phase: every compared cycle at equal crank angle gives the closed
    form of the two waveforms (the time lag saws through the cycle), and the frequency step
    is reported not reached."""
    t = 100.0 + np.arange(int(20 * 500.0)) / 500.0
    th_t = 2 * np.pi * 3.5 * (t - 100.0)
    th_r = 2 * np.pi * 3.38 * (t - 100.0) + 1.0
    a, b, a2, b2, d = 0.4, 0.2, 0.45, 0.25, 0.3      # the rig's hump d later in the stroke

    def currents(th, a, b, d):     # upstroke hump mid-upstroke, downstroke mid-downstroke
        return {'upstroke': a + b * np.cos(th - np.pi / 2 - d),
                'downstroke': a + b * np.cos(th - 3 * np.pi / 2 - d)}
    streams = {'twin': {'t': t, 'phase': np.mod(th_t, 2 * np.pi), **currents(th_t, a, b, 0)},
               'rig': {'t': t, 'phase': np.mod(th_r, 2 * np.pi), **currents(th_r, a2, b2, d)}}
    cmds = flap_command_rows([(100.0, 3.5, 0.0), (101.0, 3.5, 0.0), (102.0, 3.5, 0.0)])
    bag = write_currents_bag(tmp_path / 'sat', streams, extra={full(FLAP_COMMAND): cmds},
                             extra_types={full(FLAP_COMMAND):
                                          'batwing_msgs/msg/FlapCommand'})
    out = tmp_path / 'out'
    assert main([str(bag), '--out', str(out), '--no-figures']) == 0
    printed = capsys.readouterr().out
    doc = json.loads((out / 'analysis.json').read_text())
    rms = math.sqrt((a2 - a) ** 2 + (b * b + b2 * b2 - 2 * b * b2 * math.cos(d)) / 2)
    for motor in ('upstroke', 'downstroke'):
        cmp = doc['comparison'][motor]
        assert cmp['cycles'] >= 30
        assert cmp['waveform_basis_cycles'] == {'crank_angle': cmp['cycles']}
        lags = [c['phase_lag_s'] for c in cmp['per_cycle']]
        assert max(lags) - min(lags) > 0.1        # in time the two drift apart
        for c in cmp['per_cycle']:
            assert c['rms_difference_a'] == pytest.approx(rms, rel=5e-3)
            assert c['correlation'] == pytest.approx(math.cos(d), abs=5e-3)
        assert cmp['rms_difference_a_mean'] == pytest.approx(rms, rel=5e-3)
    (step,) = doc['frequency_steps']
    assert step['commanded_hz'] == 3.5 and step['reached'] is False
    assert step['reached_hz'] == pytest.approx(3.38, rel=1e-6)
    assert step['twin_hz'] == pytest.approx(3.5, rel=1e-6)
    assert step['settled_from_s'] == pytest.approx(1.0)
    assert 'frequency steps (commanded -> rig reached / twin): 3.5 -> 3.38 / 3.5 Hz' in printed
    assert 'the rig did not reach the commanded frequency' in printed


def test_rig_against_twin_is_drawn_on_one_time_axis():
    """The figure's two streams share one time axis: a twin that stops 0.5 s before the rig is
    drawn at its true timing, so identical waveforms lie on each other (they used to be drawn
    each from its own window start: a false shift of the stop's difference)."""
    import numpy as np

    from batwing_analysis.report import common_window
    from batwing_analysis.result import Series
    t_rig = np.arange(0.0, 10.0, 0.002)
    t_twin = t_rig[t_rig <= 9.5]
    wave = lambda t: np.sin(2 * np.pi * 3.38 * t)  # noqa: E731
    series = [Series(t, wave(t), wave(t), wave(t)) for t in (t_rig, t_twin)]
    (xr, yr), (xt, yt) = common_window(series, 1.0)
    np.testing.assert_allclose(xr, xt)
    np.testing.assert_allclose(yr, yt)
    assert xr[0] == 0.0 and abs(xr[-1] - 1.0) < 1e-9
