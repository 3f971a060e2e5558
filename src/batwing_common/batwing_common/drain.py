"""Drained subscriptions: raw messages taken straight from DDS by one thread, not the executor.

rclpy's executor costs about 250 µs per message and saturates near 4,000 messages/s
(shared/notes/ros2-jazzy-without-apt.md); a consumer of every batwing topic at 500 Hz (a
recorder, a viewer bridge) needs more. :class:`DrainedSubscriptions` owns a node of its own that
is never spun; its subscriptions are raw (serialized CDR bytes) and one thread takes their
messages with ``Subscription.handle.take_message(msg_type, raw=True)`` and hands each to a
callback ``on_message(key, data, info)``, ``info`` being rclpy's message-info dict
(``received_timestamp`` and ``source_timestamp`` in ns of the system clock,
``publication_sequence_number``). When no subscription has a message it sleeps ``idle_sleep_s``.

The rclpy behaviour this relies on (Jazzy, rclpy 7.1) is pinned by
``batwing_common/test/test_drain.py``: ``take_message`` on a raw subscription returns
``(bytes, info)`` or ``None`` when empty, without the executor.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Hashable

from rclpy.node import Node
from rclpy.qos import QoSProfile

#: on_message(key, cdr_bytes, info): called on the drain thread, one call per message.
MessageCallback = Callable[[Hashable, bytes, dict], None]


def _never_called(_msg: Any) -> None:  # the drain node is never spun
    raise AssertionError('a drained subscription was spun by an executor')


class DrainedSubscriptions:
    """Raw subscriptions on a never-spun node, drained by one thread of their own."""

    def __init__(self, context: Any, node_name: str, on_message: MessageCallback,
                 idle_sleep_s: float = 0.0005, batch: int = 500) -> None:
        self.node = Node(node_name, context=context, start_parameter_services=False)
        self._on_message = on_message
        self._idle_s = idle_sleep_s
        self._batch = batch
        self._lock = threading.Lock()
        self._subs: list[tuple[Any, Hashable]] = []
        self._stop = threading.Event()
        self.taken = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name=f'{node_name}-drain',
                                        daemon=True)

    def start(self) -> DrainedSubscriptions:
        self._thread.start()
        return self

    def add(self, key: Hashable, msg_type: type, topic: str, qos: QoSProfile) -> None:
        """Subscribe raw to ``topic``; its messages reach ``on_message`` with ``key``."""
        sub = self.node.create_subscription(msg_type, topic, _never_called, qos, raw=True)
        with self._lock:
            self._subs.append((sub, key))

    def drain_once(self) -> int:
        """Take up to ``batch`` messages from each subscription; the number taken."""
        got = 0
        with self._lock:
            subs = list(self._subs)
        for sub, key in subs:
            for _ in range(self._batch):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                data, info = taken
                self._on_message(key, data, info)
                got += 1
        self.taken += got
        return got

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                got = self.drain_once()
            except Exception as exc:  # noqa: BLE001 (context shut down, or the callback failed)
                if not self._stop.is_set():
                    self.error = exc
                return
            if not got:
                time.sleep(self._idle_s)

    def alive(self) -> bool:
        """The drain thread runs (False after stop() or after an error, see ``error``)."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop the thread and destroy the node (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self.node is not None:
            self.node.destroy_node()
            self.node = None  # type: ignore[assignment]
