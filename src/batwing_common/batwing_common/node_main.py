"""The Jazzy node ``main()``: init, build the node, spin, shut down cleanly.

A node factory that raises :class:`~batwing_common.params.ParameterError` makes the process log
one line and exit with status 2. SIGINT and SIGTERM make it exit with status 0 after the node's
``close()`` (stop motors, close files, join threads) and ``destroy_node()``, whenever they
arrive: a signal that comes while the node is still being built is held until the node exists,
so that nothing it started (threads, child processes, open ports) is left behind.
"""

from __future__ import annotations

import signal
import sys
from typing import Callable, Sequence

from batwing_common.params import ParameterError

EXIT_BAD_PARAMETER = 2
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def run_node(factory: Callable[[], object], args: Sequence[str] | None = None,
             multithreaded: bool = False) -> int:
    """Create the node from ``factory`` and spin it until shutdown; return the exit code."""
    import rclpy
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)
    from rclpy.signals import SignalHandlerOptions

    # The signals are this function's: rclpy's own handler would only shut the context down,
    # and one arriving inside the factory would be lost or leave a half-built node behind.
    starting = True
    interrupted = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal interrupted
        if starting:
            interrupted = True  # finish building the node, then stop cleanly
        else:
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, on_signal) for sig in _STOP_SIGNALS}
    rclpy.init(args=list(args) if args is not None else None,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        starting = False
        if interrupted:
            return 0
        executor = MultiThreadedExecutor() if multithreaded else SingleThreadedExecutor()
        executor.add_node(node)
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            starting = True
            executor.shutdown(timeout_sec=0.5)
        return 0
    finally:
        starting = True  # a second signal during clean-up must not interrupt it
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
