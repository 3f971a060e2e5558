"""What recorder_node says about its run, without a node: the topic selection, the run metadata
of the bag's custom_data, the values of its /diagnostics status.

:class:`ParameterCollector` reads other nodes' parameters through their services for the
metadata (it needs the recorder's node; rclpy is imported when it is built).
Tests: src/batwing_bringup/test/test_recorder_meta.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
import json
from pathlib import Path
import re
import time
from typing import Any, Callable, Iterable, Mapping, Sequence

from batwing_bringup.recorder import git_revision
from batwing_common.params import ParameterError


@dataclass(frozen=True)
class TopicSelection:
    """The topics the recorder records: ``topics`` if any, else those matching ``regex``;
    never those matching ``exclude``."""

    topics: tuple[str, ...]
    regex: re.Pattern
    exclude: re.Pattern | None = None

    @classmethod
    def from_params(cls, p: Mapping[str, Any]) -> TopicSelection:
        """From the parameters ``topics``, ``topic_regex``, ``exclude_regex`` (ParameterError
        naming a bad regular expression)."""
        def compile_(name: str) -> re.Pattern:
            try:
                return re.compile(p[name])
            except re.error as exc:
                raise ParameterError(name, p[name], f'a regular expression ({exc})') from None
        return cls(tuple(t for t in p['topics'] if t), compile_('topic_regex'),
                   compile_('exclude_regex') if p['exclude_regex'] else None)

    def __call__(self, name: str) -> bool:
        if self.exclude is not None and self.exclude.search(name):
            return False
        if self.topics:
            return name in self.topics
        return self.regex.search(name) is not None


def start_metadata(p: Mapping[str, Any], root: Path,
                   now: Callable[[], datetime] = datetime.now) -> tuple[dict[str, str], list[str]]:
    """The custom_data at the start: the recorder's parameters, the git revision of ``root``,
    the start time, the text of each of ``metadata_files``; (entries, a warning per file
    not read)."""
    meta = {'batwing.recorder': json.dumps(dict(p.items())),
            'batwing.git_revision': git_revision(root),
            'batwing.started': now().astimezone().isoformat()}
    warnings = []
    for f in (x for x in p['metadata_files'] if x):
        try:
            meta[f'batwing.config.{Path(f).name}'] = Path(f).read_text(encoding='utf-8')
        except OSError as exc:
            warnings.append(f'metadata file {f} not read: {exc}')
    return meta, warnings


def firmware_entries(status: Any) -> dict[str, str] | None:
    """The rig's entries from a RigStatus that names its firmware, else None."""
    if not status.firmware_version:
        return None
    return {'batwing.firmware_version': status.firmware_version,
            'batwing.protocol_version': str(status.protocol_version),
            'batwing.rig_port': status.port,
            'batwing.hardware_free': str(bool(status.hardware_free)).lower()}


def parameters_entry(node: str, params: Mapping[str, Any]) -> dict[str, str]:
    """The custom_data entry of one node's parameters."""
    return {f'batwing.parameters.{node.strip("/")}': json.dumps(dict(params), sort_keys=True,
                                                                default=str)}


def status_values(*, written: int, rate_msg_per_s: float, files: int, late: int,
                  topics: Sequence[str], error: Any = None) -> list[tuple[str, str]]:
    """The key/value pairs of the recorder's /diagnostics status (``error``: a
    BagWriteError, with its ``outcome``)."""
    values = [('messages', str(written)), ('rate_msg_per_s', f'{rate_msg_per_s:.1f}'),
              ('files', str(files)), ('late_restamped', str(late)),
              ('topics', ','.join(sorted(topics)))]
    if error is not None:
        values += [('write_error', str(error)), ('bag_state', error.outcome)]
    return values


class SeveralTypes:
    """Topics being recorded whose graph shows more than one type, each said once per set of
    types: at subscription, or later when a publisher of another type appears (the recorder
    keeps the type it subscribed with)."""

    def __init__(self) -> None:
        self._recorded: dict[str, str] = {}
        self._said: dict[str, frozenset[str]] = {}

    def recording(self, name: str, msgtype: str) -> None:
        """``name`` is recorded as ``msgtype`` from now on."""
        self._recorded[name] = msgtype

    def new(self, names_and_types: Iterable[tuple[str, Sequence[str]]]
            ) -> list[tuple[str, list[str], str]]:
        """(name, its types, the type recorded) for each recorded topic of several types whose
        set of types has not been said yet."""
        out = []
        for name, types in names_and_types:
            recorded = self._recorded.get(name)
            kinds = frozenset(types)
            if recorded is None or len(kinds) < 2 or self._said.get(name) == kinds:
                continue
            self._said[name] = kinds
            out.append((name, list(types), recorded))
        return out


class ParameterCollector:
    """Reads the parameters of ``nodes`` through their services, once each, as they appear;
    each node's parameters go to ``note`` (as :func:`parameters_entry`).

    A request not answered within ``timeout_s`` (a response DDS lost, a node that hangs) is
    said and asked again with new clients; an answer to an abandoned request is dropped."""

    def __init__(self, node: Any, nodes: Sequence[str],
                 note: Callable[[dict[str, str]], None], timeout_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._node = node
        self.pending = [n for n in nodes if n]
        self._note = note
        self._timeout_s = timeout_s
        self._clock = clock
        self._requests: dict[str, Any] = {}

    def _clients(self, node: str) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters, ListParameters
        return {'list': self._node.create_client(ListParameters, f'{node}/list_parameters'),
                'get': self._node.create_client(GetParameters, f'{node}/get_parameters'),
                'asked': None}

    def _drop(self, state: dict) -> None:
        self._node.destroy_client(state['list'])
        self._node.destroy_client(state['get'])

    def poll(self) -> None:
        """Ask each pending node whose services are ready (clients kept between polls: a new
        client needs discovery before it is ready)."""
        from rcl_interfaces.srv import GetParameters, ListParameters
        for node in list(self.pending):
            state = self._requests.get(node)
            if state is None:
                state = self._requests[node] = self._clients(node)
            asked = state['asked']
            if asked is not None:
                waited = self._clock() - asked
                if waited <= self._timeout_s:
                    continue
                self._node.get_logger().warning(f'parameters of {node}: no answer in '
                                                f'{waited:.1f} s; asking again')
                self._drop(state)
                state = self._requests[node] = self._clients(node)
            if not state['list'].service_is_ready():
                continue
            state['asked'] = self._clock()
            future = state['list'].call_async(ListParameters.Request())

            def on_list(fut: Any, node: str = node, state: dict = state) -> None:
                if self._requests.get(node) is not state:
                    return      # abandoned: its clients are gone
                try:
                    names = list(fut.result().result.names)
                except Exception as exc:  # noqa: BLE001 (a dead node: retried next poll)
                    self._node.get_logger().warning(f'parameters of {node} not listed: {exc}')
                    state['asked'] = None
                    return
                state['get'].call_async(GetParameters.Request(names=names)).add_done_callback(
                    lambda f: self._on_parameters(node, names, f, state))

            future.add_done_callback(on_list)

    def _on_parameters(self, node: str, names: list[str], fut: Any, state: dict) -> None:
        from rclpy.parameter import parameter_value_to_python
        if self._requests.get(node) is not state:
            return
        try:
            values = fut.result().values
        except Exception as exc:  # noqa: BLE001
            self._node.get_logger().warning(f'parameters of {node} not read: {exc}')
            state['asked'] = None
            return
        params = {n: parameter_value_to_python(v) for n, v in zip(names, values)}
        self._note(parameters_entry(node, params))
        self.pending.remove(node)
        del self._requests[node]
        self._drop(state)
        self._node.get_logger().info(f'parameters of {node} recorded ({len(params)})')
