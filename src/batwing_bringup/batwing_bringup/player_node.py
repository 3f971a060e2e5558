"""player_node: replays a rosbag2 bag onto its topics with the original timing.

Parameters: ``bag`` (directory), ``rate`` (time factor), ``start_offset_s``, ``topics`` (a
selection; all if empty), ``clock`` (publish rosgraph_msgs/Clock on /clock with the bag's time,
so nodes run with ``use_sim_time:=true`` follow the recording), ``clock_rate_hz``,
``start_delay_s`` (let subscribers connect first), ``loop``. Messages are published serialized,
as recorded (no deserialisation; only a topic whose batwing_msgs type changed since the bag was
recorded is rewritten in the installed definition: batwing_bringup.migrate), from a dedicated
thread that sleeps until each one is due;
the node exits 0 when the bag has been played (unless ``loop``).

Also runnable without ROS arguments: ``player_node BAG [--rate R] [--start S] [--clock]
[--topics T ...]`` translates them into the parameters above.
"""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any, Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from batwing_bringup.player import (PlaybackError, bag_topics, iter_playback, migrated_topics,
                                     select_topics)
from batwing_bringup.recorder_node import message_class
from batwing_common import topics
from batwing_common.stamps import split_ns
from batwing_common.node_main import run_node
from batwing_common.params import ParameterError, ParamSpec, declare_parameters

SPECS = (
    ParamSpec('bag', '', 'bag directory to play (required)'),
    ParamSpec('rate', 1.0, 'playback speed factor', min=0.01, max=100.0),
    ParamSpec('start_offset_s', 0.0, 'skip this much of the bag\'s start [s]', min=0.0,
              max=1e7),
    ParamSpec('topics', [''], 'topics to play; [""] = all'),
    ParamSpec('clock', False, 'publish /clock (rosgraph_msgs/Clock) with the bag time'),
    ParamSpec('clock_rate_hz', 100.0, 'rate of /clock in bag time [Hz]', min=1.0, max=10000.0),
    ParamSpec('start_delay_s', 1.0, 'wait this long for subscribers before playing [s]',
              min=0.0, max=60.0),
    ParamSpec('loop', False, 'play the bag again when it ends'),
)


def _qos(reliability: str, durability: str, depth: int) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(depth, 100),
        reliability=(ReliabilityPolicy.BEST_EFFORT if reliability == 'best_effort'
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


#: exit status when the bag could not be played to its end (a damaged chunk, a read error)
EXIT_PLAYBACK_FAILED = 1


class PlayerNode(Node):
    """Publishes a bag's messages from a thread, paced by the wall clock."""

    def __init__(self) -> None:
        super().__init__('player_node')
        p = declare_parameters(self, SPECS)
        if not p['bag']:
            raise ParameterError('bag', p['bag'], 'a bag directory')
        self._p = p
        try:
            available = bag_topics(p['bag'])
            names = select_topics(available, [t for t in p['topics'] if t])
        except PlaybackError as exc:
            raise ParameterError('topics', p['topics'], str(exc)) from None
        except Exception as exc:  # noqa: BLE001 (rosbags raises several kinds)
            raise ParameterError('bag', p['bag'], f'a readable rosbag2 bag ({exc})') from None
        self._pubs: dict[str, Any] = {}
        for name in names:
            t = available[name]
            self._pubs[name] = self.create_publisher(
                message_class(t.msgtype), name, _qos(t.reliability, t.durability, t.depth))
        self._clock_pub = None
        if p['clock']:
            from rosgraph_msgs.msg import Clock
            self._clock_cls = Clock
            self._clock_pub = self.create_publisher(Clock, topics.CLOCK, 10)
        from batwing_common.worker import diagnostics_publisher
        diagnostics_publisher(self)      # matched before a failure needs it
        self._stop = threading.Event()
        self.played = 0
        self.exit_code = 0
        self._thread = threading.Thread(target=self._play, name='player', daemon=True)
        self._thread.start()
        self.get_logger().info(f'playing {p["bag"]}: {len(names)} topics at rate {p["rate"]}')
        migrated = [t for t in migrated_topics(p['bag']) if t in self._pubs]
        if migrated:
            self.get_logger().info(f'recorded with older definitions, rewritten in the installed '
                                   f'ones: {migrated}')

    def _publish_clock(self, t_ns: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = split_ns(t_ns)
        self._clock_pub.publish(msg)

    def _play(self) -> None:
        p = self._p
        if self._stop.wait(p['start_delay_s']):
            return
        clock_step_ns = int(1e9 / p['clock_rate_hz'])
        try:
            while True:
                t0 = time.monotonic()
                last_clock = None
                for due in iter_playback(p['bag'], list(self._pubs), p['rate'],
                                         p['start_offset_s']):
                    wait = t0 + due.delay_s - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        return
                    if self._clock_pub is not None and (
                            last_clock is None or due.bag_time_ns - last_clock >= clock_step_ns):
                        self._publish_clock(due.bag_time_ns)
                        last_clock = due.bag_time_ns
                    self._pubs[due.topic].publish(due.data)
                    self.played += 1
                if not p['loop'] or self._stop.is_set():
                    break
        except Exception as exc:  # noqa: BLE001 (context shut down under us, bad bag)
            if not self._stop.is_set():
                # a damaged bag (a chunk's CRC, a cut file): said, and the exit is non-zero
                # (it used to exit 0 after 3 of 20003 messages)
                self.exit_code = EXIT_PLAYBACK_FAILED
                why = (f'playback stopped after {self.played} messages: {exc!r}; the bag is '
                       f"damaged or unreadable there: 'batwing-bag-recover {p['bag']}' keeps "
                       f'every intact chunk (exit {EXIT_PLAYBACK_FAILED})')
                self.get_logger().error(why)
                self._report_error(why)
        self.get_logger().info(f'played {self.played} messages')
        if not self._stop.is_set():
            time.sleep(0.5)  # let the last messages leave before the process ends
            self.context.try_shutdown()

    def _report_error(self, why: str) -> None:
        """ERROR on /diagnostics (status ``player_node``) with the cause, as every node's
        failed work thread (batwing_common.worker)."""
        from batwing_common.worker import wait_acked, publish_error
        try:
            publish_error(self, 'player_node', why, EXIT_PLAYBACK_FAILED)
            wait_acked(self)
        except Exception:  # noqa: BLE001 - the context went meanwhile: the log line says it
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


def _ros_args_from_cli(argv: Sequence[str]) -> list[str]:
    """``BAG --rate R ...`` -> ``--ros-args -p bag:=BAG -p rate:=R ...``."""
    ap = argparse.ArgumentParser(prog='player_node', description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('--rate', type=float, default=1.0)
    ap.add_argument('--start', type=float, default=0.0, help='start offset [s]')
    ap.add_argument('--topics', nargs='+', default=[])
    ap.add_argument('--clock', action='store_true')
    ap.add_argument('--clock-rate', type=float, default=100.0)
    ap.add_argument('--delay', type=float, default=1.0)
    ap.add_argument('--loop', action='store_true')
    a = ap.parse_args(list(argv))
    out = ['--ros-args', '-p', f'bag:={a.bag}', '-p', f'rate:={a.rate!r}',
           '-p', f'start_offset_s:={a.start!r}', '-p', f'clock:={str(a.clock).lower()}',
           '-p', f'clock_rate_hz:={a.clock_rate!r}', '-p', f'start_delay_s:={a.delay!r}',
           '-p', f'loop:={str(a.loop).lower()}']
    if a.topics:
        out += ['-p', f'topics:=[{",".join(a.topics)}]']
    return out


def main(args: list[str] | None = None) -> int:
    import sys
    argv = list(sys.argv if args is None else args)
    cut = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    if cut > 1:     # ``BAG --rate R ...`` before any ``--ros-args -r __ns:=...`` of its own
        argv = argv[:1] + _ros_args_from_cli(argv[1:cut]) + argv[cut + 1:]
    return run_node(PlayerNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
