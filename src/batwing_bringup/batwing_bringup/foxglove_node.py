"""foxglove_node: the batwing topics live in Foxglove or Lichtblick, without foxglove_bridge.

Wiring only; the server is :class:`batwing_bringup.foxglove_relay.FoxgloveRelay` (the
``foxglove-sdk`` WebSocket server, Foxglove protocol, port ``port`` on ``host``: localhost unless
told otherwise). A timer scans the ROS graph (``graph_scan_period_s``) and advertises every topic
that matches ``topic_regex`` and has a publisher, with its ``.msg`` schema (``ros2msg``) and its
messages as serialized on DDS (``cdr``), as foxglove_bridge does; the subscriptions are raw and
drained by a thread of their own (:class:`batwing_common.drain.DrainedSubscriptions`), not by
the executor, so every topic at 500 Hz gets through. ``/robot_description`` (std_msgs/String)
carries the twin's URDF (``robot_description_file``, default: the one installed with
batwing_sim), sent to every client when it subscribes.

In Foxglove: *Open connection* -> *Foxglove WebSocket* -> the ``ws://`` address this node logs.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import time
from typing import Any

from rclpy.node import Node

from batwing_bringup.foxglove_relay import cdr_string, FoxgloveRelay, RelayError
from batwing_bringup.msgdefs import DefinitionError, MessageDefinitions
from batwing_bringup.recorder_node import message_class, subscription_qos
from batwing_common import topics
from batwing_common.drain import DrainedSubscriptions
from batwing_common.graph_scan import scan_node
from batwing_common.node_main import run_node
from batwing_common.worker import worker_died
from batwing_common.params import ParameterError, ParamSpec, declare_parameters

DEFAULT_REGEX = r'^/batwing/.*|^/diagnostics$|^/tf(_static)?$'
ROBOT_DESCRIPTION = '/robot_description'

SPECS = (
    ParamSpec('host', '127.0.0.1', 'address the WebSocket server binds to (0.0.0.0: every '
              'interface; the default keeps it on this machine)'),
    ParamSpec('port', 8765, 'WebSocket port (0: any free port, logged)', min=0, max=65535),
    ParamSpec('topic_regex', DEFAULT_REGEX, 'regular expression selecting the topics served'),
    ParamSpec('graph_scan_period_s', 0.5, 'look for new topics this often [s]',
              min=0.05, max=60.0),
    ParamSpec('queue_depth', 1000, 'subscription history depth (messages buffered in DDS)',
              min=1, max=100000),
    ParamSpec('robot_description_file', '', 'URDF served as /robot_description ("" = '
              'batwing_sim\'s installed urdf/batwing_wing.urdf; "none" = no robot description)'),
    ParamSpec('status_period_s', 1.0, 'period of the /diagnostics status [s]',
              min=0.1, max=60.0),
)


def default_urdf() -> Path | None:
    """batwing_sim's installed URDF (share/batwing_sim/urdf/batwing_wing.urdf), if found."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        path = Path(prefix) / 'share' / 'batwing_sim' / 'urdf' / 'batwing_wing.urdf'
        if prefix and path.is_file():
            return path
    return None


class FoxgloveNode(Node):
    """Advertises the selected topics on a Foxglove WebSocket server and relays their bytes."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('foxglove_node', **kwargs)
        p = declare_parameters(self, SPECS)
        try:
            self._regex = re.compile(p['topic_regex'])
        except re.error as exc:
            raise ParameterError('topic_regex', p['topic_regex'],
                                 f'a regular expression ({exc})') from None
        urdf_text = self._read_urdf(p['robot_description_file'])
        self._depth = p['queue_depth']
        self._defs = MessageDefinitions()
        try:
            self._relay = FoxgloveRelay(p['host'], p['port'], name='batwing')
        except RelayError as exc:
            raise ParameterError('port', p['port'], f'a free port on {p["host"]} ({exc})'
                                 ) from None
        self._served: set[str] = set()
        self._refused: set[str] = set()
        if urdf_text is not None:
            self._relay.add_topic(ROBOT_DESCRIPTION, 'std_msgs/msg/String',
                                  self._defs.get('std_msgs/msg/String')[0])
            self._relay.latch(ROBOT_DESCRIPTION, cdr_string(urdf_text), time.time_ns())
        self.exit_code, self.worker_error = 0, ''    # worker_died: the relay thread died
        self._drain = DrainedSubscriptions.beside(self, self._relay_one,
                                                  on_died=self._on_relay_died)
        self._drain.start()

        from diagnostic_msgs.msg import DiagnosticArray
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._status_last = (time.monotonic(), 0)
        self._scan()
        self.create_timer(p['graph_scan_period_s'], self._scan)
        self.create_timer(p['status_period_s'], self._status)
        self.get_logger().info(f'Foxglove WebSocket server at {self._relay.url} (Foxglove: Open '
                               f'connection -> Foxglove WebSocket -> {self._relay.url})')

    def _read_urdf(self, value: str) -> str | None:
        if value == 'none':
            return None
        path = Path(value) if value else default_urdf()
        if path is None:
            self.get_logger().warning('no URDF found (batwing_sim not installed?): no '
                                      f'{ROBOT_DESCRIPTION}')
            return None
        try:
            return path.read_text(encoding='utf-8')
        except OSError as exc:
            raise ParameterError('robot_description_file', value,
                                 f'a readable URDF file ({exc.strerror})') from None

    def _scan(self) -> None:
        known = self._served | self._refused
        for topic in scan_node(self, self._regex.search, known, {self._drain.node_name}):
            name, msgtype = topic.name, topic.msgtype
            try:
                cls = message_class(msgtype)
                definition, _ = self._defs.get(msgtype)
            except DefinitionError as exc:
                self.get_logger().error(f'not serving {name}: {exc}')
                self._refused.add(name)
                continue
            self._relay.add_topic(name, msgtype, definition)
            self._drain.add(name, cls, name, subscription_qos(
                [i.qos_profile for i in topic.publishers], self._depth), resolve=False)
            self._served.add(name)
            self.get_logger().info(f'serving {name} [{msgtype}]')

    def _on_relay_died(self, why: str) -> None:
        """The relay (drain) thread ended: ERROR on /diagnostics with the cause, exit 3 (it
        used to report ERROR and stay up, exit 0, serving nothing)."""
        worker_died(self, why, self._status)

    def _relay_one(self, topic: Any, data: bytes, info: dict) -> None:
        self._relay.send(topic, data, info['received_timestamp'])

    def _status(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        now = time.monotonic()
        t0, n0 = self._status_last
        rate = (self._relay.sent - n0) / max(now - t0, 1e-9)
        self._status_last = (now, self._relay.sent)
        ok = self._drain.alive() and not self.worker_error
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR,
            name='foxglove_node', hardware_id='foxglove_websocket',
            message=(f'serving {len(self._served)} topics at {self._relay.url}' if ok else
                     self.worker_error or f'relay stopped: {self._drain.error!r}'),
            values=[KeyValue(key='url', value=self._relay.url),
                    KeyValue(key='topics', value=str(len(self._served))),
                    KeyValue(key='messages_per_s', value=f'{rate:.1f}'),
                    KeyValue(key='messages_sent', value=str(self._relay.sent))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def close(self) -> None:
        self._drain.close()
        self._relay.close()


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: FoxgloveNode(), args)
