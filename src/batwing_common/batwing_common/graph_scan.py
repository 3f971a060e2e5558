"""The graph's topics a consumer of every topic (the recorder, the Foxglove bridge) has not yet
subscribed to, without ROS: :func:`new_topics` over the graph's ``(name, types)`` list and a
function giving a topic's publishers; :func:`scan_node` asks a node for both.

A topic counts once it has a publisher outside ``exclude_nodes`` (the consumer's own drain
node): before that its offered QoS, which the subscription follows, is unknown.
Tests: src/batwing_common/test/test_common_graph_scan.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Collection, Iterable, Sequence


@dataclass(frozen=True)
class NewTopic:
    """A topic to subscribe to: its name, its type (the first of ``types``), its publishers'
    endpoint infos (``qos_profile``, ``topic_type_hash``, ``node_name``, ...)."""

    name: str
    types: tuple[str, ...]
    publishers: tuple[Any, ...]

    @property
    def msgtype(self) -> str:
        return self.types[0]


def new_topics(names_and_types: Iterable[tuple[str, Sequence[str]]],
               publishers_of: Callable[[str], Sequence[Any]], wanted: Callable[[str], bool],
               known: Collection[str] = (), exclude_nodes: Collection[str] = ()
               ) -> list[NewTopic]:
    """The topics not in ``known``, ``wanted`` and published by a node not in
    ``exclude_nodes``, in the graph's order; ``publishers_of`` asked only for those."""
    out = []
    for name, types in names_and_types:
        if name in known or not types or not wanted(name):
            continue
        infos = tuple(i for i in publishers_of(name) if i.node_name not in exclude_nodes)
        if infos:
            out.append(NewTopic(name, tuple(types), infos))
    return out


def scan_node(node: Any, wanted: Callable[[str], bool], known: Collection[str] = (),
              exclude_nodes: Collection[str] = ()) -> list[NewTopic]:
    """:func:`new_topics` of the graph as ``node`` (an rclpy Node) sees it."""
    return new_topics(node.get_topic_names_and_types(), node.get_publishers_info_by_topic,
                      wanted, known, exclude_nodes)
