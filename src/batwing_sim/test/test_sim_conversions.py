"""conversions.SampleMessages (sim_node's reused messages) against the builders, byte for byte.

The paced thread fills five reused messages per sample; what it publishes must be what the
plain builders (joint_state, aero_wrench, tip_point, motor_currents, wing_state) give for the
same twin sample: compared as serialised CDR bytes over a run from rest (idle samples, phase
NaN), through a flap command, ramp and steady flapping. (Compared field by field, floats as
their bits: CDR's alignment padding is whatever the serialiser's buffer held, so two
serialisations of one message may differ there.)
"""

from __future__ import annotations

import math
import struct

import pytest

pytest.importorskip('rclpy')


def _bits(msg) -> tuple:
    """Every field of a message, recursively; floats as their IEEE bits (NaN == NaN)."""
    out = []
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if hasattr(v, 'get_fields_and_field_types'):
            out.append(_bits(v))
        elif isinstance(v, (str, bytes, int, bool)):
            out.append(v)
        elif isinstance(v, float):
            out.append(struct.pack('<d', v))
        else:                                   # a sequence or array
            out.append(tuple(struct.pack('<d', x) if isinstance(x, float) else x
                             for x in (x.item() if hasattr(x, 'item') else x for x in v)))
    return (type(msg).__name__, tuple(out))


def _builders(s, ns, frame, r3, r4):
    from batwing_sim import conversions as cv
    t = cv.stamp(ns)
    return (cv.joint_state(s, t, cv.joint_efforts(s, r3, r4)), cv.aero_wrench(s, t, frame),
            cv.tip_point(s, t, frame), cv.motor_currents(s, t), cv.wing_state(s, t, frame))


def test_reused_messages_serialise_as_the_builders_do():
    from rclpy.serialization import deserialize_message, serialize_message

    from batwing_sim.conversions import SampleMessages
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    p = load_params(None)
    tw = Twin(p, dt_s=0.0025)
    frame = 'wing_frame_x'
    reused = SampleMessages(p.ratio_3, p.ratio_4, frame)
    period_ns = 2_000_000
    origin_ns = 1_765_000_000_123_456_789
    compared = running = 0
    for k in range(1, 1201):
        if k == 200:
            tw.command(True, 3.0, 0.5, tw.time_s)
        s = tw.advance_to(k * period_ns * 1e-9)
        ns = origin_ns + k * period_ns
        mine = reused.fill(s, ns)
        ref = _builders(s, ns, frame, p.ratio_3, p.ratio_4)
        for a, b in zip(mine, ref):
            again = deserialize_message(serialize_message(a), type(a))
            assert _bits(again) == _bits(b), (k, type(a).__name__)
        compared += 1
        running += s.running
    assert compared == 1200 and 0 < running < compared
    # the idle samples had a NaN phase, the flapping ones a phase in [0, 2 pi)
    assert 0.0 <= mine[3].flap_phase_rad < 2 * math.pi
    assert mine[4].header.stamp.sec == (origin_ns + 1200 * period_ns) // 10**9


def test_a_changed_sample_changes_every_message():
    """The reused messages are not stale: two different samples give different fields."""
    from batwing_sim.conversions import SampleMessages
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    p = load_params(None)
    tw = Twin(p)
    tw.command(True, 2.0, 0.0, 0.0)
    reused = SampleMessages(p.ratio_3, p.ratio_4)
    a = [_bits(m) for m in reused.fill(tw.advance_to(0.1), 100_000_000)]
    b = [_bits(m) for m in reused.fill(tw.advance_to(0.2), 200_000_000)]
    assert all(x != y for x, y in zip(a, b))


def test_the_patched_cdr_is_the_builders_messages_serialised():
    """SampleCdr's bytes (what sim_node publishes) deserialise to the builders' messages, field
    for field, for every sample of a run from rest through a command, a ramp and flapping."""
    from rclpy.serialization import deserialize_message

    from batwing_sim.conversions import SampleCdr
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    p = load_params(None)
    tw = Twin(p, dt_s=0.0025)
    frame = 'wing_frame_x'
    cdr = SampleCdr(p.ratio_3, p.ratio_4, frame)
    origin_ns = 1_765_000_000_987_654_321
    for k in range(1, 1201):
        if k == 200:
            tw.command(True, 3.0, 0.5, tw.time_s)
        s = tw.advance_to(k * 0.002)
        ns = origin_ns + k * 2_000_000
        mine = cdr.fill(s, ns)
        ref = _builders(s, ns, frame, p.ratio_3, p.ratio_4)
        assert all(isinstance(b, bytes) for b in mine)
        got = [_bits(deserialize_message(b, type(m))) for b, m in zip(mine, ref)]
        assert got == [_bits(m) for m in ref], k
