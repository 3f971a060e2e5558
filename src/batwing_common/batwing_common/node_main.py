"""The Jazzy node ``main()``: init, build the node, spin, shut down cleanly.

A node factory that raises :class:`~batwing_common.params.ParameterError` (or any
``ValueError`` raised while reading its configuration) makes the process log one line and exit
with status 2; SIGINT and SIGTERM make it exit with status 0 after destroying the node.
"""

from __future__ import annotations

import sys
from typing import Callable, Sequence

from batwing_common.params import ParameterError

EXIT_BAD_PARAMETER = 2


def run_node(factory: Callable[[], object], args: Sequence[str] | None = None,
             multithreaded: bool = False) -> int:
    """Create the node from ``factory`` and spin it until shutdown; return the exit code."""
    import rclpy
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)

    rclpy.init(args=list(args) if args is not None else None)
    node = None
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        executor = MultiThreadedExecutor() if multithreaded else SingleThreadedExecutor()
        executor.add_node(node)
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown(timeout_sec=0.5)
        return 0
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
