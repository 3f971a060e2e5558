"""driver_node's published samples (conversions.RigCurrents, CDR bytes rewritten per sample)
read back by rclpy as the MotorCurrents built field by field from the same sample."""

import math

import pytest

pytest.importorskip('batwing_msgs.msg')

from batwing_msgs.msg import MotorCurrents  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from batwing_driver import protocol as proto  # noqa: E402
from batwing_driver.conversions import RigCurrents  # noqa: E402
from batwing_driver.link import TimedSample  # noqa: E402

FIELDS = ('seq', 'device_time_s', 'upstroke_raw_a', 'downstroke_raw_a', 'upstroke_filtered_a',
          'downstroke_filtered_a', 'filter_cutoff_hz', 'filter_order', 'motor_duty',
          'flap_phase_rad')


def _expected(ts: TimedSample, vals: tuple) -> MotorCurrents:
    m = MotorCurrents()
    m.source = 'rig'
    sec = math.floor(ts.host_time_s)
    m.header.stamp.sec = int(sec)
    m.header.stamp.nanosec = min(int((ts.host_time_s - sec) * 1e9), 999_999_999)
    m.seq = ts.sample.seq
    m.device_time_s = ts.device_time_s
    (m.upstroke_raw_a, m.downstroke_raw_a, m.upstroke_filtered_a, m.downstroke_filtered_a,
     m.filter_cutoff_hz, m.filter_order) = vals
    m.motor_duty = ts.sample.duty
    m.flap_phase_rad = math.nan if ts.sample.phase is None else ts.sample.phase
    return m


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize('host_t, seq, duty, phase', [
    (1734000000.123456, 0, 0.0, None),
    (5.9999999999, 0xFFFFFFFF, -1.0, 0.0),        # nanosec capped below the next second
    (0.002, 17, 0.5, 6.283),
])
def test_every_field_reads_back_as_built(host_t, seq, duty, phase):
    fill = RigCurrents().fill
    ts = TimedSample(proto.Sample(seq, 123456, 500, 520, duty, phase), host_t, 0.123456,
                     host_t + 1e-4)
    for vals in ((0.25, -0.125, 0.2, -0.1, 20.0, 4), (1.5, 2.5, math.nan, 0.0, 7.5, 12)):
        got = deserialize_message(fill(ts, *vals), MotorCurrents)
        want = _expected(ts, vals)
        assert got.header == want.header and got.source == 'rig'
        for f in FIELDS:
            assert _same(getattr(got, f), getattr(want, f)), f
