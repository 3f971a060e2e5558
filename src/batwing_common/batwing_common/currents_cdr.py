"""batwing_msgs/MotorCurrents as CDR bytes: its fields read from, and written into, the
serialised message, without a Python message object (ROS-free: ``struct`` only).

A 1 kHz stream of these costs rclpy a message conversion at every publish and every take
(~10-25 µs each, most of driver_node's and analysis_node's per-sample CPU besides the DDS
write). The layout is plain little-endian CDR as the ROS 2 middlewares write it (XCDR1,
encapsulation ``00 01 00 00``; each primitive aligned to its size from the end of the 4-byte
encapsulation header)::

    header.stamp.sec int32, .nanosec uint32, header.frame_id string,
    source string, seq uint32, device_time_s float64,
    upstroke_raw_a, downstroke_raw_a, upstroke_filtered_a, downstroke_filtered_a float64,
    filter_cutoff_hz float32, filter_order uint8, motor_duty float32, flap_phase_rad float64

(a string: uint32 length including its NUL, then the bytes). Everything after ``source``
(the *fixed block*) has one layout per alignment of its start, so a read or a write is one
``struct`` call at an offset given by the two strings' lengths. The constants of
MotorCurrents.msg are not serialised. ``test_common_currents_cdr`` checks every function
against rclpy's ``serialize_message`` / ``deserialize_message`` of the generated type.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

ENCAPSULATION_LE = b'\x00\x01\x00\x00'
_HDR = 4                               # encapsulation header; alignment counts from its end
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F64x2 = struct.Struct('<2d')
_F32 = struct.Struct('<f')
_U8 = struct.Struct('<B')


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR MotorCurrents (truncated, another encoding)."""


class Fixed(NamedTuple):
    """The fixed block of a MotorCurrents, in message order."""

    seq: int
    device_time_s: float
    upstroke_raw_a: float
    downstroke_raw_a: float
    upstroke_filtered_a: float
    downstroke_filtered_a: float
    filter_cutoff_hz: float
    filter_order: int
    motor_duty: float
    flap_phase_rad: float


def _align(o: int, n: int) -> int:
    return (o + n - 1) // n * n


def _fixed_layout(start: int) -> tuple[struct.Struct, dict[str, int]]:
    """The fixed block's Struct (pads included) and each field's offset from its start, for a
    block whose first byte is at payload offset ``start`` (a multiple of 4)."""
    fmt, o, at = ['<'], start, {}
    for name, code, size in (('seq', 'I', 4), ('device_time_s', 'd', 8),
                             ('upstroke_raw_a', 'd', 8), ('downstroke_raw_a', 'd', 8),
                             ('upstroke_filtered_a', 'd', 8), ('downstroke_filtered_a', 'd', 8),
                             ('filter_cutoff_hz', 'f', 4), ('filter_order', 'B', 1),
                             ('motor_duty', 'f', 4), ('flap_phase_rad', 'd', 8)):
        a = _align(o, size)
        if a > o:
            fmt.append(f'{a - o}x')
        at[name] = a - start
        fmt.append(code)
        o = a + size
    return struct.Struct(''.join(fmt)), at


_LAYOUTS = {m: _fixed_layout(m) for m in (0, 4)}    # by the block's start mod 8


def fixed_offset(data: bytes | bytearray | memoryview) -> int:
    """Byte offset (in ``data``, header included) of the fixed block: after the two strings."""
    n = len(data)
    if n < _HDR + 12 or bytes(data[:2]) != ENCAPSULATION_LE[:2]:
        raise CdrError(f'not little-endian CDR of a MotorCurrents ({n} bytes, '
                       f'header {bytes(data[:4]).hex() or "none"})')
    o = 8                                             # after the stamp
    for field in ('header.frame_id', 'source'):
        if _HDR + o + 4 > n:
            raise CdrError(f'MotorCurrents CDR truncated in {field} ({n} bytes)')
        (length,) = _U32.unpack_from(data, _HDR + o)
        o = _align(o + 4 + length, 4)
        if _HDR + o > n:
            raise CdrError(f'MotorCurrents CDR: {field} of {length} bytes runs past the end '
                           f'({n} bytes)')
    st, _ = _LAYOUTS[o % 8]
    if _HDR + o + st.size > n:
        raise CdrError(f'MotorCurrents CDR truncated in its fixed fields ({n} bytes, '
                       f'{_HDR + o + st.size} needed)')
    return _HDR + o


def read(data: bytes | bytearray | memoryview) -> tuple[int, int, Fixed]:
    """(header.stamp.sec, header.stamp.nanosec, the fixed block) of a serialised
    MotorCurrents."""
    at = fixed_offset(data)
    sec, nsec = _STAMP.unpack_from(data, _HDR)
    return sec, nsec, Fixed._make(_LAYOUTS[(at - _HDR) % 8][0].unpack_from(data, at))


def with_filtered(data: bytes | bytearray, upstroke_a: float, downstroke_a: float,
                  cutoff_hz: float, order: int) -> bytes:
    """A copy of the serialised message with other filtered currents and filter settings."""
    t = Template(data)
    t.set_filtered(upstroke_a, downstroke_a)
    t.set_filter(cutoff_hz, order)
    return bytes(t.buffer)


class Template:
    """One serialised MotorCurrents, its fields rewritten in place: the stream's constant
    fields (frame_id, source, filter settings) stay as in the bytes it was built from.
    ``bytes(template.buffer)`` (or the buffer itself) is what ``Publisher.publish`` takes."""

    __slots__ = ('buffer', '_at', '_fixed', '_off')

    def __init__(self, data: bytes | bytearray) -> None:
        self.buffer = bytearray(data)
        self._at = fixed_offset(self.buffer)
        self._fixed, self._off = _LAYOUTS[(self._at - _HDR) % 8]

    def set_stamp(self, sec: int, nanosec: int) -> None:
        _STAMP.pack_into(self.buffer, _HDR, sec, nanosec)

    def set_fixed(self, f: Fixed | tuple) -> None:
        """Every field of the fixed block (in :class:`Fixed`'s order)."""
        self._fixed.pack_into(self.buffer, self._at, *f)

    def set_filtered(self, upstroke_a: float, downstroke_a: float) -> None:
        _F64x2.pack_into(self.buffer, self._at + self._off['upstroke_filtered_a'],
                         upstroke_a, downstroke_a)

    def set_filter(self, cutoff_hz: float, order: int) -> None:
        _F32.pack_into(self.buffer, self._at + self._off['filter_cutoff_hz'], cutoff_hz)
        _U8.pack_into(self.buffer, self._at + self._off['filter_order'], order)
