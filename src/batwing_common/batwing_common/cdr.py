"""A ROS 2 message's fields read from, and written into, its serialised CDR bytes, with the
layout taken from the message type's own definition (its generated ``SLOT_TYPES``): one fast
path for any message type, no layout written by hand.

Why: rclpy converts a message object to C and serialises it at every ``publish`` (and
deserialises and converts back at every take): 10-25 µs a message, most of a 1 kHz node's
CPU besides the DDS write. A node that publishes the same message type at a high rate instead
keeps one serialised message (:class:`Template`, built from ``serialize_message`` of a message
holding the stream's constant fields) and rewrites only the fields that change, at their byte
offsets, then publishes the bytes (``Publisher.publish(bytes)``). :class:`Reader` reads
chosen fields of incoming bytes (``raw=True`` subscriptions) the same way.

The layout is plain little-endian CDR as the ROS 2 middlewares write it (XCDR1, encapsulation
``00 01 00 00``; each primitive aligned to its size, at most 8, counted from the end of the
4-byte encapsulation header; a string is a uint32 length including its NUL, then the bytes; a
sequence a uint32 count, then its elements; fixed arrays and nested messages inline). Fields
are named by path: ``header.stamp.sec``, ``wrench.force.x``, ``q[2]`` (an element of a fixed
array), ``position[0]`` (an element of a sequence, in the bytes at hand). Sequences of
messages and wide strings are not supported (:class:`CdrError` names the field).
``test_common_cdr`` checks every function against rclpy's ``serialize_message`` /
``deserialize_message`` of the generated types (an independent implementation of the same
CDR).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import importlib
import operator
import struct
from typing import Any, NamedTuple

from rosidl_parser import definition as idl

ENCAPSULATION_LE = b'\x00\x01\x00\x00'
_HDR = 4                     # encapsulation header; alignment counts from its end
_U32 = struct.Struct('<I')
#: rosidl basic type -> struct code (size = alignment)
_CODES = {'boolean': '?', 'uint8': 'B', 'int8': 'b', 'int16': 'h',
          'uint16': 'H', 'int32': 'i', 'uint32': 'I', 'int64': 'q', 'uint64': 'Q',
          'float': 'f', 'double': 'd'}


class CdrError(ValueError):
    """Bytes that are not little-endian CDR of the message type (truncated, another encoding),
    or a field or type this module does not handle."""


class _Item(NamedTuple):
    """One step of a type's flattened layout, in serialisation order."""

    path: str
    kind: str          # 'p' primitive, 's' string, 'q' sequence of primitives, 'S' of strings
    code: str          # struct code of the primitive (of the elements for 'q')


def _code(t: Any, where: str) -> str:
    try:
        return _CODES[t.typename]
    except KeyError:
        raise CdrError(f'{where}: type {t.typename!r} is not supported') from None


def _message_class(t: Any) -> type:
    return getattr(importlib.import_module('.'.join(t.namespaces)), t.name)


def _flatten(t: Any, path: str, out: list[_Item], where: str) -> None:
    if isinstance(t, idl.BasicType):
        out.append(_Item(path, 'p', _code(t, where)))
    elif isinstance(t, (idl.UnboundedString, idl.BoundedString)):
        out.append(_Item(path, 's', ''))
    elif isinstance(t, idl.NamespacedType):
        cls = _message_class(t)
        for (name, _), sub in zip(cls.get_fields_and_field_types().items(), cls.SLOT_TYPES):
            _flatten(sub, f'{path}.{name}' if path else name, out, where)
    elif isinstance(t, idl.Array):
        for i in range(t.size):
            _flatten(t.value_type, f'{path}[{i}]', out, where)
    elif isinstance(t, idl.AbstractSequence):
        v = t.value_type
        if isinstance(v, idl.BasicType):
            out.append(_Item(path, 'q', _code(v, where)))
        elif isinstance(v, (idl.UnboundedString, idl.BoundedString)):
            out.append(_Item(path, 'S', ''))
        else:
            raise CdrError(f'{where}: field {path!r}: a sequence of {type(v).__name__} is not '
                           f'supported')
    else:
        raise CdrError(f'{where}: field {path!r}: type {type(t).__name__} is not supported')


def _align(o: int, n: int) -> int:
    return (o + n - 1) // n * n


class _Run(NamedTuple):
    """Consecutive primitives (no string or sequence between): one struct call per phase."""

    first: int          # index of its first item in the layout
    codes: tuple[str, ...]


class Layout:
    """The CDR layout of one message type: its fields flattened in serialisation order, and
    the byte offset of every primitive in given bytes (:meth:`offsets`)."""

    def __init__(self, msg_type: type) -> None:
        self.msg_type = msg_type
        name = f'{msg_type.__module__}.{msg_type.__name__}'
        items: list[_Item] = []
        for (field, _), t in zip(msg_type.get_fields_and_field_types().items(),
                                 msg_type.SLOT_TYPES):
            _flatten(t, field, items, name)
        self.name = name
        self.items = tuple(items)
        # the plan: runs of primitives and the variable items between them
        plan: list[_Run | _Item] = []
        for i, it in enumerate(self.items):
            if it.kind == 'p':
                if plan and isinstance(plan[-1], _Run):
                    r = plan[-1]
                    plan[-1] = _Run(r.first, r.codes + (it.code,))
                else:
                    plan.append(_Run(i, (it.code,)))
            else:
                plan.append(it)
        self._plan = tuple(plan)
        self._run_layouts: dict[tuple[int, int], tuple[struct.Struct, tuple[int, ...]]] = {}

    def _run_layout(self, run: _Run, phase: int) -> tuple[struct.Struct, tuple[int, ...]]:
        """(Struct of the run with its pads, each primitive's offset from the run's start) for
        a run starting at payload offset ``phase`` mod 8 (before its first alignment)."""
        key = (run.first, phase)
        got = self._run_layouts.get(key)
        if got is None:
            fmt, o, at = ['<'], phase, []
            for code in run.codes:
                size = struct.calcsize(code)
                a = _align(o, min(size, 8))
                if a > o:
                    fmt.append(f'{a - o}x')
                at.append(a - phase)
                fmt.append(code)
                o = a + size
            got = self._run_layouts[key] = (struct.Struct(''.join(fmt)), tuple(at))
        return got

    def _check(self, data: bytes | bytearray | memoryview) -> int:
        n = len(data)
        if n < _HDR or data[0] != 0 or data[1] != 1:
            raise CdrError(f'not little-endian CDR of a {self.msg_type.__name__} ({n} bytes, '
                           f'header {bytes(data[:4]).hex() or "none"})')
        return n

    def _string_end(self, data: Any, o: int, n: int, path: str) -> int:
        """Payload offset after the string whose length field is at payload offset ``o``."""
        o = _align(o, 4)
        if _HDR + o + 4 > n:
            raise CdrError(f'{self.msg_type.__name__} CDR truncated in {path} ({n} bytes)')
        (length,) = _U32.unpack_from(data, _HDR + o)
        o += 4 + length
        if _HDR + o > n:
            raise CdrError(f'{self.msg_type.__name__} CDR: {path} of {length} bytes runs past '
                           f'the end ({n} bytes)')
        return o

    def skip(self, step: _Item, data: Any, o: int, n: int) -> tuple[int, int]:
        """(payload offset after the string or sequence ``step`` whose first byte would be at
        payload offset ``o``, payload offset of its elements; for a string, of its length)."""
        if step.kind == 's':
            return self._string_end(data, o, n, step.path), o
        o = _align(o, 4)
        if _HDR + o + 4 > n:
            raise CdrError(f'{self.msg_type.__name__} CDR truncated in {step.path} '
                           f'({n} bytes)')
        (count,) = _U32.unpack_from(data, _HDR + o)
        o += 4
        if step.kind == 'S':
            first = o
            for k in range(count):
                o = self._string_end(data, o, n, f'{step.path}[{k}]')
            return o, first
        size = struct.calcsize(step.code)
        if count:
            o = _align(o, min(size, 8))
        first = o
        o += count * size
        if _HDR + o > n:
            raise CdrError(f'{self.msg_type.__name__} CDR: {step.path} of {count} elements '
                           f'runs past the end ({n} bytes)')
        return o, first

    def offsets(self, data: bytes | bytearray | memoryview
                ) -> dict[str, tuple[int, str, int]]:
        """Every primitive's path -> (absolute byte offset, struct code, group) in ``data``,
        in message order; the elements of the sequences in ``data`` included
        (``position[0]``, ...). Primitives of one group (a run between strings and
        sequences, or one sequence's elements) have only pad bytes between them. Raises
        CdrError for bytes too short for the message."""
        n = self._check(data)
        out: dict[str, tuple[int, str, int]] = {}
        o = 0
        for g, step in enumerate(self._plan):
            if isinstance(step, _Run):
                st, rel = self._run_layout(step, o % 8)
                if _HDR + o + st.size > n:
                    raise CdrError(f'{self.msg_type.__name__} CDR truncated at '
                                   f'{self.items[step.first].path} ({n} bytes, '
                                   f'{_HDR + o + st.size} needed)')
                for j, r in enumerate(rel):
                    it = self.items[step.first + j]
                    out[it.path] = (_HDR + o + r, it.code, g)
                o += st.size
                continue
            end, first = self.skip(step, data, o, n)
            if step.kind == 'q':
                size = struct.calcsize(step.code)
                for k in range((end - first) // size):
                    out[f'{step.path}[{k}]'] = (_HDR + first + k * size, step.code, g)
            o = end
        return out


    def offset_of(self, path: str) -> Callable[[bytes | bytearray | memoryview], int]:
        """``at(data)``: the absolute byte offset in ``data`` of the primitive ``path``
        (outside sequences); only the bytes before it are walked (CdrError: too short)."""
        steps: list[tuple] = []
        for step in self._plan:
            if isinstance(step, _Run):
                where = [j for j in range(len(step.codes))
                         if self.items[step.first + j].path == path]
                layouts = tuple(self._run_layout(step, ph) for ph in range(8))
                if where:
                    j = where[0]
                    size = struct.calcsize(step.codes[j])
                    steps.append((2, tuple((r[j], r[j] + size) for _, r in layouts)))
                    break
                steps.append((0, tuple(st.size for st, _ in layouts)))
            else:
                steps.append((1, step))
        else:
            raise CdrError(f'{self.name}: {path!r} is not a primitive field outside a '
                           f'sequence')
        name = self.msg_type.__name__

        def at(data: bytes | bytearray | memoryview) -> int:
            n = self._check(data)
            o = 0
            for kind, arg in steps:
                if kind == 0:
                    o += arg[o & 7]
                elif kind == 1 and arg.kind == 's' and _HDR + ((o + 3) & ~3) + 4 <= n:
                    o = (o + 3) & ~3                    # a string, walked here
                    o += 4 + _U32.unpack_from(data, _HDR + o)[0]
                elif kind == 1:
                    o = self.skip(arg, data, o, n)[0]
                else:
                    rel, end = arg[o & 7]
                    if _HDR + o + end > n:
                        raise CdrError(f'{name} CDR truncated at {path} ({n} bytes)')
                    return _HDR + o + rel
            raise AssertionError('unreachable')      # the plan ends with the field's run
        return at


_LAYOUTS: dict[type, Layout] = {}


def layout(msg_type: type) -> Layout:
    """The (cached) layout of a message type."""
    got = _LAYOUTS.get(msg_type)
    if got is None:
        got = _LAYOUTS[msg_type] = Layout(msg_type)
    return got


class Reader:
    """Chosen primitive fields (outside sequences) of serialised messages of one type:
    ``read(data)`` is their values as a tuple, in message order. Only the bytes up to the
    last of them are read (and must be there)."""

    __slots__ = ('_lay', '_steps')

    def __init__(self, msg_type: type, fields: Sequence[str]) -> None:
        lay = self._lay = layout(msg_type)
        index = {it.path: i for i, it in enumerate(lay.items) if it.kind == 'p'}
        idx = []
        for f in fields:
            if f not in index:
                raise CdrError(f'{lay.name}: {f!r} is not a primitive field outside a '
                               f'sequence (fields: {", ".join(index)})')
            idx.append(index[f])
        if idx != sorted(set(idx)):
            raise CdrError(f'{lay.name}: fields not in message order, or repeated: '
                           f'{list(fields)}')
        upto = idx[-1] + 1 if idx else 0
        # the plan up to the last chosen field: (0, the run's Struct per phase mod 8, a getter
        # of its chosen values or None, its first field) or (1, string or sequence item)
        steps: list[tuple] = []
        for step in lay._plan:
            if isinstance(step, _Run):
                if step.first >= upto:
                    break
                inside = [i - step.first for i in idx
                          if step.first <= i < step.first + len(step.codes)]
                get = None if not inside else (
                    operator.itemgetter(*inside) if len(inside) > 1 else
                    (lambda v, j=inside[0]: (v[j],)))
                steps.append((0, tuple(lay._run_layout(step, ph)[0] for ph in range(8)), get,
                              lay.items[step.first].path))
            else:            # 1: a string (walked here), 2: a sequence (Layout.skip)
                steps.append((1 if step.kind == 's' else 2, step, None, step.path))
        self._steps = tuple(steps)

    def read(self, data: bytes | bytearray | memoryview) -> tuple:
        """The chosen fields' values in ``data`` (CdrError: not this type's CDR)."""
        lay = self._lay
        n = lay._check(data)
        out: list = []
        o = 0
        for kind, structs, get, path in self._steps:
            if kind == 0:
                st = structs[o & 7]
                if _HDR + o + st.size > n:
                    raise CdrError(f'{lay.msg_type.__name__} CDR truncated at {path} '
                                   f'({n} bytes, {_HDR + o + st.size} needed)')
                if get is not None:
                    out += get(st.unpack_from(data, _HDR + o))
                o += st.size
            elif kind == 1:                       # a string: its length, then its bytes
                a = (o + 3) & ~3
                if _HDR + a + 4 > n:
                    raise CdrError(f'{lay.msg_type.__name__} CDR truncated in {path} '
                                   f'({n} bytes)')
                length = _U32.unpack_from(data, _HDR + a)[0]
                o = a + 4 + length
                if _HDR + o > n:
                    raise CdrError(f'{lay.msg_type.__name__} CDR: {path} of {length} bytes '
                                   f'runs past the end ({n} bytes)')
            else:
                o = lay.skip(structs, data, o, n)[0]
        return tuple(out)


class Template:
    """One serialised message (``buffer``), chosen fields rewritten in place; every other
    byte stays as in the bytes it was built from (the stream's constant fields: frame_id,
    names, ...). ``setter(fields)`` gives a function that writes those fields (values in
    message order, one ``struct`` call per run of adjacent ones); ``bytes(template.buffer)``
    is what ``Publisher.publish`` takes. Fields are paths of primitives, the elements of the
    sequences in the bytes included (``position[3]``); a string or a sequence's length does
    not change."""

    __slots__ = ('buffer', 'layout', '_offsets', '_order')

    def __init__(self, msg_type: type, data: bytes | bytearray) -> None:
        self.layout = layout(msg_type)
        self.buffer = bytearray(data)
        self._offsets = self.layout.offsets(self.buffer)
        self._order = {p: k for k, p in enumerate(self._offsets)}

    @classmethod
    def of(cls, message: Any) -> Template:
        """The template of a message object (serialised once by rclpy)."""
        from rclpy.serialization import serialize_message
        return cls(type(message), serialize_message(message))

    def setter(self, fields: Sequence[str]) -> Callable[..., None]:
        """``set(*values)``: write ``fields`` (in message order) into the buffer."""
        runs = self.runs(fields)
        buf = self.buffer
        if len(runs) == 1:
            ((pack_into, at, _, _),) = runs

            def put_one(*values: Any) -> None:
                pack_into(buf, at, *values)
            return put_one

        def put(*values: Any) -> None:
            for pack_into, at, lo, hi in runs:
                pack_into(buf, at, *values[lo:hi])
        return put

    def runs(self, fields: Sequence[str]) -> tuple[tuple, ...]:
        """(pack_into, offset, first value, end value) per run of fields adjacent in the
        message (only pad bytes between them): ``pack_into(buffer, offset, *values[first:end])``
        writes them into any buffer laid out as this one (same strings' and sequences'
        lengths)."""
        order = []
        for f in fields:
            if f not in self._offsets:
                raise CdrError(f'{self.layout.name}: {f!r} is not a primitive field of these '
                               f'bytes (fields: {", ".join(self._offsets)})')
            order.append(self._order[f])
        if not order or order != sorted(set(order)):
            raise CdrError(f'{self.layout.name}: no fields, or not in message order, or '
                           f'repeated: {list(fields)}')
        entries = list(self._offsets.values())
        runs, lo = [], 0
        for i in range(1, len(order) + 1):
            if i < len(order) and order[i] == order[i - 1] + 1 and \
                    entries[order[i]][2] == entries[order[i - 1]][2]:
                continue                       # the next primitive of the same group
            fmt, end = ['<'], entries[order[lo]][0]
            for k in range(lo, i):
                at, code, _ = entries[order[k]]
                if at > end:
                    fmt.append(f'{at - end}x')
                fmt.append(code)
                end = at + struct.calcsize(code)
            runs.append((struct.Struct(''.join(fmt)).pack_into, entries[order[lo]][0], lo, i))
            lo = i
        return tuple(runs)
