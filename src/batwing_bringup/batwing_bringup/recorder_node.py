"""recorder_node: records the batwing topics, serialized, into a rosbag2 bag (MCAP or sqlite3).

Wiring only; the bag is written by :mod:`batwing_bringup.recorder`. A timer scans the ROS graph
(``graph_scan_period_s``) and subscribes, raw (CDR bytes, no deserialisation), to every topic
that matches the selection (``topics`` list, else ``topic_regex``) and has a publisher; topics
that appear later are picked up by the next scan. The subscription's QoS follows the publishers'
offered QoS (reliable only if all of them are, transient local only if all of them are), as
rosbag2 does, and those offered profiles go into the bag's metadata.

Throughput: the subscriptions belong to a second, never-spun node and are drained by one thread
(:class:`batwing_common.drain.DrainedSubscriptions`) that takes messages straight from them and
writes them to the bag; rclpy's executor would saturate near 4,000 messages/s. The same thread
flushes the bag every ``flush_interval_s`` (<= 1 s), so SIGKILL loses at most that much
(``batwing-bag-recover``). The drain node has a hidden name of its own (``_<name>_drain``) and
ignores the global arguments, so ``-r __node:=...`` renames only this node. The graph scan is
:func:`batwing_common.graph_scan.new_topics`; selection, run metadata and status values are in
:mod:`batwing_bringup.recorder_meta`.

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
import os
from pathlib import Path
import threading
import time
from typing import Any, Sequence

from rclpy.node import Node

from batwing_bringup.msgdefs import DefinitionError, MessageDefinitions
from batwing_bringup.recorder import (COMPRESSIONS, STORAGES, BagError, BagWriteError, BagWriter,
                                      LogTimeOrder, SplitPolicy, TopicSpec, drain_pass)
from batwing_bringup.recorder_meta import (ParameterCollector, SeveralTypes, TopicSelection,
                                           firmware_entries, start_metadata, status_values)
# message_class and subscription_qos are imported from here by the player and the inspector
from batwing_bringup.recorder_ros import (message_class, qos_dict,  # noqa: F401
                                          subscription_qos, type_hash_str)
from batwing_common import topics
from batwing_common.drain import DrainedSubscriptions, Taker
from batwing_common.graph_scan import new_topics
from batwing_common.node_main import run_node
from batwing_common.worker import worker_died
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
    ParamSpec('drain_period_s', 0.02, 'take the queued messages this often [s]: each pass '
              'takes all of them, so a longer period means fewer, larger passes (less CPU per '
              'message) within queue_depth; 0 = again as soon as one arrives (polled every '
              '0.5 ms)', min=0.0, max=0.5),
    ParamSpec('graph_scan_period_s', 0.5, 'look for new topics this often [s]',
              min=0.05, max=60.0),
    ParamSpec('queue_depth', 2000, 'subscription history depth (messages buffered in DDS)',
              min=1, max=100000),
    ParamSpec('metadata_nodes', ['driver_node', 'sim_node', 'analysis_node', 'flap_profile'],
              'nodes whose parameters go into the custom_data, relative names in the '
              'recorder\'s namespace ([""] = none)'),
    ParamSpec('metadata_files', [''], 'YAML files whose text goes into the custom_data'),
    ParamSpec('metadata_timeout_s', 5.0, 'a metadata node\'s parameter request not answered '
              'within this is asked again [s]', min=0.1, max=600.0),
    ParamSpec('status_period_s', 1.0, 'period of the /diagnostics status [s]',
              min=0.1, max=60.0),
)


class RecorderNode(Node):
    """Subscribes raw to the selected topics and hands the bytes to a BagWriter."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder_node', **kwargs)
        p = declare_parameters(self, SPECS)
        self._wanted = TopicSelection.from_params(p)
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
        self._lock = threading.Lock()   # the bag and the order buffer: drain thread, executor
        self.exit_code, self.worker_error = 0, ''    # worker_died: a drain thread that died
        # name -> topic id; the offered QoS is that of the publishers present at subscription
        # (as rosbag2 records it: the MCAP channel, written then, and metadata.yaml must agree)
        self._subscribed: dict[str, int] = {}
        self._refused: set[str] = set()
        self._types = SeveralTypes()
        self._order = LogTimeOrder()
        self._window_ns = int(p['reorder_window_s'] * 1e9)
        self._written = 0
        self._status_last = (time.monotonic(), 0)
        self._last_flush = time.monotonic()

        meta, warnings = start_metadata(p, Path(os.environ.get('BATWING_ROOT', os.getcwd())))
        for w in warnings:
            self.get_logger().warning(w)
        self._write_error: BagWriteError | None = None
        try:
            self._bag.update_custom_data(meta)
        except BagWriteError as exc:
            raise ParameterError('output', output, f'a place with room for the bag ({exc}; '
                                 f'{exc.outcome})') from None
        self._params = ParameterCollector(self, p['metadata_nodes'], self._note,
                                          p['metadata_timeout_s'])
        # its own name, hidden (leading '_'), and no global arguments: a launch file's
        # `-r __node:=recorder_node` would otherwise rename it too (two nodes of one name)
        self._drain = DrainedSubscriptions.beside(self, on_pass=self._drain_pass,
                                                  on_error=self._on_drain_error,
                                                  on_died=self._on_drain_died,
                                                  period_s=p['drain_period_s'])

        from batwing_msgs.msg import RigStatus
        from diagnostic_msgs.msg import DiagnosticArray
        from batwing_common.qos import STATUS
        self._firmware_seen = False
        self._rig_sub = self.create_subscription(RigStatus, topics.RIG_STATUS,
                                                 self._on_rig_status, STATUS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._scan()
        self.create_timer(p['graph_scan_period_s'], self._scan)
        self.create_timer(p['status_period_s'], self._status)
        self._drain.start()
        self.get_logger().info(f'recording to {self._bag.path} ({p["storage"]})')

    # --- topic discovery ---------------------------------------------------------------------
    def _scan(self) -> None:
        if self._write_error is not None:
            return
        known = self._subscribed.keys() | self._refused
        graph = self.get_topic_names_and_types()
        for topic in new_topics(graph, self.get_publishers_info_by_topic, self._wanted, known,
                                {self._drain.node_name}):
            name, msgtype, infos = topic.name, topic.msgtype, topic.publishers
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
            self._drain.add(tid, cls, name, subscription_qos(offered, self._depth),
                            resolve=False)    # the graph's own name, as recorded
            self._subscribed[name] = tid
            self._types.recording(name, msgtype)
            self.get_logger().info(f'recording {name} [{msgtype}]')
        for name, types, recorded in self._types.new(graph):
            self.get_logger().warning(f'{name} has several types {types}; recording {recorded}')
        self._params.poll()

    # --- run metadata -------------------------------------------------------------------------
    def _on_rig_status(self, msg: Any) -> None:
        entries = None if self._firmware_seen else firmware_entries(msg)
        if entries is not None:
            self._firmware_seen = True
            self._note(entries)
            # the first that names it is all it needs: no executor wake-up at 10 Hz from here
            # on (the bag records rig_status through the drain, not this subscription)
            self.destroy_subscription(self._rig_sub)

    def _note(self, entries: dict[str, str]) -> None:
        """Run metadata into the bag's custom_data (nothing after a write failure)."""
        with self._lock:
            if self._write_error is None:
                try:
                    self._bag.update_custom_data(entries)
                except BagWriteError as exc:
                    self._on_write_error(exc)

    # --- the drain thread -----------------------------------------------------------------
    def _drain_pass(self, queues: Sequence[tuple[Taker, int]]) -> int:
        """One pass over the subscriptions; write what the reorder buffer releases; flush the
        bag every flush_interval_s."""
        with self._lock:
            got, watermark = drain_pass(queues, self._order, self._window_ns)
            self._write_released(watermark)
            now = time.monotonic()
            if now - self._last_flush >= self._flush_s:
                self._bag.flush()
                self._last_flush = now
        return got

    def _on_drain_error(self, exc: BaseException) -> bool:
        """A pass failed: the drain stops (a failed write: the bag is closed as of its last
        flush; anything else: one ERROR line unless the context is shutting down)."""
        if isinstance(exc, BagWriteError):
            self._on_write_error(exc)
        elif self.context.ok():
            self.get_logger().error(f'drain failed: {exc!r}')
        return False

    def _on_drain_died(self, why: str) -> None:
        """The drain thread ended unexpectedly (not by a failed write, which keeps the node up
        reporting ERROR and exits 1 at the stop): ERROR on /diagnostics, exit 3."""
        if self._write_error is None:
            worker_died(self, why, self._status)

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
                              message=f'recording {len(self._subscribed)} topics',
                              hardware_id=str(self._bag.path))
        error = self._write_error
        if error is not None:  # message 'write failed: ENOSPC (...): <file>'
            st.level, st.message = DiagnosticStatus.ERROR, str(error)
        elif self.worker_error:   # the drain thread died: nothing more is recorded
            st.level, st.message = DiagnosticStatus.ERROR, self.worker_error
        st.values = [KeyValue(key=k, value=v) for k, v in status_values(
            written=self._written, rate_msg_per_s=rate, files=len(self._bag.files),
            late=self._order.late, topics=list(self._subscribed), error=error)]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(arr)

    def close(self) -> None:
        """Stop the drain thread, take what is left, close the bag (metadata.yaml)."""
        started = time.monotonic()
        stopped = self._drain.stop(timeout_s=3.0)
        if not stopped:     # never two passes at once: the bag closes as of its last pass
            print('[recorder_node] the drain thread was still in its pass 3 s after the stop: '
                  'closing without a final drain', flush=True)
        try:        # what is left, until a pass finds nothing (at most 5 s: the graph stops too)
            while (stopped and self._write_error is None and self._drain.drain_once()
                   and time.monotonic() - started < 5.0):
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
            print(f'[recorder_node] bag closed: {self._bag.path} ({self._written} messages; '
                  f'stop took {time.monotonic() - started:.2f} s)', flush=True)
        else:
            print(f'[recorder_node] {self._write_error}; {self._write_error.outcome}',
                  flush=True)
        self._drain.close()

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
