"""analysis_node as a real process: the peaks it publishes live are the offline peaks of the
bag recorded meanwhile; NaN samples are skipped and counted; a bad cutoff exits 2.

The test publishes a synthetic settling current stream for the rig (flap phase unknown: peaks
by the dominance rule) and the twin (with its flap phase: peaks per stroke and the
stroboscopic section, also for the twin's joint q2), records the inputs (serialized exactly as
sent) and the node's ReturnMap messages (raw bytes as received) into a rosbag2 bag with
rosbags, then runs the installed ``batwing-analyze`` on that bag: one code path, the same
points in every map.
"""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import numpy as np
import pytest

from batwing_testing import INSTALL, Pacer, wait_until
from batwing_common.topics import ANALYSIS_RETURN_MAP, LOWPASS, MOTOR_CURRENTS, \
    SIM_JOINT_STATES, SIM_MOTOR_CURRENTS, full

pytestmark = pytest.mark.ros

RATE_HZ = 500.0
PARAMS = {'sample_rate_hz': RATE_HZ, 'cutoff_hz': 20.0, 'filter_order': 4,
          'current_prominence_a': 0.02, 'peak_window_s': 0.6, 'recent_peaks': 50,
          'lowpass_decimation': 10, 'joint_signals': 'q2'}
NAN_AT = (300, 301, 1500)   # rig upstroke samples made NaN


def _params_file(path):
    lines = ['/**/analysis_node:', '  ros__parameters:']   # any namespace (/batwing)
    lines += [f"    {k}: {v!r}".replace("'", '"') for k, v in PARAMS.items()]
    path.write_text('\n'.join(lines) + '\n')
    return path


def _diag_values(arr, source):
    for st in arr.status:
        if st.name == f'analysis_node: {source}':
            return {kv.key: kv.value for kv in st.values}
    return None


@pytest.mark.slow        # a recorded 6 s run through the live node and offline
def test_live_peaks_equal_offline_peaks_of_the_recorded_bag(start_node, rclpy_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer

    from batwing_analysis.bagio import typestore
    from batwing_analysis.synthetic import settling_currents
    from batwing_common.qos import SAMPLES, STATUS, with_depth
    from batwing_msgs.msg import MotorCurrents, ReturnMap
    from sensor_msgs.msg import JointState

    from batwing_analysis.pipeline import AnalysisConfig, SignalAnalysis

    params = _params_file(tmp_path / 'analysis.yaml')
    proc = start_node('batwing_analysis', 'analysis_node',
                      ros_args=('--params-file', str(params)))
    topics = {'rig': full(MOTOR_CURRENTS), 'twin': full(SIM_MOTOR_CURRENTS)}
    pubs = {s: rclpy_node.create_publisher(MotorCurrents, t, SAMPLES) for s, t in topics.items()}
    joint_pub = rclpy_node.create_publisher(JointState, full(SIM_JOINT_STATES), SAMPLES)
    lowpass: dict[str, list[MotorCurrents]] = {'rig': [], 'twin': []}
    lowpass_subs = [rclpy_node.create_subscription(MotorCurrents, full(LOWPASS[s]),
                                                   lowpass[s].append, SAMPLES)
                    for s in lowpass]
    maps: list[tuple[int, bytes]] = []
    diags: list[DiagnosticArray] = []
    clock = rclpy_node.get_clock()
    map_sub = rclpy_node.create_subscription(
        ReturnMap, full(ANALYSIS_RETURN_MAP),
        lambda raw: maps.append((clock.now().nanoseconds, raw)),
        with_depth(STATUS, 100), raw=True)
    rclpy_node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    executor = SingleThreadedExecutor(context=rclpy_node.context)
    executor.add_node(rclpy_node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        def matched():
            assert proc.alive(), proc.output()[-3000:]
            return (all(p.get_subscription_count() >= 1 for p in pubs.values())
                    and joint_pub.get_subscription_count() >= 1
                    and map_sub.get_publisher_count() >= 1
                    # volatile: a low-pass sample published before this match is not resent
                    and all(sub.get_publisher_count() >= 1 for sub in lowpass_subs))
        # start-up (imports) and discovery are slow on a loaded machine: wait for each
        proc.wait_for_output(r'analysing /batwing/motor_currents', timeout_s=60.0)
        wait_until(matched, 30.0, what='analysis_node matched to the test topics')

        streams = {'rig': settling_currents(8.0, RATE_HZ, lag_s=0.025, gain=1.1, seed=3),
                   'twin': settling_currents(8.0, RATE_HZ, seed=4, noise_a=0.0)}
        streams['rig']['upstroke'][list(NAN_AT)] = np.nan
        n = streams['rig']['t'].size
        inputs: dict[str, list[tuple[int, bytes]]] = {'rig': [], 'twin': [], 'joints': []}
        t_twin = streams['twin']['t']
        q2 = 0.4 + 0.3 * np.sin(2 * np.pi * 2.0 * (t_twin - t_twin[0]))
        # settling_currents' flap phase (2 Hz from t0 = 100 s); the rig's stays unknown
        twin_phase = np.mod(2 * np.pi * 2.0 * (t_twin - 100.0), 2 * np.pi)
        speed = 2.0  # twice real time: 1000 messages/s per source
        pace = Pacer(RATE_HZ * speed)
        for i in range(n):
            for s, pub in pubs.items():
                st = streams[s]
                m = MotorCurrents()
                ns = int(round(st['t'][i] * 1e9))
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                m.source = s
                m.seq = i
                m.upstroke_raw_a = float(st['upstroke'][i])
                m.downstroke_raw_a = float(st['downstroke'][i])
                m.upstroke_filtered_a = m.downstroke_filtered_a = math.nan
                m.flap_phase_rad = float(twin_phase[i]) if s == 'twin' else math.nan
                pub.publish(m)
                inputs[s].append((ns, serialize_message(m)))
            js = JointState(name=['q1', 'q2'], position=[0.0, float(q2[i])])
            js.header.stamp = m.header.stamp
            joint_pub.publish(js)
            inputs['joints'].append((ns, serialize_message(js)))
            pace.tick()

        def all_processed():
            assert proc.alive(), proc.output()[-3000:]
            if not diags:
                return None
            vals = [_diag_values(diags[-1], s) for s in ('rig', 'twin')]
            if all(v and int(v['messages']) == n for v in vals):
                return vals
            return None
        try:
            rig_diag, _ = wait_until(all_processed, 15.0, what='node diagnostics counting input')
        except TimeoutError:
            last = [_diag_values(diags[-1], s) for s in ('rig', 'twin')] if diags else None
            pytest.fail(f'node did not count all {n} samples per source: {last}\n'
                        f'{proc.output()[-3000:]}')
        assert int(rig_diag['nan_skipped']) == len(NAN_AT)
        assert int(rig_diag['sequence_gaps']) == 0
        published = int(rig_diag['return_maps_published'])
        wait_until(lambda: len(maps) >= published, 10.0, what='every ReturnMap received')
        wait_until(lambda: all(len(v) >= n // 10 for v in lowpass.values()), 10.0,
                   what='the decimated low-pass series')
    finally:
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)

    # The published low-pass series is the analysis filter's output, every 10th sample.
    cfg = AnalysisConfig.from_params_file(params)
    for s, msgs in lowpass.items():
        assert [m.seq for m in msgs] == list(range(0, n, 10)), s
        for motor in ('upstroke', 'downstroke'):
            y, _ = SignalAnalysis(f'{s}/{motor}', 'A', cfg).process(streams[s]['t'],
                                                                   streams[s][motor])
            got = np.array([getattr(m, f'{motor}_filtered_a') for m in msgs])
            np.testing.assert_allclose(got, y[::10], rtol=0, atol=1e-12, equal_nan=True)
        assert all(m.filter_cutoff_hz == 20.0 and m.filter_order == 4 for m in msgs)
        assert {(m.source, m.header.frame_id) for m in msgs} == {(s, '')}   # kept
    assert any(math.isnan(m.upstroke_filtered_a) for m in lowpass['rig'])  # sample 300

    # The bag, as a recorder would write it: inputs and the node's ReturnMap output.
    store = typestore()
    bag = tmp_path / 'live_run'
    input_topics = dict(topics, joints=full(SIM_JOINT_STATES))
    input_types = {'rig': 'batwing_msgs/msg/MotorCurrents',
                   'twin': 'batwing_msgs/msg/MotorCurrents',
                   'joints': 'sensor_msgs/msg/JointState'}
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for s, rows in inputs.items():
            c = w.add_connection(input_topics[s], input_types[s], typestore=store)
            for ts, raw in rows:
                w.write(c, ts, raw)
        c = w.add_connection(full(ANALYSIS_RETURN_MAP), 'batwing_msgs/msg/ReturnMap',
                             typestore=store)
        for ts, raw in maps:
            w.write(c, ts, bytes(raw))

    exe = INSTALL / 'batwing_analysis' / 'lib' / 'batwing_analysis' / 'batwing-analyze'
    out = tmp_path / 'report'
    run = subprocess.run([str(exe), str(bag), '--out', str(out), '--params', str(params),
                          '--no-figures'], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    doc = json.loads((out / 'analysis.json').read_text())
    from batwing_analysis.bagio import read_bag
    live: dict[tuple[str, str], list] = {}
    for p in read_bag(bag).published_peaks:
        live.setdefault((p.signal, p.stroke), []).append(p)
    # the rig without a phase: dominance peaks only; the twin and its joint: per stroke and
    # the section, never a peak of unknown phase
    assert {k for k in live if k[0].startswith('rig/')} == {('rig/upstroke', ''),
                                                           ('rig/downstroke', '')}
    assert {('twin/upstroke', 'upstroke'), ('twin/downstroke', 'downstroke'),
            ('twin/upstroke', 'section'), ('twin/downstroke', 'section'),
            ('twin/q2', 'upstroke'), ('twin/q2', 'section')} <= set(live)
    assert not [k for k in live if k[0].startswith('twin/') and k[1] == '']
    assert doc['signals']['twin/q2']['unit'] == 'rad'
    assert not doc['signals']['rig/upstroke']['flap_phase_known']
    assert doc['signals']['twin/upstroke']['flap_phase_known']
    main_maps = {('rig/upstroke', ''), ('rig/downstroke', ''), ('twin/upstroke', 'upstroke'),
                 ('twin/downstroke', 'downstroke'), ('twin/q2', 'section')}
    for (name, stroke), peaks in live.items():
        m = doc['signals'][name]['maps'][stroke]
        off = m['peaks']
        k = len(peaks)
        if (name, stroke) in main_maps:
            assert k >= 10, (name, stroke)
        # Live, the last peaks wait for their prominence window; offline they are decided at
        # the end of the record. Everything the node published is offline, in order.
        assert len(off['value']) - k == m['peaks_decided_at_end'], (name, stroke)
        np.testing.assert_allclose([p.time_s for p in peaks], off['time_s'][:k], atol=2e-9)
        np.testing.assert_array_equal([p.value for p in peaks], off['value'][:k])
        assert [p.peak_count for p in peaks] == list(range(1, k + 1))
    # one twin peak per stroke per cycle at the flapping frequency (2 Hz)
    f = doc['signals']['twin/upstroke']['maps']['upstroke']['figures']
    assert f['settled'] and f['period'] == 1
    assert f['mean_cycle_frequency_hz'] == pytest.approx(2.0, rel=0.01)
    assert doc['signals']['rig/upstroke']['nan_skipped'] == len(NAN_AT)


@pytest.mark.slow
def test_cutoff_at_nyquist_exits_2_naming_the_parameter(start_node):
    proc = start_node('batwing_analysis', 'analysis_node',
                      params={'sample_rate_hz': 500.0, 'cutoff_hz': 250.0})
    code = proc.proc.wait(timeout=20)
    assert code == 2, proc.output()
    lines = [ln for ln in proc.output().splitlines() if 'cutoff_hz' in ln]
    assert len(lines) == 1 and '250.0' in lines[0] and 'Nyquist' in lines[0], proc.output()


@pytest.mark.slow
def test_sigterm_exits_0_within_2_s(start_node):
    import signal
    proc = start_node('batwing_analysis', 'analysis_node')
    proc.wait_for_output(r'analysing /batwing/motor_currents', timeout_s=20.0)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code = proc.proc.wait(timeout=10)
    assert code == 0, proc.output()[-3000:]
    assert time.monotonic() - t0 < 2.0
