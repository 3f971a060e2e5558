"""Properties of the Python codec: round trips, range checks, a stream decoder that survives
any line noise, and one frame rebuilt by hand from PROTOCOL.md with an independent CRC."""

from __future__ import annotations

import math
import random
import struct

import pytest

from batwing_driver import protocol as p


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE computed bit by bit, as the standard defines it."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def test_crc_matches_bitwise_definition() -> None:
    rng = random.Random(1)
    assert crc16_bitwise(b'123456789') == 0x29B1
    for n in range(0, 70):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert p.crc16(data) == crc16_bitwise(data)


def test_sample_frame_built_by_hand_from_the_spec() -> None:
    # PROTOCOL.md, Sample: version, type 0x82, u32 seq, u32 time, u16 up, u16 down, i16 duty
    # per-mille, u16 phase (0xFFFF = none), CRC-16 little-endian; then COBS and a 0x00.
    body = bytes((1, 0x82)) + struct.pack('<IIHHhH', 42, 84_000, 700, 3, -250, 0xFFFF)
    raw = body + struct.pack('<H', crc16_bitwise(body))
    wire = p.encode(p.Sample(42, 84_000, 700, 3, -0.25, None))
    assert p.cobs_decode(wire[:-1]) == raw
    assert wire[-1] == 0 and b'\x00' not in wire[:-1]
    assert len(wire) == p.wire_size(p.Sample) == 22


EXAMPLES = [
    p.Hello('1.0.0', 1, 500, 12345), p.Sample(7, 8, 9, 10, 0.5, None),
    p.Sample(7, 8, 9, 10, 0.5, p.decode_frame(p.encode(p.Sample(0, 0, 0, 0, 0.0, 1.25))).phase),
    p.Status(1, True, 2.0, 1.9, 0.4, False, 3, 4, 5, 1.5), p.Ack(1, 3),
    p.Nack(2, 1, p.ErrorCode.OUT_OF_RANGE), p.SetFrequency(3, 2.5, 1.5), p.SetEnable(4, True),
    p.Heartbeat(5), p.Identify(6), p.SetDuty(7, -0.75), p.SetSampleRate(8, 2000),
]


@pytest.mark.parametrize('frame', EXAMPLES, ids=lambda f: type(f).__name__)
def test_round_trip_and_wire_size(frame: p.Frame) -> None:
    wire = p.encode(frame)
    assert p.decode_frame(wire) == frame
    assert len(wire) == p.wire_size(type(frame))
    assert len(p.encode_raw(frame)) <= p.MAX_RAW_FRAME


def test_random_round_trips_are_within_half_a_wire_step() -> None:
    rng = random.Random(2)
    for _ in range(2000):
        s = p.Sample(rng.randrange(2**32), rng.randrange(2**32), rng.randrange(1024),
                     rng.randrange(1024), rng.uniform(-1, 1),
                     None if rng.random() < 0.2 else rng.uniform(0, 2 * math.pi - 1e-9))
        d = p.decode_frame(p.encode(s))
        assert (d.seq, d.device_time_us, d.adc_up, d.adc_down) == (
            s.seq, s.device_time_us, s.adc_up, s.adc_down)
        assert abs(d.duty - s.duty) <= 0.0005 + 1e-12
        if s.phase is None:
            assert d.phase is None
        else:
            err = (d.phase - s.phase + math.pi) % (2 * math.pi) - math.pi
            assert abs(err) <= math.pi / 65535 + 1e-12
            assert 0.0 <= d.phase < 2 * math.pi
        assert p.decode_frame(p.encode(d)) == d  # decoded values are fixed points
        f = p.SetFrequency(rng.randrange(65536), rng.uniform(0, 65.535), rng.uniform(0, 65.5))
        g = p.decode_frame(p.encode(f))
        assert abs(g.frequency_hz - f.frequency_hz) <= 0.0005 + 1e-12
        assert abs(g.ramp_s - f.ramp_s) <= 0.0005 + 1e-12


def test_phase_just_below_two_pi_wraps_to_zero() -> None:
    d = p.decode_frame(p.encode(p.Sample(0, 0, 0, 0, 0.0, 2 * math.pi - 1e-7)))
    assert d.phase == 0.0


@pytest.mark.parametrize('frame,match', [
    (p.Sample(-1, 0, 0, 0, 0.0, None), r'Sample\.seq=-1'),
    (p.Sample(2**32, 0, 0, 0, 0.0, None), r'Sample\.seq=4294967296'),
    (p.Sample(0, 0, 1024, 0, 0.0, None), r'Sample\.adc_up=1024 out of range \[0, 1023\]'),
    (p.Sample(0, 0, 0, 0, 1.01, None), r'Sample\.duty=1\.01 out of range'),
    (p.Sample(0, 0, 0, 0, float('nan'), None), r'Sample\.duty=nan is not finite'),
    (p.Sample(0, 0, 0, 0, 0.0, -0.1), r'Sample\.phase=-0\.1'),
    (p.Sample(0, 0, 0, 0, 0.0, 2 * math.pi), r'Sample\.phase'),
    (p.Sample(0, 0, 0.5, 0, 0.0, None), r'Sample\.adc_up=0\.5 is not an integer'),
    (p.SetFrequency(0, -1.0, 0.0), r'SetFrequency\.frequency_hz=-1\.0 out of range'),
    (p.SetFrequency(0, 70.0, 0.0), r'SetFrequency\.frequency_hz=70\.0'),
    (p.SetFrequency(0, 1.0, float('inf')), r'SetFrequency\.ramp_s=inf is not finite'),
    (p.SetFrequency(0, 1.0, 66.0), r'SetFrequency\.ramp_s=66\.0'),
    (p.SetFrequency(65536, 1.0, 1.0), r'SetFrequency\.cmd_seq=65536'),
    (p.SetDuty(0, -1.5), r'SetDuty\.duty=-1\.5'),
    (p.Hello('x' * 17, 1, 500, 0), r'Hello\.firmware_version'),
    (p.Hello('é', 1, 500, 0), r'Hello\.firmware_version'),
    (p.Hello('1', 1, 0, 0), r'Hello\.sample_rate_hz=0'),
    (p.Status(0, True, 1.0, 1.0, 0.0, False, 65536, 0, 0), r'Status\.watchdog_trips=65536'),
    (p.Nack(0, 1, 99), r'Nack\.error=99'),
    (p.Ack(0, 256), r'Ack\.cmd_type=256'),
    (p.SetSampleRate(0, 0), r'SetSampleRate\.sample_rate_hz=0'),
])
def test_encode_rejects_out_of_range_fields(frame: p.Frame, match: str) -> None:
    with pytest.raises(p.ProtocolError, match=match):
        p.encode(frame)


def test_encode_rejects_non_frames() -> None:
    with pytest.raises(p.ProtocolError, match='not a protocol frame'):
        p.encode('hello')  # type: ignore[arg-type]


def _stream(rng: random.Random, n: int) -> tuple[bytes, list[p.Frame]]:
    frames = [p.Sample(i, i * 2000, rng.randrange(1024), rng.randrange(1024), 0.0, None)
              for i in range(n)]
    return b''.join(p.encode(f) for f in frames), frames


def test_chunked_equals_batch() -> None:
    rng = random.Random(3)
    data, frames = _stream(rng, 300)
    assert p.Decoder().feed(data) == frames
    d = p.Decoder()
    out: list[p.Frame] = []
    i = 0
    while i < len(data):
        k = rng.randrange(1, 40)
        out += d.feed(memoryview(data)[i:i + k])
        i += k
    assert out == frames and d.frames_ok == 300 and d.pending == 0
    d1 = p.Decoder()
    assert [f for b in data for f in d1.feed(bytes((b,)))] == frames


def test_noise_never_raises_and_resynchronises() -> None:
    rng = random.Random(4)
    d = p.Decoder()
    for _ in range(200):
        d.feed(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))))
    assert d.frames_ok + d.crc_errors + d.framing_errors > 0
    d.feed(b'\x00')  # end whatever the noise left open
    data, frames = _stream(rng, 10)
    assert d.feed(data) == frames


def test_corrupted_frames_are_counted_and_neighbours_survive() -> None:
    rng = random.Random(5)
    frames = [p.Sample(i, i, 1, 2, 0.0, None) for i in range(100)]
    wires = [bytearray(p.encode(f)) for f in frames]
    bad = set(rng.sample(range(100), 20))
    for i in bad:  # flip one bit of a non-delimiter byte that keeps it non-zero
        w = wires[i]
        j = rng.randrange(len(w) - 1)
        w[j] = w[j] ^ 0x10 if w[j] ^ 0x10 else w[j] ^ 0x20
    d = p.Decoder()
    got = d.feed(b''.join(wires))
    assert [f.seq for f in got] == [i for i in range(100) if i not in bad]
    assert d.crc_errors + d.framing_errors == 20


def test_oversize_run_without_delimiter_counts_once() -> None:
    d = p.Decoder()
    for _ in range(100):
        assert d.feed(b'\x55' * 50) == []
    assert d.pending <= p.MAX_ENCODED_FRAME
    assert d.framing_errors == 1 and d.oversize_errors == 1
    good = p.encode(p.Heartbeat(1))
    assert d.feed(b'\x00' + good) == [p.Heartbeat(1)]
    assert d.framing_errors == 1 and d.bytes_discarded == 5000


def test_frame_types_are_unique_and_directional() -> None:
    types = [int(c.TYPE) for c in p.DEVICE_FRAMES + p.HOST_FRAMES]
    assert len(set(types)) == len(types)
    assert all(t & 0x80 for t in map(lambda c: int(c.TYPE), p.DEVICE_FRAMES))
    assert not any(int(c.TYPE) & 0x80 for c in p.HOST_FRAMES)
    assert p.frame_type(p.Heartbeat(1)) is p.FrameType.HEARTBEAT
