"""Bag messages of an older batwing_msgs definition, rewritten in the installed one (no ROS).

A bag keeps the definitions it was recorded with; a batwing message that has since gained a
field (MotorCurrents.source, ReturnMap.stroke, ...) no longer decodes live with the installed
definition, so replaying such a bag as recorded would feed garbage to the graph. For each
such topic :func:`migrator` gives a function ``raw CDR (bag's definition) -> raw CDR (installed
definition)``: fields present in both are kept, new fields get their defaults (0, '', empty),
removed fields are dropped. One rule of meaning: a MotorCurrents of the old definition carried
its source ("rig"/"twin") in ``header.frame_id``; it moves to ``source`` and frame_id is emptied
(MotorCurrents.msg). Topics whose definitions agree are not touched (None).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

MOTOR_CURRENTS = 'batwing_msgs/msg/MotorCurrents'
_INTS = ('int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64', 'byte',
         'char', 'octet')
_NUMPY = {'float32': np.float32, 'float64': np.float64, 'int8': np.int8, 'uint8': np.uint8,
          'int16': np.int16, 'uint16': np.uint16, 'int32': np.int32, 'uint32': np.uint32,
          'int64': np.int64, 'uint64': np.uint64, 'bool': np.bool_, 'byte': np.uint8,
          'char': np.uint8, 'octet': np.uint8}


def _closure(store: Any, msgtype: str, out: dict[str, Any] | None = None) -> dict[str, Any]:
    """``msgtype`` and every type it nests, with their field definitions."""
    out = {} if out is None else out
    if msgtype in out or msgtype not in store.fielddefs:
        return out
    out[msgtype] = store.fielddefs[msgtype][1]
    for _, (kind, detail) in out[msgtype]:
        for name in _nested_names(kind, detail):
            _closure(store, name, out)
    return out


def _nested_names(kind: Any, detail: Any) -> list[str]:
    if kind.name == 'NAME':
        return [detail]
    if kind.name in ('ARRAY', 'SEQUENCE'):
        return _nested_names(detail[0][0], detail[0][1])
    return []


def definitions_differ(bag_store: Any, installed: Any, msgtype: str) -> bool:
    """True if ``msgtype`` (or a type it nests) is defined otherwise in the two stores."""
    return _closure(bag_store, msgtype) != _closure(installed, msgtype)


def _default(store: Any, kind: Any, detail: Any) -> Any:
    if kind.name == 'BASE':
        base = detail[0]
        return '' if base in ('string', 'wstring') else False if base == 'bool' else \
            0 if base in _INTS else 0.0
    if kind.name == 'NAME':
        return default_message(store, detail)
    (ekind, edetail), size = detail
    if ekind.name == 'BASE' and edetail[0] in _NUMPY:
        return np.zeros(size if kind.name == 'ARRAY' else 0, dtype=_NUMPY[edetail[0]])
    return [_default(store, ekind, edetail) for _ in range(size if kind.name == 'ARRAY' else 0)]


def default_message(store: Any, msgtype: str) -> Any:
    """A message of ``msgtype`` (``store``'s class) with every field at its default."""
    return store.types[msgtype](**{name: _default(store, kind, detail)
                                    for name, (kind, detail) in store.fielddefs[msgtype][1]})


def convert(old: Any, store: Any, msgtype: str) -> Any:
    """``old`` (a message of another definition of ``msgtype``) as ``store``'s ``msgtype``."""
    values = {}
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        if not hasattr(old, name):
            values[name] = _default(store, kind, detail)
        elif kind.name == 'NAME':
            values[name] = convert(getattr(old, name), store, detail)
        else:
            values[name] = getattr(old, name)
    new = store.types[msgtype](**values)
    if msgtype == MOTOR_CURRENTS and not hasattr(old, 'source'):
        new.source, new.header.frame_id = old.header.frame_id, ''
    return new


def migrator(bag_store: Any, installed: Any, msgtype: str) -> Callable[[bytes], bytes] | None:
    """``raw -> raw`` from the bag's definition of ``msgtype`` to the installed one; None when
    they agree (or the installed store does not know the type: it is published as recorded)."""
    if msgtype not in installed.fielddefs or msgtype not in bag_store.fielddefs or \
            not definitions_differ(bag_store, installed, msgtype):
        return None

    def run(raw: bytes) -> bytes:
        old = bag_store.deserialize_cdr(raw, msgtype)
        return bytes(installed.serialize_cdr(convert(old, installed, msgtype), msgtype))
    return run


def bag_migrators(connections: Any) -> dict[str, Callable[[bytes], bytes]]:
    """Per topic of a bag's ``connections``: the migrator its messages need (only those)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from batwing_analysis.bagio import typestore
    installed = typestore()
    out = {}
    for c in connections:
        if c.msgdef is None or not str(c.msgdef.data or '').strip():
            continue
        bag_store = get_typestore(Stores.EMPTY)
        try:
            bag_store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        except Exception:  # noqa: BLE001 - an unreadable definition: published as recorded
            continue
        run = migrator(bag_store, installed, c.msgtype)
        if run is not None:
            out[c.topic] = run
    return out


__all__ = ['bag_migrators', 'convert', 'default_message', 'definitions_differ', 'migrator']
