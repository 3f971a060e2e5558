"""Bag playback without ROS: which messages, in which order, at which wall-clock instant.

:func:`bag_topics` lists a bag's topics (type, offered QoS); :func:`iter_playback` yields the
selected messages from ``start_offset_s`` on, in receive-time order, with the wall-clock delay at
which each is due: ``(t - t_first) / rate`` after the start of playback. player_node publishes
them; tests check the schedule without any ROS runtime. A topic whose batwing_msgs type has
changed since the bag was recorded (e.g. MotorCurrents before ``source``) is rewritten in the
installed definition (:mod:`batwing_bringup.migrate`), so that live subscribers decode it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence


class PlaybackError(ValueError):
    """A playback request that cannot be served (bad rate, unknown topic, ...)."""


@dataclass(frozen=True)
class BagTopic:
    """A topic of a bag: name, type and the first offered QoS profile (as a plain mapping)."""

    name: str
    msgtype: str
    count: int
    reliability: str = 'reliable'
    durability: str = 'volatile'
    depth: int = 10


@dataclass(frozen=True)
class Due:
    """One message to publish ``delay_s`` after playback started."""

    delay_s: float
    bag_time_ns: int
    topic: str
    data: bytes


def bag_topics(bag: str | Path) -> dict[str, BagTopic]:
    """The topics of ``bag`` (rosbags reads MCAP and sqlite3, split or not)."""
    from rosbags.rosbag2 import Reader
    topics: dict[str, BagTopic] = {}
    with Reader(Path(bag)) as reader:
        for conn in reader.connections:
            qos = list(getattr(conn.ext, 'offered_qos_profiles', []) or [])
            rel, dur, depth = 'reliable', 'volatile', 10
            if qos:
                rel = 'best_effort' if qos[0].reliability.name == 'BEST_EFFORT' else 'reliable'
                dur = ('transient_local' if qos[0].durability.name == 'TRANSIENT_LOCAL'
                       else 'volatile')
                depth = max(int(qos[0].depth), 10)
            have = topics.get(conn.topic)
            count = conn.msgcount + (have.count if have else 0)
            topics[conn.topic] = BagTopic(conn.topic, conn.msgtype, count, rel, dur, depth)
    return topics


def select_topics(available: dict[str, BagTopic], wanted: Sequence[str]) -> list[str]:
    """``wanted`` (all if empty), checked against the bag; PlaybackError names an unknown one."""
    if not wanted:
        return sorted(available)
    missing = [t for t in wanted if t not in available]
    if missing:
        raise PlaybackError(f'topics {missing} not in the bag (it has {sorted(available)})')
    return list(wanted)


def migrated_topics(bag: str | Path) -> list[str]:
    """The topics of ``bag`` whose messages :func:`iter_playback` rewrites (old definitions)."""
    from rosbags.rosbag2 import Reader

    from batwing_bringup.migrate import bag_migrators
    with Reader(Path(bag)) as reader:
        return sorted(bag_migrators(reader.connections))


def iter_playback(bag: str | Path, topics: Sequence[str] = (), rate: float = 1.0,
                  start_offset_s: float = 0.0, migrate: bool = True) -> Iterator[Due]:
    """The selected messages of ``bag`` from ``start_offset_s`` with their due delays
    (``migrate``: those of an older batwing definition in the installed one)."""
    if not rate > 0.0:
        raise PlaybackError(f'rate must be > 0, got {rate!r}')
    if start_offset_s < 0.0:
        raise PlaybackError(f'start_offset_s must be >= 0, got {start_offset_s!r}')
    from rosbags.rosbag2 import Reader
    available = bag_topics(bag)
    names = set(select_topics(available, topics))
    with Reader(Path(bag)) as reader:
        start_ns = reader.start_time + int(start_offset_s * 1e9)
        conns = [c for c in reader.connections if c.topic in names]
        if migrate:
            from batwing_bringup.migrate import bag_migrators
            fix = bag_migrators(conns)
        else:
            fix = {}
        first: int | None = None
        for conn, t_ns, raw in reader.messages(connections=conns, start=start_ns):
            if first is None:
                first = t_ns
            data = bytes(raw)
            if conn.topic in fix:
                data = fix[conn.topic](data)
            yield Due((t_ns - first) / 1e9 / rate, t_ns, conn.topic, data)


def summary(bag: str | Path) -> dict[str, Any]:
    """Duration, start and per-topic counts of ``bag`` (for logs and the CLI)."""
    from rosbags.rosbag2 import Reader
    with Reader(Path(bag)) as reader:
        return {'start_ns': reader.start_time, 'duration_s': reader.duration / 1e9,
                'message_count': reader.message_count,
                'topics': {n: t.count for n, t in bag_topics(bag).items()}}
