"""batwing_common.cdr against rclpy's own serialisation (the generated type support, an
independent implementation of the same CDR): every primitive's offset, the Reader's values and
a Template's rewritten bytes, for random messages of types with nested messages, fixed arrays,
sequences of numbers and of strings, strings of every length mod 8, and every primitive width
(bool, uint8, uint16, uint32, int32, uint64, float32, float64), edge values included."""

from __future__ import annotations

import copy
import math
import random
import struct

import pytest

from batwing_common import cdr
from batwing_testing import message_bits

rosidl = pytest.importorskip('rosidl_parser.definition')
serialization = pytest.importorskip('rclpy.serialization')
geometry = pytest.importorskip('geometry_msgs.msg')
sensor = pytest.importorskip('sensor_msgs.msg')
batwing = pytest.importorskip('batwing_msgs.msg')
diagnostic = pytest.importorskip('diagnostic_msgs.msg')
serialize, deserialize = serialization.serialize_message, serialization.deserialize_message

TYPES = [sensor.JointState, geometry.WrenchStamped, geometry.PointStamped, batwing.MotorCurrents,
         batwing.WingState, sensor.Imu, sensor.BatteryState, batwing.RigStatus]
EDGE_DOUBLES = [0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, -1.7976931348623157e308,
                1e-300, 2.0**53 + 1]
CODE_TYPE = {'?': 'boolean', 'B': 'uint8', 'b': 'int8', 'H': 'uint16', 'h': 'int16',
             'I': 'uint32', 'i': 'int32', 'Q': 'uint64', 'q': 'int64', 'f': 'float', 'd': 'double'}
INT_RANGE = {'uint8': (0, 255), 'int8': (-128, 127), 'uint16': (0, 2**16 - 1),
             'int16': (-2**15, 2**15 - 1), 'uint32': (0, 2**32 - 1),
             'int32': (-2**31, 2**31 - 1), 'uint64': (0, 2**64 - 1),
             'int64': (-2**63, 2**63 - 1)}


def _f32(x: float) -> float:
    return struct.unpack('<f', struct.pack('<f', x))[0]


def _primitive(rng: random.Random, typename: str):
    if typename == 'boolean':
        return rng.random() < 0.5
    if typename in INT_RANGE:
        lo, hi = INT_RANGE[typename]
        return rng.choice([lo, hi, rng.randint(lo, hi)])
    x = rng.choice(EDGE_DOUBLES) if rng.random() < 0.3 else rng.uniform(-1e3, 1e3)
    if typename == 'float':                  # float32: a value it holds exactly
        return _f32(x) if abs(x) < 3e38 else math.copysign(math.inf, x)
    return x


def _string(rng: random.Random) -> str:
    return ''.join(rng.choice('abc\u00e9_') for _ in range(rng.randint(0, 13)))


def _fill(rng: random.Random, msg) -> None:
    """Random values in every field of ``msg``, read from the type's own definition."""
    for (name, _), t in zip(msg.get_fields_and_field_types().items(), msg.SLOT_TYPES):
        if isinstance(t, rosidl.NamespacedType):
            _fill(rng, getattr(msg, name))
        elif isinstance(t, rosidl.BasicType):
            setattr(msg, name, _primitive(rng, t.typename))
        elif isinstance(t, rosidl.AbstractGenericString):
            setattr(msg, name, _string(rng))
        elif isinstance(t, rosidl.Array):
            setattr(msg, name, [_primitive(rng, t.value_type.typename) for _ in range(t.size)])
        else:
            n = rng.randint(0, 6)
            if isinstance(t.value_type, rosidl.AbstractGenericString):
                setattr(msg, name, [_string(rng) for _ in range(n)])
            else:
                setattr(msg, name, [_primitive(rng, t.value_type.typename) for _ in range(n)])


def _random(rng: random.Random, T):
    m = T()
    _fill(rng, m)
    if hasattr(m, 'header'):            # a stamp in range
        m.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
        m.header.stamp.nanosec = rng.randint(0, 999_999_999)
    return m


def _get(msg, path: str):
    for part in path.split('.'):
        name, _, idx = part.partition('[')
        msg = getattr(msg, name)
        if idx:
            msg = msg[int(idx[:-1])]
    return msg.item() if hasattr(msg, 'item') else msg


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack('<d', a) == struct.pack('<d', b) or (math.isnan(a) and math.isnan(b))
    return a == b


def _cases(n: int = 40, seed: int = 5):
    rng = random.Random(seed)
    for T in TYPES:
        for _ in range(n):
            yield rng, _random(rng, T)


def test_every_primitive_is_where_rclpy_serialised_it():
    phases = {}
    for _, m in _cases():
        data = serialize(m)
        offsets = cdr.layout(type(m)).offsets(data)
        for path, (at, code, _) in offsets.items():
            got = struct.unpack_from('<' + code, data, at)[0]
            assert _same(got, _get(m, path)), (type(m).__name__, path)
            phases.setdefault(type(m).__name__, set()).add((at - 4) % 8)
        for it in cdr.layout(type(m)).items[:12]:      # offset_of walks to one field
            if it.kind == 'p':
                assert cdr.layout(type(m)).offset_of(it.path)(data) == offsets[it.path][0]
        # and nothing is missing: the sequences' lengths are the message's
        if isinstance(m, sensor.JointState):
            assert sum(p.startswith('position[') for p in offsets) == len(m.position)
    assert all(len(p) > 1 for p in phases.values())      # the strings moved the fields about


def test_the_reader_gives_the_chosen_fields():
    for rng, m in _cases(seed=9):
        lay = cdr.layout(type(m))
        prims = [it.path for it in lay.items if it.kind == 'p']
        chosen = sorted(rng.sample(prims, rng.randint(1, len(prims))), key=prims.index)
        got = cdr.Reader(type(m), chosen).read(serialize(m))
        assert len(got) == len(chosen)
        for path, v in zip(chosen, got):
            assert _same(v, _get(m, path)), (type(m).__name__, path)


def _set(msg, path: str, value) -> None:
    *head, last = path.split('.')
    for part in head:
        name, _, idx = part.partition('[')
        msg = getattr(msg, name)
        if idx:
            msg = msg[int(idx[:-1])]
    name, _, idx = last.partition('[')
    if idx:
        getattr(msg, name)[int(idx[:-1])] = value
    else:
        setattr(msg, name, value)


def test_a_template_rewritten_reads_as_the_changed_message():
    """Chosen fields (sequence elements included) set to new values: rclpy reads the bytes as
    the prototype with those fields changed, every other field as it was."""
    for rng, proto in _cases(seed=13):
        t = cdr.Template.of(proto)
        offsets = cdr.layout(type(proto)).offsets(t.buffer)
        paths = list(offsets)
        chosen = sorted(rng.sample(paths, rng.randint(1, len(paths))), key=paths.index)
        put = t.setter(chosen)
        want = copy.deepcopy(proto)
        for _ in range(3):
            values = [_primitive(rng, CODE_TYPE[offsets[p][1]]) for p in chosen]
            for path, v in zip(chosen, values):
                _set(want, path, v)
            put(*values)
            back = deserialize(bytes(t.buffer), type(proto))
            assert message_bits(back) == message_bits(want), (type(proto).__name__, chosen)


def test_bad_bytes_and_unsupported_types_are_cdr_errors():
    m = _random(random.Random(3), batwing.MotorCurrents)
    data = serialize(m)
    reader = cdr.Reader(batwing.MotorCurrents, ['header.stamp.sec', 'flap_phase_rad'])
    for cut in range(len(data)):
        with pytest.raises(cdr.CdrError):
            reader.read(data[:cut])
    with pytest.raises(cdr.CdrError, match='little-endian'):
        reader.read(b'\x00\x00' + data[2:])
    bad = bytearray(data)
    bad[12:16] = (10**6).to_bytes(4, 'little')            # frame_id past the end
    with pytest.raises(cdr.CdrError, match='runs past the end'):
        reader.read(bytes(bad))
    with pytest.raises(cdr.CdrError, match='sequence of NamespacedType'):
        cdr.layout(diagnostic.DiagnosticArray)
    with pytest.raises(cdr.CdrError, match='not in message order'):
        cdr.Reader(batwing.MotorCurrents, ['flap_phase_rad', 'seq'])
    with pytest.raises(cdr.CdrError, match="'nope' is not a primitive"):
        cdr.Template.of(m).setter(['nope'])
    js = sensor.JointState(position=[1.0, 2.0])
    with pytest.raises(cdr.CdrError, match=r"'position\[2\]' is not a primitive"):
        cdr.Template.of(js).setter(['position[2]'])
