"""A node's work thread that ends unexpectedly: the one rule of every batwing node.

A work thread (the driver's serial reader, a drain thread, the player's, an executor
callback's failure in a node without one) that ends while the node is not stopping makes the
node fail, never go quiet: :func:`worker_died` sets ``node.exit_code`` to
:data:`~batwing_common.node_main.EXIT_WORKER_DIED` (3), keeps the cause in
``node.worker_error``, prints one line ``[<node>] <cause>: exiting with status 3`` on stderr,
calls the node's own /diagnostics publisher (``report``: it shows ERROR with the cause, as
sim_node's ``_fail`` does) or publishes one ERROR status named after the node, and shuts the
node's context down, so that :func:`batwing_common.node_main.run_node` returns the status and
batwing-run (a PROBLEM line) and launch (``process has died ... exit code 3``) report it.

:func:`guarded` wraps a thread's target so that any way out of it that is not a stop (an
exception, BaseException included, or a plain return) is such a death.
"""

from __future__ import annotations

import sys
import traceback
from typing import Any, Callable

from batwing_common import topics
from batwing_common.node_main import EXIT_WORKER_DIED


def cause(where: str, exc: BaseException) -> str:
    """``'<where> stopped: RuntimeError('x') (at file.py:12)'``: the real cause, one line."""
    tb = traceback.extract_tb(exc.__traceback__)
    at = f' (at {tb[-1].filename.rsplit("/", 1)[-1]}:{tb[-1].lineno})' if tb else ''
    return f'{where} stopped: {exc!r}{at}'


def worker_died(node: Any, why: str, report: Callable[[], object] | None = None) -> bool:
    """Fail ``node`` because of ``why`` (see the module docstring); False if it failed before
    (the first cause is the one kept), or if the node's context is already shut down (a
    thread that met the node's own shutdown)."""
    if getattr(node, 'worker_error', ''):
        return False
    try:
        if not node.context.ok():
            return False    # shutting down already: a thread meeting that is no death
    except Exception:  # noqa: BLE001
        return False
    node.worker_error = why
    node.exit_code = EXIT_WORKER_DIED
    try:
        name = node.get_name()
    except Exception:  # noqa: BLE001 - a node being destroyed
        name = type(node).__name__
    print(f'[{name}] {why}: exiting with status {EXIT_WORKER_DIED}', file=sys.stderr,
          flush=True)
    _wait_matched(node)
    try:
        if report is not None:
            report()
        else:
            publish_error(node, name, why)
    except Exception:  # noqa: BLE001 - best effort: the context may already be going
        pass
    wait_acked(node)
    try:
        node.context.try_shutdown()
    except Exception:  # noqa: BLE001
        pass
    return True


def _wait_matched(node: Any, timeout_s: float = 1.0) -> None:
    """A node that fails right after it started may not have met the graph's /diagnostics
    subscribers yet (discovery takes a few hundred ms): wait up to ``timeout_s`` for one, so
    that the ERROR is not published to nobody (returns at once once one is matched, and after
    the timeout where the graph has none)."""
    import time
    deadline = time.monotonic() + timeout_s
    try:
        pubs = [p for p in list(node.publishers) if p.topic_name == topics.DIAGNOSTICS]
        while pubs and time.monotonic() < deadline and \
                not any(p.get_subscription_count() for p in pubs):
            time.sleep(0.02)
    except Exception:  # noqa: BLE001 - best effort
        pass


def wait_acked(node: Any, timeout_s: float = 0.5) -> None:
    """Let the ERROR status reach its subscribers before the context goes (reliable
    /diagnostics: at most ``timeout_s``)."""
    try:
        from rclpy.duration import Duration
        for pub in list(node.publishers):
            if pub.topic_name == topics.DIAGNOSTICS:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))
    except Exception:  # noqa: BLE001 - best effort
        pass


def diagnostics_publisher(node: Any) -> Any:
    """The /diagnostics publisher :func:`publish_error` uses, made at start-up by a node
    without one of its own, so that subscribers have matched it before a failure."""
    from diagnostic_msgs.msg import DiagnosticArray
    pub = getattr(node, '_worker_diag_pub', None)
    if pub is None:
        pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        node._worker_diag_pub = pub
    return pub


def publish_error(node: Any, name: str, why: str, status: int = EXIT_WORKER_DIED) -> None:
    """One DiagnosticArray on /diagnostics: status ``name``, level ERROR, message ``why``
    and the exit ``status`` (a node without a /diagnostics of its own: the player, the
    profile, wing_tf_node; see :func:`diagnostics_publisher`)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    pub = diagnostics_publisher(node)
    arr = DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.ERROR, name=name, message=why,
        values=[KeyValue(key='exit_status', value=str(status))])])
    arr.header.stamp = node.get_clock().now().to_msg()
    pub.publish(arr)


def guarded(target: Callable[[], object], where: str, stopping: Callable[[], bool],
            on_died: Callable[[str], object]) -> Callable[[], None]:
    """``target`` as a thread target whose unexpected end calls ``on_died(cause)``: an
    exception (any BaseException) or a return while ``stopping()`` is False."""
    def run() -> None:
        try:
            target()
        except BaseException as exc:  # noqa: BLE001 - the thread's end, reported
            if not stopping():
                on_died(cause(where, exc))
            return
        if not stopping():
            on_died(f'{where} ended unexpectedly')
    return run
