"""Relay of serialized ROS 2 messages to Foxglove WebSocket clients (no ROS import).

Built on the ``foxglove-sdk`` package: a WebSocket server speaking the Foxglove protocol
(``foxglove.websocket.v1``), one channel per ROS topic with the schema as foxglove_bridge
advertises it (encoding ``ros2msg``, the type's ``.msg`` text followed by its dependencies,
as :class:`batwing_bringup.msgdefs.MessageDefinitions` writes them into bags) and the messages
as they came off DDS (``cdr``), so Foxglove, Lichtblick and any ws-protocol client decode them
as they decode foxglove_bridge's. Latched topics (``/robot_description``) are sent again to every
client that subscribes to them.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading

import foxglove
from foxglove.websocket import Capability, ChannelView, Client

ROS2MSG = 'ros2msg'
CDR = 'cdr'
#: the CDR encapsulation header of a little-endian plain CDR message (what rclpy serializes)
CDR_LE = b'\x00\x01\x00\x00'


class RelayError(RuntimeError):
    """The server could not start (address in use, bad host), or a topic was misused."""


def cdr_string(text: str) -> bytes:
    """``std_msgs/msg/String`` serialized as CDR (little endian): the ``/robot_description``."""
    data = text.encode('utf-8') + b'\x00'
    return CDR_LE + len(data).to_bytes(4, 'little') + data


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    msgtype: str  # pkg/msg/Name
    channel_id: int


class _Listener(foxglove.ServerListener):
    def __init__(self, relay: FoxgloveRelay) -> None:
        self._relay = relay

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._relay._on_subscribe(channel.topic)


class FoxgloveRelay:
    """A Foxglove WebSocket server with one channel per relayed ROS topic."""

    def __init__(self, host: str = '127.0.0.1', port: int = 8765,
                 name: str = 'batwing') -> None:
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        self._latched: dict[str, tuple[bytes, int]] = {}
        self._lock = threading.Lock()
        self.sent = 0
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                capabilities=[Capability.Time], supported_encodings=[CDR],
                server_listener=_Listener(self))
        except Exception as exc:  # noqa: BLE001 (the SDK raises its own error types)
            raise RelayError(f'Foxglove WebSocket server on {host}:{port} did not start: '
                             f'{exc}') from exc
        self.host = host
        self.port = int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://host:port`` for Foxglove's 'Open connection' dialog."""
        return f'ws://{self.host}:{self.port}'

    def topics(self) -> list[str]:
        with self._lock:
            return sorted(self._channels)

    def add_topic(self, topic: str, msgtype: str, definition: str) -> ChannelInfo:
        """Advertise ``topic`` of ROS type ``msgtype`` (``pkg/msg/Name``) with its definition."""
        with self._lock:
            if topic in self._channels:
                raise RelayError(f'{topic} is already advertised')
            channel = foxglove.Channel(
                topic, schema=foxglove.Schema(name=msgtype, encoding=ROS2MSG,
                                              data=definition.encode('utf-8')),
                message_encoding=CDR, context=self._context)
            self._channels[topic] = channel
        return ChannelInfo(topic, msgtype, int(channel.id()))

    def send(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send one serialized message to the clients subscribed to ``topic``."""
        channel = self._channels.get(topic)
        if channel is None:
            raise RelayError(f'{topic} is not advertised')
        channel.log(bytes(data), log_time=int(log_time_ns))
        self.sent += 1

    def latch(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send ``data`` now and again to every client that subscribes to ``topic`` later."""
        with self._lock:
            self._latched[topic] = (bytes(data), int(log_time_ns))
        self.send(topic, data, log_time_ns)

    def broadcast_time(self, time_ns: int) -> None:
        self._server.broadcast_time(int(time_ns))

    def _on_subscribe(self, topic: str) -> None:
        with self._lock:
            latched = self._latched.get(topic)
        if latched is not None:
            self.send(topic, *latched)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if self._server is not None:
            self._server.stop()
            self._server = None  # type: ignore[assignment]
