"""batwing-run's side of driver_node's lifecycle: configure, then activate (lifecycle_msgs).

driver_node is a managed node (DRIVER.md); batwing-run starts it with ``autostart:=false`` and
calls its ``change_state`` service as ``ros2 lifecycle set /batwing/driver_node configure`` and
``activate`` do. configure is retried every ``retry_s`` while it fails (a board not plugged in
yet, a silent device: the job's link timeout and its PROBLEM line come from RigStatus as
before); activate follows the first configure that succeeds, once the recorder records the
rig's and the twin's sample topics (:func:`wait_recorded`: the bag then has their first
samples).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Collection, Sequence

from batwing_common.topics import NAMESPACE

RETRY_S = 1.0


#: how long activate waits at most for the recorder to record the rig's and the twin's topics
RECORDER_WAIT_S = 30.0


def unrecorded(node: Any, topics: Sequence[str], recorder: str, namespace: str) -> list[str]:
    """Those of ``topics`` that the recorder (node ``recorder`` in ``namespace``) does not
    subscribe to yet, by the ROS graph as ``node`` sees it: its subscriptions belong to its
    hidden drain node ``_<recorder>_drain`` (batwing_common.drain)."""
    drain = f'_{recorder}_drain'
    missing = []
    for topic in topics:
        infos = node.get_subscriptions_info_by_topic(topic)
        if not any(i.node_name == drain and i.node_namespace == namespace for i in infos):
            missing.append(topic)
    return missing


def sample_topics(nodes: Collection[str]) -> list[str]:
    """The sample topics (relative names) of these nodes that a bag must hold from their
    start: the rig's (driver_node), and the twin's (sim_node)."""
    from batwing_common import topics as t
    out = [t.MOTOR_CURRENTS] if 'driver_node' in nodes else []
    if 'sim_node' in nodes:
        out += [t.SIM_JOINT_STATES, t.SIM_AERO_WRENCH, t.SIM_TIP, t.SIM_MOTOR_CURRENTS]
    return out


def recorded_first(nodes: set[str]) -> list[str]:
    """The topics the recorder must record before the driver activates, for a job of these
    nodes: the rig's samples, and the twin's (sim_node publishes them from its start)."""
    from batwing_common import topics as t
    return [t.full(n) for n in sample_topics({'driver_node', *nodes})]


def wait_recorded(node: Any, topics: Sequence[str], stop: threading.Event,
                  say: Callable[[str], None], recorder: str = 'recorder_node',
                  namespace: str = NAMESPACE, timeout_s: float = RECORDER_WAIT_S) -> bool:
    """Wait until the recorder subscribes to every one of ``topics`` (their publishers exist:
    the driver's from its start, sim_node's), so that the bag has the rig's first sample and
    the twin's; False (one line) after ``timeout_s`` or a stop. Under load the recorder's graph
    scan once saw the rig's topics 3 s after the publishers came, and the bag missed the first
    second of the flap and of the twin (CI, 25 December)."""
    t0 = time.monotonic()
    while True:
        missing = unrecorded(node, topics, recorder, namespace)
        if not missing:
            return True
        if time.monotonic() - t0 > timeout_s:
            say(f'  the recorder does not record {", ".join(missing)} after {timeout_s:g} s: '
                f'activating the driver anyway (the bag misses their start)')
            return False
        if stop.wait(0.05):
            return False


def drive_driver(node: Any, stop: threading.Event, say: Callable[[str], None],
                 name: str = 'driver_node', retry_s: float = RETRY_S,
                 before_activate: Callable[[], object] | None = None,
                 may_go_on: Callable[[], bool] | None = None) -> threading.Thread:
    """Start a thread that configures and activates ``name`` through ``node`` (spun
    elsewhere); it ends when the driver is active or ``stop`` is set. ``before_activate``
    runs between the two (batwing-run: :func:`wait_recorded`). ``may_go_on`` is asked before
    each transition (each configure try, the activate); False ends the thread with none
    requested (batwing-run: another batwing graph has been seen on the domain)."""
    from lifecycle_msgs.srv import ChangeState

    client = node.create_client(ChangeState, f'{name}/change_state')

    def call(label: str) -> bool | None:
        req = ChangeState.Request()
        req.transition.label = label
        future = client.call_async(req)
        while not future.done():
            if stop.wait(0.02):
                return None
        result = future.result()
        return bool(result is not None and result.success)

    def run() -> None:
        while not stop.is_set() and not client.wait_for_service(timeout_sec=0.5):
            pass
        failures = 0
        while not stop.is_set():
            if may_go_on is not None and not may_go_on():
                return
            t0 = time.monotonic()
            ok = call('configure')
            if ok is None:
                return
            if ok:
                say(f'  {name} configured ({time.monotonic() - t0:.1f} s)')
                if before_activate is not None:
                    before_activate()
                if stop.is_set() or (may_go_on is not None and not may_go_on()):
                    return
                if call('activate'):
                    say(f'  {name} active')
                else:
                    say(f'  {name}: activate failed (its log says why)')
                return
            failures += 1
            if failures == 1:
                say(f'  {name}: configure failed (its log says why); retrying every '
                    f'{retry_s:g} s')
            if stop.wait(retry_s):
                return

    def guarded() -> None:
        try:
            run()
        except Exception as exc:  # noqa: BLE001 - the job's node going away ends the thread
            if stop.is_set() or not node.context.ok():
                return            # the job is stopping: its context or client is gone
            say(f'  {name}: lifecycle transitions stopped: {exc!r}')

    thread = threading.Thread(target=guarded, name='driver-lifecycle', daemon=True)
    thread.start()
    return thread


__all__ = ['RECORDER_WAIT_S', 'RETRY_S', 'drive_driver', 'recorded_first', 'sample_topics',
           'unrecorded', 'wait_recorded']
