"""recorder_node: records the batwing topics, serialized, into a rosbag2 bag (MCAP or sqlite3).

Wiring only; the bag is written by :mod:`batwing_bringup.recorder`. A timer scans the ROS graph
(``graph_scan_period_s``) and subscribes, raw (CDR bytes, no deserialisation), to every topic
that matches the selection (``topics`` list, else ``topic_regex``) and has a publisher; topics
that appear later are picked up by the next scan. The subscription's QoS follows the publishers'
offered QoS (reliable only if all of them are, transient local only if all of them are), as
rosbag2 does, and those offered profiles go into the bag's metadata.

Throughput: the subscriptions belong to a second, never-spun node and are drained by one thread
that takes messages straight from them (``take_message``) and writes them to the bag; rclpy's
executor would saturate near 4,000 messages/s. The same thread flushes the bag every
``flush_interval_s`` (<= 1 s), so SIGKILL loses at most that much (``batwing-bag-recover``).
The drain node has a hidden name of its own (``_<name>_drain``) and ignores the global
arguments, so ``-r __node:=...`` renames only this node.

Order: messages pass through a :class:`~batwing_bringup.recorder.LogTimeOrder` buffer, released
up to a watermark (the pass's start less ``reorder_window_s``), so each file is in log-time
(receive-time) order, as a single-threaded ``ros2 bag record`` writes it.

A failed write (:class:`~batwing_bringup.recorder.BagWriteError`: the bag is closed as of its
last flush, with metadata.yaml): one ERROR line, /diagnostics ERROR ``write failed: ...``; the
node stays up reporting it and exits 1 at SIGINT / SIGTERM.

Run metadata (the bag's custom_data): git revision of the workspace, the firmware version from
the first /batwing/rig_status that names it, the parameters of ``metadata_nodes`` read through
their parameter services, and the text of ``metadata_files`` (the YAML parameter files).
"""

from __future__ import annotations

from datetime import datetime
import json
import os
from pathlib import Path
import re
import threading
import time
from typing import Any

from rclpy.node import Node

from batwing_bringup.msgdefs import DefinitionError, MessageDefinitions
from batwing_bringup.recorder import (COMPRESSIONS, STORAGES, BagError, BagWriteError, BagWriter,
                                      LogTimeOrder, SplitPolicy, TopicSpec, drain_pass,
                                      git_revision)
# message_class and subscription_qos are imported from here by the player and the inspector
from batwing_bringup.recorder_ros import (message_class, never_called, qos_dict, raw_taker,
                                          subscription_qos, type_hash_str)
from batwing_common.node_main import run_node
from batwing_common.params import ParameterError, ParamSpec, declare_parameters

DEFAULT_REGEX = r'^/batwing/.*|^/diagnostics$'

SPECS = (
    ParamSpec('output', '', 'bag directory to create; "" = rosbag2_<date>_<time> in the '
              'working directory'),
    ParamSpec('storage', 'mcap', 'storage plugin', choices=STORAGES),
    ParamSpec('compression', 'zstd', 'MCAP chunk compression', choices=COMPRESSIONS),
    ParamSpec('topics', [''], 'topics to record; [""] = all topics matching topic_regex'),
    ParamSpec('topic_regex', DEFAULT_REGEX, 'regular expression selecting the topics to record '
              '(used when topics is empty)'),
    ParamSpec('exclude_regex', '', 'topics matching this expression are not recorded'),
    ParamSpec('max_bag_size_bytes', 0, 'start a new file above this size (0 = never)',
              min=0, max=2**62),
    ParamSpec('max_bag_duration_s', 0.0, 'start a new file after this span of messages '
              '(0 = never)', min=0.0, max=1e7),
    ParamSpec('flush_interval_s', 0.5, 'make written messages durable this often [s]',
              min=0.01, max=1.0),
    ParamSpec('reorder_window_s', 0.1, 'messages wait this long to be written in receive-time '
              'order across topics [s] (a later one is stamped with the last time written)',
              min=0.0, max=1.0),
    ParamSpec('graph_scan_period_s', 0.5, 'look for new topics this often [s]',
              min=0.05, max=60.0),
    ParamSpec('queue_depth', 2000, 'subscription history depth (messages buffered in DDS)',
              min=1, max=100000),
    ParamSpec('metadata_nodes', ['driver_node', 'sim_node', 'analysis_node'],
              'nodes whose parameters go into the custom_data, relative names in the '
              'recorder\'s namespace ([""] = none)'),
    ParamSpec('metadata_files', [''], 'YAML files whose text goes into the custom_data'),
    ParamSpec('status_period_s', 1.0, 'period of the /diagnostics status [s]',
              min=0.1, max=60.0),
)


class RecorderNode(Node):
    """Subscribes raw to the selected topics and hands the bytes to a BagWriter."""

    def __init__(self) -> None:
        super().__init__('recorder_node')
        p = declare_parameters(self, SPECS)
        self._topics = [t for t in p['topics'] if t]
        try:
            self._regex = re.compile(p['topic_regex'])
        except re.error as exc:
            raise ParameterError('topic_regex', p['topic_regex'], f'a regular expression '
                                 f'({exc})') from None
        try:
            self._exclude = re.compile(p['exclude_regex']) if p['exclude_regex'] else None
        except re.error as exc:
            raise ParameterError('exclude_regex', p['exclude_regex'],
                                 f'a regular expression ({exc})') from None
        output = p['output'] or datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        self._depth = p['queue_depth']
        self._flush_s = p['flush_interval_s']
        self._defs = MessageDefinitions()
        try:  # a bag that cannot be started: one line, exit 2 (as a bad parameter)
            self._bag = BagWriter(output, storage=p['storage'], compression=p['compression'],
                                  split=SplitPolicy(p['max_bag_size_bytes'],
                                                    p['max_bag_duration_s'])).open()
        except (BagError, OSError) as exc:
            raise ParameterError('output', output, f'a new bag directory that can be written '
                                 f'({exc})') from None
        self._lock = threading.Lock()
        self._subs: list[tuple[Any, int]] = []  # (take function, topic id)
        # name -> topic id; the offered QoS is that of the publishers present at subscription
        # (as rosbag2 records it: the MCAP channel, written then, and metadata.yaml must agree)
        self._subscribed: dict[str, int] = {}
        self._refused: set[str] = set()
        # its own name, hidden (leading '_'), and no global arguments: a launch file's
        # `-r __node:=recorder_node` would otherwise rename it too (two nodes of one name)
        self._drain_name = f'_{self.get_name()}_drain'
        self._drain = Node(self._drain_name, namespace=self.get_namespace(),
                           context=self.context, use_global_arguments=False,
                           start_parameter_services=False, enable_rosout=False)
        self._stop = threading.Event()
        self._order = LogTimeOrder()
        self._window_ns = int(p['reorder_window_s'] * 1e9)
        self._written = 0
        self._status_last = (time.monotonic(), 0)

        meta = {'batwing.recorder': json.dumps({k: v for k, v in p.items()}),
                'batwing.git_revision': git_revision(Path(os.environ.get('BATWING_ROOT',
                                                                         os.getcwd()))),
                'batwing.started': datetime.now().astimezone().isoformat()}
        for f in (x for x in p['metadata_files'] if x):
            try:
                meta[f'batwing.config.{Path(f).name}'] = Path(f).read_text(encoding='utf-8')
            except OSError as exc:
                self.get_logger().warning(f'metadata file {f} not read: {exc}')
        self._write_error: BagWriteError | None = None
        try:
            self._bag.update_custom_data(meta)
        except BagWriteError as exc:
            raise ParameterError('output', output, f'a place with room for the bag ({exc}; '
                                 f'{exc.outcome})') from None
        self._pending_nodes = [n for n in p['metadata_nodes'] if n]
        self._param_requests: dict[str, Any] = {}

        from batwing_msgs.msg import RigStatus
        from diagnostic_msgs.msg import DiagnosticArray
        from batwing_common.qos import STATUS
        self._firmware_seen = False
        self._rig_sub = self.create_subscription(RigStatus, 'rig_status',
                                                 self._on_rig_status, STATUS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._scan()
        self.create_timer(p['graph_scan_period_s'], self._scan)
        self.create_timer(p['status_period_s'], self._status)
        self._thread = threading.Thread(target=self._drain_loop, name='recorder-drain',
                                        daemon=True)
        self._thread.start()
        self.get_logger().info(f'recording to {self._bag.path} ({p["storage"]})')

    # --- topic discovery ---------------------------------------------------------------------
    def _wanted(self, name: str) -> bool:
        if self._exclude is not None and self._exclude.search(name):
            return False
        if self._topics:
            return name in self._topics
        return self._regex.search(name) is not None

    def _scan(self) -> None:
        if self._write_error is not None:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._subscribed or name in self._refused or not self._wanted(name):
                continue
            infos = self.get_publishers_info_by_topic(name)
            infos = [i for i in infos if i.node_name != self._drain_name]
            if not infos:
                continue  # no publisher yet: its offered QoS is unknown
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warning(f'{name} has several types {types}; recording '
                                          f'{msgtype}')
            try:
                cls = message_class(msgtype)
                definition, rihs01 = self._defs.get(msgtype)
            except DefinitionError as exc:
                self.get_logger().error(f'not recording {name}: {exc}')
                self._refused.add(name)
                continue
            hashes = {type_hash_str(i.topic_type_hash) for i in infos} - {''}
            type_hash = hashes.pop() if len(hashes) == 1 else rihs01
            offered = [i.qos_profile for i in infos]
            spec = TopicSpec(name, msgtype, definition, type_hash,
                             tuple(qos_dict(q) for q in offered))
            with self._lock:
                try:
                    tid = self._bag.add_topic(spec)
                except BagWriteError as exc:
                    self._on_write_error(exc)
                    return
            sub = self._drain.create_subscription(
                cls, name, never_called, subscription_qos(offered, self._depth), raw=True)
            with self._lock:
                self._subs.append((raw_taker(sub), tid))
            self._subscribed[name] = tid
            self.get_logger().info(f'recording {name} [{msgtype}]')
        self._request_parameters()

    # --- run metadata -------------------------------------------------------------------------
    def _on_rig_status(self, msg: Any) -> None:
        if not self._firmware_seen and msg.firmware_version:
            self._firmware_seen = True
            self._note({'batwing.firmware_version': msg.firmware_version,
                        'batwing.protocol_version': str(msg.protocol_version),
                        'batwing.rig_port': msg.port,
                        'batwing.hardware_free': str(bool(msg.hardware_free)).lower()})

    def _note(self, entries: dict[str, str]) -> None:
        """Run metadata into the bag's custom_data (nothing after a write failure)."""
        with self._lock:
            if self._write_error is None:
                try:
                    self._bag.update_custom_data(entries)
                except BagWriteError as exc:
                    self._on_write_error(exc)

    def _request_parameters(self) -> None:
        from rcl_interfaces.srv import GetParameters, ListParameters
        for node in list(self._pending_nodes):
            state = self._param_requests.get(node)
            if state is None:  # clients kept: a new client needs discovery before it is ready
                state = self._param_requests[node] = {
                    'list': self.create_client(ListParameters, f'{node}/list_parameters'),
                    'get': self.create_client(GetParameters, f'{node}/get_parameters'),
                    'busy': False}
            if state['busy'] or not state['list'].service_is_ready():
                continue
            state['busy'] = True
            future = state['list'].call_async(ListParameters.Request())

            def on_list(fut: Any, node: str = node, state: dict = state) -> None:
                try:
                    names = list(fut.result().result.names)
                except Exception as exc:  # noqa: BLE001 (a dead node: retried next scan)
                    self.get_logger().warning(f'parameters of {node} not listed: {exc}')
                    state['busy'] = False
                    return
                state['get'].call_async(GetParameters.Request(names=names)).add_done_callback(
                    lambda f: self._on_parameters(node, names, f, state))

            future.add_done_callback(on_list)

    def _on_parameters(self, node: str, names: list[str], fut: Any, state: dict) -> None:
        from rclpy.parameter import parameter_value_to_python
        try:
            values = fut.result().values
        except Exception as exc:  # noqa: BLE001
            self.get_logger().warning(f'parameters of {node} not read: {exc}')
            state['busy'] = False
            return
        params = {n: parameter_value_to_python(v) for n, v in zip(names, values)}
        self._note({f'batwing.parameters.{node.strip("/")}': json.dumps(params, sort_keys=True,
                                                                        default=str)})
        self._pending_nodes.remove(node)
        self.destroy_client(state['list'])
        self.destroy_client(state['get'])
        self.get_logger().info(f'parameters of {node} recorded ({len(params)})')

    # --- the drain thread -----------------------------------------------------------------
    def _drain_loop(self) -> None:
        last_flush = time.monotonic()
        while not self._stop.is_set():
            try:
                got = self._drain_once()
                now = time.monotonic()
                if now - last_flush >= self._flush_s:
                    with self._lock:
                        self._bag.flush()
                    last_flush = now
            except BagWriteError as exc:  # the bag is closed as of its last flush
                self._on_write_error(exc)
                break
            except Exception as exc:  # noqa: BLE001 (context shut down under us: stop)
                if not self._stop.is_set() and self.context.ok():
                    self.get_logger().error(f'drain failed: {exc!r}')
                break
            if not got:
                time.sleep(0.0005)

    def _on_write_error(self, exc: BagWriteError) -> None:
        """The first failed write: one ERROR line, status ERROR at once; the node stays up."""
        if self._write_error is not None:
            return
        self._write_error = exc
        self.get_logger().error(f'{exc}; {exc.outcome}; recording stopped')
        try:
            self._status()
        except Exception:  # noqa: BLE001 (shutting down: the log line says it)
            pass

    def _drain_once(self) -> int:
        """One pass over the subscriptions; write what the reorder buffer releases."""
        with self._lock:
            got, watermark = drain_pass(self._subs, self._order, self._window_ns)
            self._write_released(watermark)
        return got

    def _write_released(self, watermark_ns: int | None) -> None:
        for log_ns, (tid, data, pub_ns, seq) in self._order.release(watermark_ns):
            self._bag.write(tid, log_ns, data, pub_ns, seq)
            self._written += 1

    def _status(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        now = time.monotonic()
        t0, n0 = self._status_last
        rate = (self._written - n0) / max(now - t0, 1e-9)
        self._status_last = (now, self._written)
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name='recorder_node',
                              message=f'recording {len(self._subs)} topics',
                              hardware_id=str(self._bag.path))
        error = self._write_error
        if error is not None:  # message 'write failed: ENOSPC (...): <file>'
            st.level, st.message = DiagnosticStatus.ERROR, str(error)
        st.values = [KeyValue(key='messages', value=str(self._written)),
                     KeyValue(key='rate_msg_per_s', value=f'{rate:.1f}'),
                     KeyValue(key='files', value=str(len(self._bag.files))),
                     KeyValue(key='late_restamped', value=str(self._order.late)),
                     KeyValue(key='topics', value=','.join(sorted(self._subscribed)))]
        if error is not None:
            st.values += [KeyValue(key='write_error', value=str(error)),
                          KeyValue(key='bag_state', value=error.outcome)]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(arr)

    def close(self) -> None:
        """Stop the drain thread, take what is left, close the bag (metadata.yaml)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            while self._write_error is None and self._drain_once():
                pass
        except BagWriteError as exc:
            self._on_write_error(exc)
        except Exception as exc:  # noqa: BLE001 (context gone: close what we have)
            self.get_logger().warning(f'final drain stopped: {exc}')
        try:
            with self._lock:
                if self._write_error is None:
                    self._write_released(None)
                    self._bag.close()
        except BagWriteError as exc:
            self._on_write_error(exc)
        if self._write_error is None:
            print(f'[recorder_node] bag closed: {self._bag.path} ({self._written} messages)',
                  flush=True)
        else:
            print(f'[recorder_node] {self._write_error}; {self._write_error.outcome}',
                  flush=True)
        self._drain.destroy_node()

    @property
    def write_failed(self) -> bool:
        return self._write_error is not None


def main(args: list[str] | None = None) -> int:
    """Exit 0, or 1 when a write failed (the bag was closed as of its last flush then)."""
    built: list[RecorderNode] = []

    def build() -> RecorderNode:
        built.append(RecorderNode())
        return built[0]
    code = run_node(build, args)
    return 1 if code == 0 and built and built[0].write_failed else code


if __name__ == '__main__':
    raise SystemExit(main())
