"""Message definitions for bags, read from the installed ``share/<pkg>/msg/*.msg`` files.

rosbag2 embeds, for every recorded type, the text of its ``.msg`` file followed by the text of
every type it depends on (each after a line of 80 ``=`` and ``MSG: pkg/Name``), plus the
type's RIHS01 hash. :class:`MessageDefinitions` does the same from the ``.msg`` files found under
the prefixes of ``AMENT_PREFIX_PATH`` (the venv's standard interfaces and the workspace's
``batwing_msgs``), so a bag written here reads anywhere, without this workspace. The hash is
computed by rosbags' type system from the same files. No ROS import.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
from typing import Iterable

BUILTIN_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'})
SEPARATOR = '=' * 80

_TYPE_RE = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*(/msg)?/[A-Za-z_][A-Za-z0-9_]*$')


class DefinitionError(LookupError):
    """A message type whose ``.msg`` definition cannot be found or parsed."""


def normalize_type(name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name``; raise DefinitionError otherwise."""
    if not _TYPE_RE.match(name):
        raise DefinitionError(f'not a message type name: {name!r} (expected pkg/msg/Name)')
    parts = name.split('/')
    return f'{parts[0]}/msg/{parts[-1]}'


def share_prefixes(extra: Iterable[str | Path] = ()) -> list[Path]:
    """The ``share`` directories to search: ``extra`` first, then AMENT_PREFIX_PATH's."""
    dirs = [Path(p) for p in extra]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share')
    return dirs


def dependencies(msgtype: str, text: str) -> list[str]:
    """The message types (``pkg/msg/Name``) that the fields of ``text`` refer to, in order."""
    pkg = msgtype.split('/')[0]
    deps: list[str] = []
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line or line.startswith('@'):
            continue
        # constants have primitive types, so the first token is all that matters
        typ = re.sub(r'\[.*\]$', '', line.split()[0])
        typ = re.sub(r'<=\d+$', '', typ)
        if typ in BUILTIN_TYPES:
            continue
        if typ == 'Header':
            typ = 'std_msgs/Header'
        if '/' not in typ:
            typ = f'{pkg}/{typ}'
        full = normalize_type(typ)
        if full not in deps:
            deps.append(full)
    return deps


class MessageDefinitions:
    """Looks up and caches ``(definition text, rihs01 hash)`` per message type."""

    def __init__(self, share_dirs: Iterable[str | Path] | None = None) -> None:
        self._dirs = share_prefixes(share_dirs or ())
        self._texts: dict[str, str] = {}
        self._cache: dict[str, tuple[str, str]] = {}
        from rosbags.typesys import Stores, get_typestore
        self._store = get_typestore(Stores.EMPTY)

    def msg_text(self, msgtype: str) -> str:
        """The text of the ``.msg`` file of ``msgtype``; DefinitionError if not installed."""
        msgtype = normalize_type(msgtype)
        if msgtype in self._texts:
            return self._texts[msgtype]
        pkg, _, name = msgtype.split('/')
        for share in self._dirs:
            path = share / pkg / 'msg' / f'{name}.msg'
            if path.is_file():
                text = path.read_text(encoding='utf-8')
                self._texts[msgtype] = text
                return text
        searched = ', '.join(str(d) for d in self._dirs) or '(none: AMENT_PREFIX_PATH unset)'
        raise DefinitionError(f'no definition file {pkg}/msg/{name}.msg under {searched}')

    def closure(self, msgtype: str) -> list[str]:
        """``msgtype`` and every type it depends on, depth first, each once."""
        order: list[str] = []

        def visit(typ: str) -> None:
            if typ in order:
                return
            order.append(typ)
            for dep in dependencies(typ, self.msg_text(typ)):
                visit(dep)

        visit(normalize_type(msgtype))
        return order

    def get(self, msgtype: str) -> tuple[str, str]:
        """``(definition, RIHS01 hash)`` of ``msgtype`` as rosbag2 stores them."""
        msgtype = normalize_type(msgtype)
        if msgtype in self._cache:
            return self._cache[msgtype]
        types = self.closure(msgtype)
        parts = [self._texts[types[0]].rstrip('\n') + '\n']
        for dep in types[1:]:
            pkg, _, name = dep.split('/')
            parts.append(f'{SEPARATOR}\nMSG: {pkg}/{name}\n{self._texts[dep].rstrip(chr(10))}\n')
        definition = ''.join(parts)
        from rosbags.typesys import get_types_from_msg
        from rosbags.typesys.base import TypesysError
        try:
            for typ in reversed(types):
                if typ not in self._store.fielddefs:
                    self._store.register(get_types_from_msg(self._texts[typ], typ))
            rihs01 = self._store.hash_rihs01(msgtype)
        except TypesysError as exc:
            raise DefinitionError(f'cannot parse the definition of {msgtype}: {exc}') from exc
        self._cache[msgtype] = (definition, rihs01)
        return definition, rihs01
