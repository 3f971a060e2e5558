"""The Python codec against the shared golden vectors (test/vectors/frames.json).

The same file is read by the firmware's host C++ test (test_firmware_host.py), so both codecs
agree byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from batwing_driver import protocol as p

VECTORS = json.loads((Path(__file__).parent / 'vectors' / 'frames.json').read_text())
CLASSES = {c.__name__: c for c in p.DEVICE_FRAMES + p.HOST_FRAMES}


def _frame_from_fields(v: dict) -> p.Frame:
    kw = dict(v['fields'])
    if v['type'] == 'Nack':
        kw['error'] = p.ErrorCode[kw['error']]
    return CLASSES[v['type']](**kw)


def test_vectors_match_this_protocol_version() -> None:
    assert VECTORS['protocol_version'] == p.PROTOCOL_VERSION
    assert VECTORS['max_raw_frame'] == p.MAX_RAW_FRAME
    assert VECTORS['max_encoded_frame'] == p.MAX_ENCODED_FRAME


@pytest.mark.parametrize('case', VECTORS['crc'], ids=lambda c: c['input_hex'] or 'empty')
def test_crc_check_values(case: dict) -> None:
    assert p.crc16(bytes.fromhex(case['input_hex'])) == case['crc']


@pytest.mark.parametrize('case', VECTORS['cobs'], ids=lambda c: c['raw'][:12] or 'empty')
def test_cobs_vectors(case: dict) -> None:
    raw, enc = bytes.fromhex(case['raw']), bytes.fromhex(case['encoded'])
    assert p.cobs_encode(raw) == enc
    assert p.cobs_decode(enc) == raw
    assert b'\x00' not in enc


# Independent of make_vectors.py: the first COBS examples of Cheshire & Baker / Wikipedia.
@pytest.mark.parametrize('raw,enc', [
    ('00', '0101'), ('0000', '010101'), ('00110000', '0102110101'),
    ('11223344', '0511223344'), ('11000000', '0211010101')])
def test_cobs_published_examples(raw: str, enc: str) -> None:
    assert p.cobs_encode(bytes.fromhex(raw)).hex() == enc


@pytest.mark.parametrize('case', VECTORS['frames'], ids=lambda c: c['name'])
def test_golden_frame_decodes(case: dict) -> None:
    frame = p.decode_frame(bytes.fromhex(case['wire']))
    assert type(frame).__name__ == case['type']
    assert int(frame.TYPE) == case['type_id']
    assert frame == _frame_from_fields(case)


@pytest.mark.parametrize('case', VECTORS['frames'], ids=lambda c: c['name'])
def test_golden_frame_encodes(case: dict) -> None:
    assert p.encode(_frame_from_fields(case)).hex() == case['wire']


@pytest.mark.parametrize('case', VECTORS['frames'], ids=lambda c: c['name'])
def test_golden_frame_payload_integers(case: dict) -> None:
    raw = p.cobs_decode(bytes.fromhex(case['wire'])[:-1])
    cls = CLASSES[case['type']]
    ints = [x.rstrip(b'\x00').decode() if isinstance(x, bytes) else x
            for x in cls.STRUCT.unpack_from(raw, 2)]
    assert ints == case['payload']


@pytest.mark.parametrize('case', [c for c in VECTORS['must_fail'] if c['reason'] != 'empty'],
                         ids=lambda c: c['name'])
def test_must_fail_frame_rejected_with_reason(case: dict) -> None:
    wire = bytes.fromhex(case['wire'])
    with pytest.raises(p.DecodeError) as info:
        p.decode_frame(wire)
    assert info.value.reason == case['reason']
    d = p.Decoder()
    assert d.feed(wire) == []
    dropped = d.crc_errors + d.framing_errors
    assert dropped == 1
    assert (d.crc_errors == 1) == (case['reason'] == 'crc')
    assert d.bytes_discarded == len(wire) - 1
    assert d.last_error


def test_empty_frames_are_ignored_not_counted() -> None:
    d = p.Decoder()
    assert d.feed(b'\x00\x00\x00') == []
    assert (d.frames_ok, d.crc_errors, d.framing_errors, d.bytes_discarded) == (0, 0, 0, 0)


def test_wrong_version_is_reported() -> None:
    case = next(c for c in VECTORS['must_fail'] if c['name'] == 'wrong_version')
    d = p.Decoder()
    d.feed(bytes.fromhex(case['wire']))
    assert d.version_errors == 1 and d.last_bad_version == 2


@pytest.mark.parametrize('chunk', [1, 2, 7, 64, 10_000])
def test_stream_vector_counters(chunk: int) -> None:
    s = VECTORS['stream']
    data = bytes.fromhex(s['wire'])
    d = p.Decoder()
    frames = []
    for i in range(0, len(data), chunk):
        frames += d.feed(data[i:i + chunk])
    assert [type(f).__name__ for f in frames] == s['frames']
    assert (d.frames_ok, d.crc_errors, d.framing_errors, d.bytes_discarded) == (
        s['frames_ok'], s['crc_errors'], s['framing_errors'], s['bytes_discarded'])
