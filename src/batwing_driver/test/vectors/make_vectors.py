"""Write frames.json, the golden vectors shared by the Python and the C++ codec tests.

Run only when the protocol changes on purpose (and bump PROTOCOL_VERSION if the wire changes):
    python src/batwing_driver/test/vectors/make_vectors.py
The file is the source of truth afterwards: both test suites check their codec against it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from batwing_driver import protocol as p  # noqa: E402

OUT = Path(__file__).with_name('frames.json')


def raw_frame(version: int, ftype: int, payload: bytes, crc_xor: int = 0) -> bytes:
    body = bytes((version, ftype)) + payload
    crc = p.crc16(body) ^ crc_xor
    return body + struct.pack('<H', crc)


def wire_of_raw(raw: bytes) -> str:
    return (p.cobs_encode(raw) + b'\x00').hex()


def fields(frame: p.Frame) -> dict:
    d = {}
    for f in dataclasses.fields(frame):
        v = getattr(frame, f.name)
        d[f.name] = v.name if isinstance(v, p.ErrorCode) else v
    return d


def payload_ints(frame: p.Frame) -> list:
    return [x.decode('ascii').rstrip('\x00') if isinstance(x, bytes) else x
            for x in frame.STRUCT.unpack_from(p.encode_raw(frame), 2)]


FRAMES = [
    ('hello_boot', p.Hello('1.0.0', 1, 500, 0)),
    ('hello_full_string', p.Hello('batwing-fw-1.2.3', 1, 2000, 0xFFFFFFFF)),
    ('sample_basic', p.Sample(0, 1000, 512, 300, 0.25, None)),
    ('sample_phase', p.Sample(123456, 71_000_000, 0, 1023, -1.0, 65534 / (65535 / (2 * math.pi)))),
    ('sample_zeros', p.Sample(0, 0, 0, 0, 0.0, 0.0)),
    ('sample_max', p.Sample(0xFFFFFFFF, 0xFFFFFFFF, 1023, 1023, 1.0, math.pi)),  # quantised
    ('status_running', p.Status(5_000_000, True, 2.5, 2.487, 0.612, False, 0, 3,
                                int(p.StatusFlags.CRANK_SENSED | p.StatusFlags.CLOSED_LOOP
                                    | p.StatusFlags.RAMPING), 1.75)),
    ('status_tripped', p.Status(9_000_000, False, 0.0, 0.0, 0.0, True, 65535, 0xFFFFFFFF, 0,
                                0.0)),
    ('ack_heartbeat', p.Ack(7, int(p.FrameType.HEARTBEAT))),
    ('nack_out_of_range', p.Nack(65535, int(p.FrameType.SET_FREQUENCY),
                                 p.ErrorCode.OUT_OF_RANGE)),
    ('nack_not_enabled', p.Nack(0, int(p.FrameType.SET_DUTY), p.ErrorCode.NOT_ENABLED)),
    ('set_frequency', p.SetFrequency(1, 3.3, 2.0)),
    ('set_frequency_step_zero', p.SetFrequency(2, 0.0, 0.0)),
    ('set_frequency_max', p.SetFrequency(65535, 65.535, 65.535)),
    ('set_enable_on', p.SetEnable(3, True)),
    ('set_enable_off', p.SetEnable(4, False)),
    ('heartbeat', p.Heartbeat(5)),
    ('heartbeat_zero_seq', p.Heartbeat(0)),
    ('identify', p.Identify(6)),
    ('set_duty', p.SetDuty(8, -0.333)),
    ('set_sample_rate', p.SetSampleRate(9, 1000)),
]


def must_fail() -> list[dict]:
    sf = p.encode_raw(p.SetFrequency(10, 2.0, 1.0))
    smp = p.encode_raw(p.Sample(1, 2, 3, 4, 0.5, None))
    out = []

    def add(name, wire_hex, reason, nack=None, note=''):
        out.append({'name': name, 'wire': wire_hex, 'reason': reason, 'nack': nack,
                    'note': note})

    add('bad_crc_trailer', wire_of_raw(sf[:-2] + bytes((sf[-2] ^ 0x01, sf[-1]))), 'crc',
        note='CRC low byte flipped; the device counts rx_errors, sends nothing')
    add('bad_crc_payload', wire_of_raw(sf[:4] + bytes((sf[4] ^ 0x40,)) + sf[5:]), 'crc',
        note='payload bit flipped')
    add('bad_crc_sample', wire_of_raw(smp[:-1] + bytes((smp[-1] ^ 0x80,))), 'crc')
    cut = p.encode(p.SetFrequency(10, 2.0, 1.0))
    add('truncated_on_the_line', (cut[:6] + b'\x00').hex(), 'cobs',
        note='frame cut after 6 bytes: the COBS code byte points past the end')
    add('truncated_short', wire_of_raw(b'\x01\x03\x00'), 'truncated',
        note='3 bytes: shorter than version + type + CRC')
    add('truncated_payload', wire_of_raw(raw_frame(1, 0x01, sf[2:7])), 'length',
        nack={'cmd_seq': 10, 'cmd_type': 0x01, 'error': 'BAD_LENGTH'},
        note='SetFrequency with one payload byte missing, CRC valid')
    add('too_long_payload', wire_of_raw(raw_frame(1, 0x03, b'\x05\x00\x99')), 'length',
        nack={'cmd_seq': 5, 'cmd_type': 0x03, 'error': 'BAD_LENGTH'},
        note='Heartbeat with an extra byte, CRC valid')
    add('wrong_version', wire_of_raw(raw_frame(2, 0x03, b'\x05\x00')), 'version',
        nack={'cmd_seq': 5, 'cmd_type': 0x03, 'error': 'BAD_VERSION'},
        note='protocol version 2')
    add('wrong_version_zero', wire_of_raw(raw_frame(0, 0x82, smp[2:-2])), 'version',
        nack={'cmd_seq': 1, 'cmd_type': 0x82, 'error': 'BAD_VERSION'})
    add('unknown_type', wire_of_raw(raw_frame(1, 0x7E, b'\x0b\x00')), 'type',
        nack={'cmd_seq': 11, 'cmd_type': 0x7E, 'error': 'UNKNOWN_TYPE'})
    add('unknown_type_zero', wire_of_raw(raw_frame(1, 0x00, b'')), 'type',
        nack={'cmd_seq': 0, 'cmd_type': 0x00, 'error': 'UNKNOWN_TYPE'},
        note='no room for a cmd_seq: the nack carries 0')
    add('unknown_type_device', wire_of_raw(raw_frame(1, 0xF0, b'\x00\x00\x00')), 'type',
        nack={'cmd_seq': 0, 'cmd_type': 0xF0, 'error': 'UNKNOWN_TYPE'})
    add('oversize', (bytes(range(1, 81)) + b'\x00').hex(), 'oversize',
        note='80 bytes without a delimiter')
    add('oversize_raw', wire_of_raw(raw_frame(1, 0x03, bytes(64))), 'oversize',
        note='valid COBS and CRC, 68 raw bytes > 64')
    add('bad_enable_byte', wire_of_raw(raw_frame(1, 0x02, b'\x0c\x00\x02')), 'field',
        nack={'cmd_seq': 12, 'cmd_type': 0x02, 'error': 'OUT_OF_RANGE'})
    add('bad_duty', wire_of_raw(raw_frame(1, 0x05, struct.pack('<Hh', 13, 1001))), 'field',
        nack={'cmd_seq': 13, 'cmd_type': 0x05, 'error': 'OUT_OF_RANGE'})
    add('bad_sample_adc', wire_of_raw(raw_frame(1, 0x82, struct.pack('<IIHHhH', 1, 2, 1024, 0,
                                                                     0, 0xFFFF))), 'field',
        nack={'cmd_seq': 1, 'cmd_type': 0x82, 'error': 'UNKNOWN_TYPE'},
        note='host decoders reject it; the device refuses any device-to-host type')
    add('bad_nack_code', wire_of_raw(raw_frame(1, 0x85, struct.pack('<HBB', 1, 1, 99))), 'field',
        nack={'cmd_seq': 1, 'cmd_type': 0x85, 'error': 'UNKNOWN_TYPE'})
    add('cobs_zero_code', '0000', 'empty',
        note='two delimiters: an empty frame, ignored by stream decoders (not counted)')
    return out


def stream_case() -> dict:
    parts = [
        b'\x00',                                     # leading delimiter (boot flush)
        p.encode(p.Hello('1.0.0', 1, 500, 0)),
        b'\x13\x37\xaa',                             # line noise, then a frame: one bad frame
        p.encode(p.Sample(0, 0, 1, 2, 0.0, None)),
        p.encode(p.Sample(1, 2000, 3, 4, 0.1, 0.5))[:-4],  # cut off, runs into the next frame
        p.encode(p.Sample(2, 4000, 5, 6, 0.2, 1.0)),
        bytes(range(1, 101)) + b'\x00',              # oversize
        p.encode(p.Status(5000, True, 1.0, 0.9, 0.3, False, 0, 0, 1, 1.0)),
        bytes.fromhex(wire_of_raw(raw_frame(2, 0x03, b'\x05\x00'))),  # wrong version
        p.encode(p.Ack(1, 3)),
    ]
    data = b''.join(parts)
    d = p.Decoder()
    frames = d.feed(data)
    d2 = p.Decoder()
    frames2 = [f for i in range(len(data)) for f in d2.feed(data[i:i + 1])]
    assert frames == frames2
    return {'wire': data.hex(), 'frames': [type(f).__name__ for f in frames],
            'frames_ok': d.frames_ok, 'crc_errors': d.crc_errors,
            'framing_errors': d.framing_errors, 'bytes_discarded': d.bytes_discarded}


def cobs_vectors() -> list[dict]:
    # The examples of Cheshire & Baker / Wikipedia "Consistent Overhead Byte Stuffing".
    cases = [b'\x00', b'\x00\x00', b'\x00\x11\x00', b'\x11\x22\x00\x33', b'\x11\x22\x33\x44',
             b'\x11\x00\x00\x00', bytes(range(1, 255)), bytes(range(0, 255)),
             bytes(range(1, 256)), bytes(range(2, 256)) + b'\x00',
             bytes(range(3, 256)) + b'\x00\x01', b'']
    return [{'raw': c.hex(), 'encoded': p.cobs_encode(c).hex()} for c in cases]


def main() -> None:
    doc = {
        'description': 'Golden frames of the batwing serial protocol (PROTOCOL.md), shared by '
                       'the Python and the C++ codec tests. Generated by make_vectors.py.',
        'protocol_version': p.PROTOCOL_VERSION,
        'max_raw_frame': p.MAX_RAW_FRAME,
        'max_encoded_frame': p.MAX_ENCODED_FRAME,
        'crc': [{'algorithm': 'CRC-16/CCITT-FALSE', 'input_hex': b'123456789'.hex(),
                 'crc': 0x29B1},
                {'algorithm': 'CRC-16/CCITT-FALSE', 'input_hex': '', 'crc': 0xFFFF}],
        'cobs': cobs_vectors(),
        'frames': [{'name': n, 'type': type(f).__name__, 'type_id': int(f.TYPE),
                    'fields': fields(p.decode_frame(p.encode(f))), 'payload': payload_ints(f),
                    'wire': p.encode(f).hex()} for n, f in FRAMES],
        'must_fail': must_fail(),
        'stream': stream_case(),
    }
    for fr in doc['frames']:  # every golden frame round-trips exactly
        f = p.decode_frame(bytes.fromhex(fr['wire']))
        assert fields(f) == fr['fields'], (fr['name'], fields(f), fr['fields'])
    for mf in doc['must_fail']:
        if mf['reason'] == 'empty':
            continue
        try:
            p.decode_frame(bytes.fromhex(mf['wire']))
        except p.DecodeError as e:
            assert e.reason == mf['reason'], (mf['name'], e.reason)
        else:
            raise AssertionError(mf['name'])
    OUT.write_text(json.dumps(doc, indent=1) + '\n')
    print(f'wrote {OUT}')


if __name__ == '__main__':
    main()
