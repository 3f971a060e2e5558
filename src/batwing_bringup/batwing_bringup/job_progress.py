"""batwing-run's own node: what it hears of the graph while the graph runs.

:class:`Progress` subscribes to the rig status, the flap commands and /diagnostics (the
recorder's); :func:`progress_line` and :func:`nodes_seen_text` format what it heard without ROS
(tests: src/batwing_bringup/test/test_job_progress.py).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, Callable, Sequence

from batwing_bringup.graph import LINK_NAMES, LINK_UP, NAMESPACE, other_graph
from batwing_bringup.job_events import RigEvents

#: the driver's /diagnostics status (batwing_driver.node), whose wing_* values the job reports
DRIVER_STATUS = 'batwing_driver: rig link'


def nodes_seen_text(expected: Sequence[str], names: Sequence[str]) -> str:
    """The expected nodes, each one not on the domain yet marked '(not yet)'."""
    seen = set(names)
    return ', '.join(f'{n}{"" if n in seen else " (not yet)"}' for n in expected)


def progress_line(t_s: float, duration_s: float, cmd: Any, rig: Any,
                  rec: dict[str, str]) -> str:
    """The progress line: time, the last FlapCommand, the last RigStatus, the recorder's
    diagnostics values (each may be missing yet: None, an empty dict)."""
    f_cmd = (f'{cmd.frequency_hz:4.2f} Hz' if cmd is not None and cmd.enable else
             ('stop' if cmd is not None else '-'))
    if rig is not None:
        rig_txt = (f'f_meas {rig.measured_frequency_hz:4.2f} Hz  rig {rig.frames_received:7d}'
                   f' frames ({rig.sample_rate_hz:5.1f}/s)  link '
                   f'{LINK_NAMES.get(rig.link_state, rig.link_state)}'
                   + (' (hardware-free)' if rig.hardware_free else ''))
    else:
        rig_txt = 'rig: no status yet'
    rec_txt = (f'  recorded {rec.get("messages", "?")} msgs ({rec.get("rate_msg_per_s", "?")}'
               f'/s)' if rec else '')
    return f't {t_s:5.1f}/{duration_s:.0f} s  f_cmd {f_cmd}  {rig_txt}{rec_txt}'


class Progress:
    """Subscribes to rig status, flap commands and diagnostics; formats one line."""

    def __init__(self, expected_nodes: Sequence[str] = ()) -> None:
        import rclpy
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from batwing_common import topics
        from batwing_common.qos import COMMANDS, STATUS
        rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
        from batwing_msgs.msg import FlapCommand, RigStatus
        from diagnostic_msgs.msg import DiagnosticArray
        self.node = Node('batwing_run', namespace=NAMESPACE)
        self.expected = list(expected_nodes)
        self.rig: Any = None
        self.link_up_seen = False
        self.command: Any = None
        self.command_at: float | None = None
        self.recorder: dict[str, str] = {}
        self.recorder_level: int | None = None
        self.recorder_message = ''
        #: latches, link losses, rig restarts, stretches without rig data (job_events)
        self.events = RigEvents()
        self.node.create_subscription(RigStatus, topics.RIG_STATUS, self._on_status, STATUS)
        self.node.create_subscription(FlapCommand, topics.FLAP_COMMAND, self._on_command,
                                      COMMANDS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 50)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.spin_error: str | None = None
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception as exc:  # noqa: BLE001
                if self._stop.is_set() or not self.node.context.ok():
                    break                      # shutting down
                if self.spin_error is None:    # a callback's bug: say it once, go on
                    self.spin_error = repr(exc)
                    print(f'batwing-run: progress callback failed: {exc!r}', file=sys.stderr,
                          flush=True)

    def _on_status(self, msg: Any) -> None:
        self.events.status(time.monotonic(), msg)
        self.rig = msg
        if msg.link_state == LINK_UP:
            self.link_up_seen = True

    def _on_command(self, msg: Any) -> None:
        self.command = msg
        if self.command_at is None:
            self.command_at = time.monotonic()

    def node_names(self) -> list[str]:
        """Every node name on the domain (this job's own batwing_run included)."""
        return list(self.node.get_node_names())

    def other_graph(self, window_s: float, stop: threading.Event,
                    allowed: frozenset[str] = frozenset()) -> list[str]:
        """Listen ``window_s`` for discovery; the batwing nodes of another graph (as soon as
        one is seen; ``allowed`` ones expected on another host excepted), or an empty list."""
        return self.watch_start(frozenset(), allowed, time.monotonic() + window_s, set,
                                stop) or []

    def watch_start(self, started: frozenset[str], allowed: frozenset[str], until: float,
                    running: Callable[[], set[str]], stop: threading.Event) -> list[str] | None:
        """Watch the domain while this job's ``started`` nodes come up: another graph's
        batwing nodes as soon as they are seen (each started name once is taken for this
        job's; twice, another graph has it too); [] once every node still ``running()`` is
        seen and the monotonic time ``until`` has passed; None if ``stop`` is set first."""
        while True:
            names = self.node_names()
            found = other_graph(names, allowed=allowed, started=started)
            if found:
                return found
            if time.monotonic() >= until and running() <= set(names):
                return []
            if stop.wait(0.1):
                return None

    def nodes_seen(self) -> str:
        try:
            names = self.node_names()
        except Exception:  # noqa: BLE001
            return '?'
        return nodes_seen_text(self.expected, names)

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name == DRIVER_STATUS:
                self.events.diagnostics({kv.key: kv.value for kv in st.values})
            if st.name == 'recorder_node':
                self.recorder = {kv.key: kv.value for kv in st.values}
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                if self.recorder_level is None or level >= self.recorder_level:
                    self.recorder_level, self.recorder_message = level, st.message

    def started(self, t: float) -> None:
        """The run starts at ``t`` (graph ready): its rig events count from then on."""
        self.events.started(t)

    def line(self, t_s: float, duration_s: float) -> str:
        return (progress_line(t_s, duration_s, self.command, self.rig, self.recorder)
                + self.events.progress_text(time.monotonic()))

    def close(self) -> None:
        import rclpy
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown()
