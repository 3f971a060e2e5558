"""Messages <-> analysis values (needs the built batwing_msgs; skipped without it)."""

import math

import numpy as np
import pytest
from batwing_common.topics import SIM_JOINT_STATES, full

pytest.importorskip('batwing_msgs.msg')

from batwing_msgs.msg import MotorCurrents  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from batwing_analysis.conversions import (comparison_message, currents_arrays,  # noqa: E402
                                          currents_arrays_cdr, lowpass_cdr,
                                          lowpass_message, return_map_message, stamp_s,
                                          time_msg)
from batwing_analysis.return_map import CycleFigures, return_map_figures  # noqa: E402


def test_time_round_trip():
    for t in (0.0, 1.5, 1797191935.0623324, 12.000000001):
        assert abs(stamp_s(time_msg(t)) - t) < 1e-9 * max(1.0, t / 1e9) + 1e-9


def test_currents_arrays_and_lowpass_message():
    msgs = []
    for i in range(3):
        m = MotorCurrents()
        m.header.stamp = time_msg(10.0 + i * 0.002)
        m.source = m.SOURCE_RIG
        m.seq = 4294967294 + i if i < 2 else 0
        m.upstroke_raw_a = 0.1 * i
        m.downstroke_raw_a = -0.1 * i
        m.flap_phase_rad = math.nan
        msgs.append(m)
    a = currents_arrays(msgs)
    np.testing.assert_allclose(a['t'], [10.0, 10.002, 10.004], atol=1e-9)
    np.testing.assert_allclose(a['upstroke'], [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(a['seq'], [4294967294, 4294967295, 0])
    out = lowpass_message(msgs[1], 0.05, -0.05, 20.0, 4)
    assert out.source == 'rig' and out.header.frame_id == '' and out.seq == msgs[1].seq
    assert out.upstroke_raw_a == 0.1 and out.upstroke_filtered_a == 0.05
    assert out.filter_cutoff_hz == 20.0 and out.filter_order == 4
    assert math.isnan(out.flap_phase_rad)
    # the node's path: the same from the serialised messages, bit for bit
    raws = [serialize_message(m) for m in msgs]
    b = currents_arrays_cdr(raws)
    assert b.keys() == a.keys()
    for k in a:
        np.testing.assert_array_equal(b[k], a[k])
    via_cdr = deserialize_message(lowpass_cdr(raws[1], 0.05, -0.05, 20.0, 4), MotorCurrents)
    for f in ('source', 'seq', 'device_time_s', 'upstroke_raw_a', 'downstroke_raw_a',
              'upstroke_filtered_a', 'downstroke_filtered_a', 'filter_cutoff_hz',
              'filter_order', 'motor_duty'):
        assert getattr(via_cdr, f) == getattr(out, f), f
    assert via_cdr.header == out.header and math.isnan(via_cdr.flap_phase_rad)


def test_return_map_message_carries_recent_pairs_and_figures():
    t = np.arange(10) * 0.5 + 100.0
    v = 1.0 + 0.5 ** np.arange(10)
    fig = return_map_figures(t, v, recent=4)
    msg = return_map_message('twin/upstroke', 'A', t, v, fig, recent=4)
    assert msg.signal == 'twin/upstroke' and msg.unit == 'A'
    np.testing.assert_array_equal(msg.peak_values, v[-4:])
    np.testing.assert_array_equal(msg.peak_n, v[-4:-1])
    np.testing.assert_array_equal(msg.peak_n1, v[-3:])
    assert [stamp_s(x) for x in msg.peak_times] == pytest.approx(t[-4:])
    assert msg.peak_count == 10
    assert msg.fixed_point_slope == pytest.approx(0.5)
    assert msg.cycle_frequency_hz == pytest.approx(2.0)
    assert msg.stroke == '' and math.isnan(msg.section_phase_rad)


def test_return_map_message_of_a_period_two_stroke_map():
    n = np.arange(40)
    t = n * 0.4
    v = np.where(n % 2 == 0, 1.2, 0.9) + 0.1 * 0.5 ** n
    fig = return_map_figures(t, v, recent=20, settle_threshold=0.01)
    msg = return_map_message('rig/upstroke', 'A', t, v, fig, recent=20, stroke='upstroke')
    assert msg.stroke == 'upstroke' and math.isnan(msg.section_phase_rad)
    assert msg.period == 2 and msg.settled
    assert list(msg.branch_means) == pytest.approx([1.2, 0.9], abs=1e-6)
    assert len(msg.branch_spreads) == 2 and max(msg.branch_spreads) < 1e-6
    assert list(msg.branch_slopes) == pytest.approx([0.25, 0.25])
    sec = return_map_message('twin/q2', 'rad', t, v, fig, recent=20, stroke='section',
                             section_phase_rad=1.5)
    assert sec.section_phase_rad == 1.5


def test_comparison_message():
    c = CycleFigures(1.0, 0.5, 0.02, 0.2513, 1.1, 0.4, 0.38)
    msg = comparison_message('downstroke', c)
    assert (msg.signal, msg.phase_lag_s, msg.amplitude_ratio) == ('downstroke', 0.02, 1.1)
    assert math.isnan(msg.rms_difference_a) and msg.waveform_basis == ''
    c = CycleFigures(1.0, 0.5, 0.02, 0.2513, 1.1, 0.4, 0.38, rms_difference_a=0.031,
                     correlation=0.97, waveform_basis='crank_angle', waveform_points=64)
    msg = deserialize_message(serialize_message(comparison_message('upstroke', c)),
                              type(msg))
    assert (msg.rms_difference_a, msg.correlation, msg.waveform_basis,
            msg.waveform_points) == (0.031, 0.97, 'crank_angle', 64)


def test_comparison_bases_are_the_messages_constants():
    from batwing_msgs.msg import CycleComparison

    from batwing_analysis import return_map
    assert CycleComparison.BASIS_CRANK_ANGLE == return_map.BASIS_CRANK_ANGLE
    assert CycleComparison.BASIS_CYCLE_FRACTION == return_map.BASIS_CYCLE_FRACTION


def test_rmw_serialized_joint_states_with_trailing_padding_read_back(tmp_path):
    """rmw leaves up to 8 bytes after a JointState with empty effort; the bag still reads."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from batwing_analysis.bagio import read_bag
    from batwing_analysis.synthetic import settling_currents, write_currents_bag
    twin = settling_currents(1.0)
    rows = []
    for i, t in enumerate(twin['t']):
        js = JointState(name=['q1', 'q2'], position=[0.0, 0.01 * i])
        js.header.stamp = time_msg(float(t))
        rows.append((int(t * 1e9), serialize_message(js)))
    from rosbags.serde import SerdeError

    from batwing_analysis.bagio import typestore
    with pytest.raises(SerdeError, match='size mismatch'):  # rosbags alone refuses the slack
        typestore().deserialize_cdr(rows[0][1], 'sensor_msgs/msg/JointState')
    bag = write_currents_bag(tmp_path / 'js', {'twin': twin},
                             extra={full(SIM_JOINT_STATES): rows},
                             extra_types={full(SIM_JOINT_STATES):
                                          'sensor_msgs/msg/JointState'})
    data = read_bag(bag)
    assert data.joint_names == ['q1', 'q2']
    np.testing.assert_allclose(data.joint_positions[:, 1], 0.01 * np.arange(len(rows)))
