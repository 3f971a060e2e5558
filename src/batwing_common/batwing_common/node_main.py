"""The Jazzy node ``main()``: init, build the node, spin, shut down cleanly.

A node factory that raises :class:`~batwing_common.params.ParameterError` makes the process log
one line and exit with status 2. SIGINT and SIGTERM make it exit with status 0 after the node's
``close()`` (stop motors, close files, join threads) and ``destroy_node()``, whenever they
arrive: a signal that comes while the node is still being built is held until the node exists,
so that nothing it started (threads, child processes, open ports) is left behind. The handler
never raises (it sets a flag the spin loop reads): one raised inside rclpy's C++ take_message
came out as pybind11's "Unable to convert call argument '0'", a traceback and exit 1.

A node whose work thread ends unexpectedly sets ``exit_code`` to :data:`EXIT_WORKER_DIED` (3)
and shuts its context down (:func:`batwing_common.worker.worker_died`: ERROR on /diagnostics
with the cause first); an executor callback that raises is the same failure of the node (its
``report_failure()`` or one ERROR status on /diagnostics, exit 3), never a bare traceback.

A signal must also reach a spinning executor that waits without a timeout. Python runs a signal
handler in the main thread only between bytecodes, and an executor blocked in ``rcl_wait`` is in
C: with ``use_sim_time`` and no /clock every timer is on a ROS time that does not advance, so
``rcl_wait`` gets no timeout from them and never returns. The handler would run at the next
message, which may never come. So the process's wakeup fd (:func:`signal.set_wakeup_fd`) is a
socket: the C-level handler writes the signal's number to it at once, a thread reading it wakes
the executor (:meth:`Executor.wake`), ``rcl_wait`` returns, and the Python handler runs. Idle,
this costs nothing (no polling timeout).

A stop is bounded: from the first SIGINT/SIGTERM the process has :data:`STOP_DEADLINE_S` (5 s)
to close the node and shut rclpy down. Past it, :mod:`faulthandler`'s own C thread (it needs
neither the GIL nor the main thread) writes every thread's stack to stderr, which is the node's
log under batwing-run, under a line ``Timeout (0:00:05)!``, and ends the process with status 1.
Once run_node has returned, the interpreter's exit (threads that are not daemons, the modules'
finalization, rclpy's and Fast DDS's objects) has :data:`EXIT_DEADLINE_S` (3 s) more, the same
way (``Timeout (0:00:03)!``); only C++ static destructors after the interpreter are outside it.
Nothing else ends a node whose parent is gone (the job killed by SIGKILL sends SIGTERM through
the lifeline, and nobody escalates after it): a driver stuck in its stop would go on sending
heartbeats, so the firmware's watchdog would never stop the motors. The normal stop takes
0.05-0.5 s.

Garbage collector (``BATWING_GC``, read when the node has been built): ``freeze`` (the default)
collects once and then moves every object alive at that point (the node, rclpy, numpy, numba,
...: some 140,000 in sim_node) to the permanent generation with :func:`gc.freeze`, so that a
later full collection no longer scans them: in sim_node a full collection takes 35-60 ms
before the freeze and under 0.01 ms after it (it would hold the GIL, and so stall the publisher
or reader thread, that long). Young collections are left as they are (in sim_node at 500 Hz
about one every 10 s, well under 1 ms). ``default`` leaves the collector untouched. Any other
value is refused like a bad parameter (exit status 2, one line naming it).
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import socket
import sys
import threading
from typing import Callable, Sequence

from batwing_common.params import ParameterError

EXIT_BAD_PARAMETER = 2
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
GC_ENV = 'BATWING_GC'
GC_MODES = ('freeze', 'default')


#: exit status of a node whose work thread ended unexpectedly (its /diagnostics says why)
EXIT_WORKER_DIED = 3


#: the longest a node's stop may take after its first stop signal (then its threads' stacks
#: are written to stderr and the process exits with status 1)
STOP_DEADLINE_S = 5.0

_deadline_lock = threading.Lock()
_deadline_armed = False


def arm_stop_deadline() -> bool:
    """Start the stop's deadline, STOP_DEADLINE_S (once per process; a second stop signal does
    not extend it). True if this call armed it."""
    global _deadline_armed
    with _deadline_lock:
        if _deadline_armed:
            return False
        _deadline_armed = True
    faulthandler.dump_traceback_later(STOP_DEADLINE_S, repeat=False, file=sys.stderr, exit=True)
    return True


#: after a stopped node's run_node has returned: the interpreter's own exit (joining threads
#: that are not daemons, finalizing modules, rclpy's and Fast DDS's objects among them) has
#: this long before the same stacks-and-exit
EXIT_DEADLINE_S = 3.0


def arm_exit_deadline() -> bool:
    """After a stop signal (the stop deadline armed): a fresh deadline, EXIT_DEADLINE_S, for
    the interpreter's exit; it stays armed past run_node's return. False if no stop came."""
    with _deadline_lock:
        if not _deadline_armed:
            return False
    faulthandler.dump_traceback_later(EXIT_DEADLINE_S, repeat=False, file=sys.stderr, exit=True)
    return True


def cancel_stop_deadline() -> None:
    """The stop is over (or the process runs on, e.g. a test that built a node in-process)."""
    global _deadline_armed
    with _deadline_lock:
        if _deadline_armed:
            faulthandler.cancel_dump_traceback_later()
        _deadline_armed = False


#: set by run_node's stop signal: a node's long wait (a transition, a device's boot) that
#: runs inside its construction or a callback checks :func:`stop_requested` and ends early,
#: so that SIGINT/SIGTERM still exit within 2 s
STOP_REQUESTED = threading.Event()


def stop_requested() -> bool:
    """A stop signal has come (see STOP_REQUESTED)."""
    return STOP_REQUESTED.is_set()


def gc_mode(environ: dict[str, str] | None = None) -> str:
    """The collector mode asked for by ``$BATWING_GC`` (empty or unset: ``freeze``)."""
    value = (os.environ if environ is None else environ).get(GC_ENV, '').strip().lower()
    if not value:
        return 'freeze'
    if value not in GC_MODES:
        raise ValueError(f'{GC_ENV}={value!r}: expected one of {", ".join(GC_MODES)}')
    return value


def apply_gc_mode(mode: str) -> int:
    """Apply a :func:`gc_mode` (after the node is built); return the number of frozen objects."""
    if mode == 'freeze':
        gc.collect()      # garbage of the construction is freed, not frozen for good
        gc.freeze()
    elif mode != 'default':
        raise ValueError(f'unknown gc mode {mode!r}: expected one of {", ".join(GC_MODES)}')
    return gc.get_freeze_count()


class SignalWakeup:
    """While open, every signal with a Python handler calls ``target`` (if set) from a thread.

    The C-level signal handler writes to this wakeup fd at once, whatever the main thread is
    blocked in; ``target`` (e.g. an executor's ``wake``) makes that blocking call return so that
    the Python handler can run. Open and close it in the main thread.
    """

    def __init__(self) -> None:
        self.target: Callable[[], object] | None = None
        #: called with each signal number that arrives (before ``target``), from the thread
        self.on_signal: Callable[[int], object] | None = None
        self._rx, self._tx = socket.socketpair()
        self._tx.setblocking(False)
        self._previous = signal.set_wakeup_fd(self._tx.fileno(), warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._run, name='signal_wakeup', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                data = self._rx.recv(64)
            except OSError:
                return
            if not data:
                return       # the write end was closed
            seen = self.on_signal
            if seen is not None:
                for signum in set(data):
                    seen(signum)
            target = self.target
            if target is not None:
                try:
                    target()
                except Exception:  # noqa: BLE001 - an executor already shut down: nothing to wake
                    pass

    def close(self) -> None:
        self.target = None
        signal.set_wakeup_fd(self._previous)
        self._tx.close()
        self._thread.join(timeout=1.0)
        self._rx.close()


def run_node(factory: Callable[[], object], args: Sequence[str] | None = None,
             multithreaded: bool = False) -> int:
    """Create the node from ``factory`` and spin it until shutdown; return the exit code."""
    import rclpy
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)
    from rclpy.signals import SignalHandlerOptions

    # The signals are this function's: rclpy's own handler would only shut the context down,
    # and one arriving inside the factory would be lost or leave a half-built node behind.
    interrupted = False

    def on_signal(signum: int, frame: object) -> None:
        # Never raises: the handler runs wherever the main thread is, and an exception raised
        # inside rclpy's C++ take_message (its conversion of a message to Python runs Python
        # code, and so this handler) came out as pybind11's RuntimeError "Unable to convert
        # call argument '0'", a traceback and exit 1 (wing_tf_node at a stop, issue #24).
        # The flag ends the spin below; the wakeup fd's thread wakes the executor.
        nonlocal interrupted
        arm_stop_deadline()  # also from the wakeup thread: whichever runs first
        interrupted = True  # while building: finish the node, then stop cleanly
        STOP_REQUESTED.set()     # long waits inside the node's construction may end early

    try:
        mode = gc_mode()
    except ValueError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    previous = {sig: signal.signal(sig, on_signal) for sig in _STOP_SIGNALS}
    rclpy.init(args=list(args) if args is not None else None,
               signal_handler_options=SignalHandlerOptions.NO)
    wakeup = SignalWakeup()
    # the deadline starts when the signal arrives, even while the main thread is stuck in C
    # (its Python handler would run only when it gets back to Python)
    wakeup.on_signal = lambda signum: signum in _STOP_SIGNALS and arm_stop_deadline()
    node = None
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        if interrupted:
            return 0
        apply_gc_mode(mode)
        if interrupted:
            return 0
        executor = MultiThreadedExecutor() if multithreaded else SingleThreadedExecutor()
        executor.add_node(node)
        # a stop signal triggers a guard condition with a callback: spin_once runs it and
        # returns, so the loop sees the flag (executor.wake only rebuilds rclpy's wait set and
        # does not return from spin_once: with use_sim_time and no /clock, where no timer
        # fires, a stop was ignored); no periodic wake-up of an idle node
        stop_guard = node.create_guard_condition(lambda: None)
        wakeup.target = stop_guard.trigger
        try:
            while not interrupted and node.context.ok():
                executor.spin_once()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001 - an executor callback failed: the node fails
            if not interrupted and node.context.ok():
                from batwing_common.worker import cause, worker_died
                worker_died(node, cause('executor callback', exc),
                            getattr(node, 'report_failure', None))
        finally:
            wakeup.target = None
            executor.shutdown(timeout_sec=0.5)
        # a node whose work thread died sets exit_code (EXIT_WORKER_DIED) and shuts the
        # context down: the process says so in its status
        return int(getattr(node, 'exit_code', 0) or 0)
    except KeyboardInterrupt:   # a signal between the node's construction and the spin
        return 0
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        wakeup.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if not arm_exit_deadline():      # stopped by a signal: the exit is bounded too
            cancel_stop_deadline()
