"""The interface package: built, importable in rclpy, byte-identical through rclpy and rosbags."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from batwing_testing import INSTALL, ROOT

MSG_DIR = ROOT / 'src' / 'batwing_msgs' / 'msg'
MSG_NAMES = sorted(p.stem for p in MSG_DIR.glob('*.msg'))


def test_interface_package_is_built_with_every_message():
    installed = INSTALL / 'batwing_msgs' / 'share' / 'batwing_msgs' / 'msg'
    assert MSG_NAMES, 'no .msg files found'
    for name in MSG_NAMES:
        assert (installed / f'{name}.msg').is_file(), f'{name}.msg not installed'
        assert (installed / f'{name}.idl').is_file(), f'{name}.idl not generated'


@pytest.mark.parametrize('name', MSG_NAMES)
def test_each_message_opens_with_a_comment_fixing_units(name):
    text = (MSG_DIR / f'{name}.msg').read_text()
    head = text.lstrip().splitlines()[:12]
    assert head[0].startswith('#'), f'{name}.msg does not open with a comment'
    assert any('unit' in line.lower() for line in head), f'{name}.msg: no units in its header'


def _filled(msg_class):
    """An instance with every field set to a non-default value (recursively)."""
    msg = msg_class()
    for i, (field, ftype) in enumerate(msg.get_fields_and_field_types().items()):
        setattr(msg, field, _value_for(ftype, getattr(msg, field), i))
    return msg


def _value_for(ftype: str, current, i: int):
    import array
    if ftype == 'boolean':
        return True
    if ftype in ('float', 'double'):
        return 1.25 + i
    if ftype.startswith(('int', 'uint', 'octet', 'byte')):
        return 3 + i
    if ftype == 'string':
        return f'value {i} µ'
    if ftype.startswith('sequence<'):
        inner = ftype[len('sequence<'):-1]
        if inner in ('double', 'float'):
            return array.array('d' if inner == 'double' else 'f', [0.5, -1.5, math.pi])
        if '/' in inner:  # a sequence of messages, e.g. builtin_interfaces/Time
            import importlib
            pkg, name = inner.split('/')
            item_class = getattr(importlib.import_module(f'{pkg}.msg'), name)
            return [_value_for(inner, item_class(), i + k) for k in range(3)]
        return [_value_for(inner, None, i + k) for k in range(3)]
    if '[' in ftype and ftype.endswith(']'):  # fixed array, e.g. double[4]
        import numpy as np
        n = len(current)
        return np.arange(n, dtype=current.dtype) + 0.5 + i
    # nested message
    for j, (field, sub) in enumerate(current.get_fields_and_field_types().items()):
        setattr(current, field, _value_for(sub, getattr(current, field), i + j))
    return current


@pytest.fixture(scope='module')
def typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in MSG_DIR.glob('*.msg'):
        types.update(get_types_from_msg(path.read_text(), f'batwing_msgs/msg/{path.stem}'))
    store.register(types)
    return store


_PRIMITIVE_SIZE = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1, 'uint16': 2,
                   'int16': 2, 'uint32': 4, 'int32': 4, 'float': 4, 'uint64': 8, 'int64': 8,
                   'double': 8}


def _padding_positions(msg) -> set[int]:
    """Byte offsets of CDR alignment padding in the serialisation of ``msg`` (independent walk).

    Fast CDR leaves padding bytes uninitialised (they vary with earlier buffers); rosbags writes
    zeros. Everything else must match byte for byte."""
    padding: set[int] = set()
    pos = [0]  # offset within the payload (alignment is relative to the end of the 4-byte header)

    def align(n: int) -> None:
        pad = (-pos[0]) % n
        padding.update(range(4 + pos[0], 4 + pos[0] + pad))
        pos[0] += pad

    def walk(ftype: str, value) -> None:
        if ftype in _PRIMITIVE_SIZE:
            align(_PRIMITIVE_SIZE[ftype])
            pos[0] += _PRIMITIVE_SIZE[ftype]
        elif ftype == 'string':
            align(4)
            pos[0] += 4 + len(value.encode()) + 1
        elif ftype.startswith('sequence<'):
            align(4)
            pos[0] += 4
            for item in value:
                walk(ftype[len('sequence<'):-1], item)
        elif ftype.endswith(']'):
            inner = ftype[:ftype.index('[')]
            for item in value:
                walk(inner, item)
        else:
            for field, sub in value.get_fields_and_field_types().items():
                walk(sub, getattr(value, field))

    for field, ftype in msg.get_fields_and_field_types().items():
        walk(ftype, getattr(msg, field))
    return padding


@pytest.mark.parametrize('name', MSG_NAMES)
def test_message_round_trips_through_rclpy_and_rosbags(name, typestore):
    import importlib

    from rclpy.serialization import deserialize_message, serialize_message
    module = importlib.import_module('batwing_msgs.msg')
    msg_class = getattr(module, name)
    msg = _filled(msg_class)
    data = serialize_message(msg)
    assert deserialize_message(data, msg_class) == msg
    decoded = typestore.deserialize_cdr(data, f'batwing_msgs/msg/{name}')
    again = bytes(typestore.serialize_cdr(decoded, f'batwing_msgs/msg/{name}'))
    assert len(again) == len(data)
    padding = _padding_positions(msg)
    differing = [i for i in range(len(data)) if again[i] != data[i] and i not in padding]
    assert not differing, f'{name}: rosbags bytes differ from rclpy at offsets {differing[:10]}'
    assert all(again[i] == 0 for i in padding), 'rosbags writes zero padding'
    # and back: rclpy reads rosbags' bytes as the same message
    assert deserialize_message(again, msg_class) == msg


def test_round_trip_notices_a_changed_field(typestore):
    """The comparison above is sensitive: a changed value changes the bytes."""
    from batwing_msgs.msg import MotorCurrents
    from rclpy.serialization import serialize_message
    msg = _filled(MotorCurrents)
    data = serialize_message(msg)
    decoded = typestore.deserialize_cdr(data, 'batwing_msgs/msg/MotorCurrents')
    decoded.upstroke_raw_a += 1.0
    again = bytes(typestore.serialize_cdr(decoded, 'batwing_msgs/msg/MotorCurrents'))
    padding = _padding_positions(msg)
    assert [i for i in range(len(data)) if again[i] != data[i] and i not in padding]


def test_message_package_manifest_is_format_3():
    text = (ROOT / 'src' / 'batwing_msgs' / 'package.xml').read_text()
    assert 'format="3"' in text and 'rosidl_interface_packages' in text
    assert Path(ROOT / 'src' / 'batwing_msgs' / 'CMakeLists.txt').is_file()
