"""batwing_msgs/MotorCurrents as CDR bytes: its fields read from, and written into, the
serialised message without a Python message object. The one fast path of this message type
(driver_node's rig samples, sim_node's twin samples and its reading of the rig's,
analysis_node's inputs and low-pass copies), on :mod:`batwing_common.cdr`: the layout comes
from MotorCurrents' own definition, not from a copy of it.

A 1 kHz stream of these costs rclpy a message conversion at every publish and every take
(~10-25 µs each, most of driver_node's and analysis_node's per-sample CPU besides the DDS
write). The *fixed block* is every field after ``source`` (the last string), in message order
(:class:`Fixed`): a read or a write of it is one ``struct`` call at an offset given by the two
strings' lengths. ``test_common_currents_cdr`` checks every function against rclpy's
``serialize_message`` / ``deserialize_message`` of the generated type.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from batwing_msgs.msg import MotorCurrents

from batwing_common import cdr
from batwing_common.cdr import CdrError, ENCAPSULATION_LE

__all__ = ['CdrError', 'ENCAPSULATION_LE', 'FIXED_FIELDS', 'Fixed', 'Template', 'fixed_offset',
           'read', 'with_filtered']

_LAYOUT = cdr.layout(MotorCurrents)
_STRINGS = [i for i, it in enumerate(_LAYOUT.items) if it.kind != 'p']
#: the fields after the last string, in message order (MotorCurrents.msg)
FIXED_FIELDS = tuple(it.path for it in _LAYOUT.items[_STRINGS[-1] + 1:])
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')
_INTS = set('?BbHhIiQq')

#: The fixed block of a MotorCurrents, in message order (seq, device_time_s, the raw and
#: filtered currents, filter_cutoff_hz, filter_order, motor_duty, flap_phase_rad)
Fixed = NamedTuple('Fixed', [(p, int if it.code in _INTS else float) for p, it in zip(
    FIXED_FIELDS, _LAYOUT.items[_STRINGS[-1] + 1:])])     # type: ignore[misc]
_READER = cdr.Reader(MotorCurrents, _STAMP + FIXED_FIELDS)
_FIXED_AT = _LAYOUT.offset_of(FIXED_FIELDS[0])


def fixed_offset(data: bytes | bytearray | memoryview) -> int:
    """Byte offset (in ``data``, header included) of the fixed block: after the two strings."""
    return _FIXED_AT(data)


def read(data: bytes | bytearray | memoryview) -> tuple[int, int, Fixed]:
    """(header.stamp.sec, header.stamp.nanosec, the fixed block) of a serialised
    MotorCurrents."""
    v = _READER.read(data)
    return v[0], v[1], Fixed._make(v[2:])


def with_filtered(data: bytes | bytearray, upstroke_a: float, downstroke_a: float,
                  cutoff_hz: float, order: int) -> bytes:
    """A copy of the serialised message with other filtered currents and filter settings."""
    buf = bytearray(data)
    _, _, filtered, settings = _runs(buf)
    _put(buf, filtered, (upstroke_a, downstroke_a))
    _put(buf, settings, (cutoff_hz, order))
    return bytes(buf)


#: the fixed block's offset -> the runs of each setter (cdr.Template.runs): the offsets depend
#: only on the two strings' lengths
_RUNS: dict[int, tuple[tuple, ...]] = {}
_SETS = (_STAMP, FIXED_FIELDS, ('upstroke_filtered_a', 'downstroke_filtered_a'),
         ('filter_cutoff_hz', 'filter_order'))


def _runs(buffer: bytearray) -> tuple[tuple, ...]:
    at = fixed_offset(buffer)
    got = _RUNS.get(at)
    if got is None:
        t = cdr.Template(MotorCurrents, buffer)
        got = _RUNS[at] = tuple(t.runs(fields) for fields in _SETS)
    return got


def _put(buf: bytearray, runs: tuple, values: Any) -> None:
    if len(runs) == 1:                  # the usual case: one struct call
        pack_into, at, _, _ = runs[0]
        pack_into(buf, at, *values)
        return
    for pack_into, at, lo, hi in runs:
        pack_into(buf, at, *values[lo:hi])


class Template:
    """One serialised MotorCurrents, its fields rewritten in place: the stream's constant
    fields (frame_id, source, filter settings) stay as in the bytes it was built from.
    ``bytes(template.buffer)`` (or the buffer itself) is what ``Publisher.publish`` takes."""

    __slots__ = ('buffer', '_stamp', '_fixed', '_filtered', '_filter')

    def __init__(self, data: bytes | bytearray) -> None:
        self.buffer = bytearray(data)
        self._stamp, self._fixed, self._filtered, self._filter = _runs(self.buffer)

    def set_stamp(self, sec: int, nanosec: int) -> None:
        _put(self.buffer, self._stamp, (sec, nanosec))

    def set_fixed(self, f: Fixed | tuple) -> None:
        """Every field of the fixed block (in :class:`Fixed`'s order)."""
        _put(self.buffer, self._fixed, f)

    def set_filtered(self, upstroke_a: float, downstroke_a: float) -> None:
        _put(self.buffer, self._filtered, (upstroke_a, downstroke_a))

    def set_filter(self, cutoff_hz: float, order: int) -> None:
        _put(self.buffer, self._filter, (cutoff_hz, order))
