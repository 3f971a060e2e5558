"""batwing_common.currents_cdr against rclpy's own serialisation of batwing_msgs/MotorCurrents
(the generated type support, an independent implementation of the same CDR)."""

from __future__ import annotations

import math
import random

import pytest

from batwing_common import currents_cdr as cc

msgs = pytest.importorskip('batwing_msgs.msg')
serialization = pytest.importorskip('rclpy.serialization')
MotorCurrents = msgs.MotorCurrents
serialize, deserialize = serialization.serialize_message, serialization.deserialize_message

FRAMES = ['', 'a', 'ab', 'abc', 'abcd', 'abcde', 'frame_6', 'batwing_base']
SOURCES = ['', 'rig', 'twin', 'x' * 5, 'sou\u00efrce\u00e9']     # UTF-8: 2-byte characters


def _message(rng: random.Random, frame: str, source: str) -> MotorCurrents:
    m = MotorCurrents()
    m.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
    m.header.stamp.nanosec = rng.randint(0, 999_999_999)
    m.header.frame_id = frame
    m.source = source
    m.seq = rng.randint(0, 2**32 - 1)
    m.device_time_s = rng.uniform(-1e6, 1e6)
    m.upstroke_raw_a, m.downstroke_raw_a = rng.gauss(0, 1), rng.gauss(0, 1)
    m.upstroke_filtered_a, m.downstroke_filtered_a = rng.gauss(0, 1), math.nan
    m.filter_cutoff_hz = float(rng.choice([20.0, 7.5, 0.125]))     # exact in float32
    m.filter_order = rng.randint(0, 255)
    m.motor_duty = float(rng.choice([0.0, -1.0, 0.5, 0.25]))
    m.flap_phase_rad = rng.choice([math.nan, rng.uniform(0, 2 * math.pi)])
    return m


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _assert_reads_as(data: bytes, m: MotorCurrents) -> None:
    """rclpy reads ``data`` as ``m``, every field (the CDR padding bytes are not compared:
    the middleware's serializer leaves them as they were in its buffer)."""
    assert len(data) == len(serialize(m))
    back = deserialize(data, MotorCurrents)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (m.header.stamp.sec,
                                                                   m.header.stamp.nanosec)
    assert (back.header.frame_id, back.source) == (m.header.frame_id, m.source)
    for name in cc.Fixed._fields:
        assert _same(getattr(back, name), getattr(m, name)), name


def _cases():
    rng = random.Random(7)
    for frame in FRAMES:
        for source in SOURCES:
            yield _message(rng, frame, source)


def test_read_gives_every_field_of_every_layout():
    layouts = set()
    for m in _cases():
        data = serialize(m)
        sec, nsec, f = cc.read(data)
        layouts.add((cc.fixed_offset(data) - 4) % 8)
        assert (sec, nsec) == (m.header.stamp.sec, m.header.stamp.nanosec)
        for name in cc.Fixed._fields:
            assert _same(getattr(f, name), getattr(m, name)), name
    assert layouts == {0, 4}          # both alignments of the fixed block were exercised


def test_a_template_rewritten_is_the_serialised_message():
    rng = random.Random(11)
    for m in _cases():
        proto = serialize(m)
        for _ in range(3):
            nxt = _message(rng, m.header.frame_id, m.source)
            t = cc.Template(proto)
            t.set_stamp(nxt.header.stamp.sec, nxt.header.stamp.nanosec)
            t.set_fixed(tuple(getattr(nxt, n) for n in cc.Fixed._fields))
            _assert_reads_as(bytes(t.buffer), nxt)


def test_with_filtered_rewrites_the_filtered_fields_and_settings():
    for m in _cases():
        data = serialize(m)
        out = cc.with_filtered(data, 1.25, -2.5, 7.5, 3)
        m.upstroke_filtered_a, m.downstroke_filtered_a = 1.25, -2.5
        m.filter_cutoff_hz, m.filter_order = 7.5, 3
        _assert_reads_as(out, m)


def test_every_truncation_and_another_encoding_is_a_cdr_error():
    data = serialize(_message(random.Random(3), 'ab', 'twin'))
    for cut in range(len(data)):
        with pytest.raises(cc.CdrError):
            cc.read(data[:cut])
    with pytest.raises(cc.CdrError, match='little-endian'):
        cc.read(b'\x00\x00' + data[2:])            # big-endian CDR
    bad = bytearray(data)
    bad[12:16] = (10**6).to_bytes(4, 'little')     # frame_id longer than the message
    with pytest.raises(cc.CdrError, match='runs past the end'):
        cc.read(bytes(bad))
