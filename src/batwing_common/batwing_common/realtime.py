"""Real-time mode for a node's sample-paced thread (ROS-free): SCHED_FIFO, mlockall, GIL hand-off.

A node's sample-paced thread (sim_node's publisher, driver_node's serial reader) calls
:func:`enter_realtime` first thing, from inside that thread:

- the calling thread (only it: on Linux pid 0 of ``sched_setscheduler`` is the calling thread)
  goes to ``SCHED_FIFO`` at ``priority`` (1-99), so that a wake-up preempts every normal thread
  of the machine at once instead of waiting for its turn;
- the process's memory is locked (``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``): no page
  of the process is paged out, and pages mapped later are locked as they are first touched
  (``MCL_ONFAULT`` spares the untouched parts of thread stacks; without it each 8 MB stack of
  the DDS threads would be populated);
- the interpreter's GIL switch interval is shortened (``sys.setswitchinterval``, process-wide;
  default :data:`SWITCH_INTERVAL_S`, ``$BATWING_SWITCH_INTERVAL_S`` overrides it): a thread that
  wakes while another holds the GIL asks for it, and the holder lets go only after the switch
  interval (5 ms by default in CPython), so that is how late a real-time thread can start;
- the process's other threads that exist by then (the executor's main thread, the DDS threads)
  go to SCHED_FIFO one priority below: the executor holds the GIL the paced thread needs, and
  the DDS threads hold the locks its publish takes; at normal priority the machine's load
  preempts them while they hold them, for a scheduler slice or more, and the real-time thread
  waits (priority inversion: neither the GIL nor those locks inherit priority). They wait on
  sockets and conditions, so they use no more CPU for it. ``$BATWING_RT_OTHER_THREADS``:
  ``all`` (the default), ``main`` (the main thread only) or ``none``, for measuring the shares
  (bench/graph_timing.py).

Threads made real-time carry ``SCHED_RESET_ON_FORK``: a process they start runs at normal
priority. ``priority`` 0 changes nothing but the thread's name. The thread is named (``prctl
PR_SET_NAME``, at most 15 bytes) so that ``top -H``, ``ps -L`` and the benchmarks can tell it
from the executor and the DDS threads. A refused privilege (no ``CAP_SYS_NICE`` or
``RLIMIT_RTPRIO`` for SCHED_FIFO, no ``CAP_IPC_LOCK`` or too small ``RLIMIT_MEMLOCK`` for the
lock) never raises: the report says what was refused in one line, the caller logs it as a
warning, and the thread runs on with normal scheduling. Granting the privileges, e.g. in
``/etc/security/limits.d/batwing.conf``: ``@batwing - rtprio 98`` and ``@batwing - memlock
unlimited``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass
import functools
import os
import sys
import threading
from typing import Callable

#: The GIL switch interval of a real-time process [s] (CPython's default: 5 ms).
SWITCH_INTERVAL_S = 2e-4
SWITCH_INTERVAL_ENV = 'BATWING_SWITCH_INTERVAL_S'
OTHER_THREADS_ENV = 'BATWING_RT_OTHER_THREADS'
OTHER_THREADS = ('all', 'main', 'none')
MAX_PRIORITY = 99

#: SCHED_FIFO, and a process started from such a thread starts at normal priority again (a
#: node's child process, e.g. the hardware-free rig, never inherits real-time by accident)
_FIFO = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_PR_SET_NAME = 15
_lock = threading.Lock()
_memory_locked: bool | None = None     # per process: None = not tried yet


@dataclass(frozen=True)
class RealtimeReport:
    """What :func:`enter_realtime` did for a thread, and what was refused."""

    what: str                      # the thread, for the message ('sim_node publisher thread')
    priority: int                  # asked (0: real-time mode off)
    scheduled: bool                # the thread runs at SCHED_FIFO priority
    memory_locked: bool
    switch_interval_s: float       # the process's GIL switch interval now
    refusals: tuple[str, ...] = ()
    others_priority: int = 0       # SCHED_FIFO priority given to the process's other threads
    others: int = 0                # how many of them

    @property
    def refused(self) -> bool:
        """Something asked for was not granted (log :attr:`message` as a warning)."""
        return bool(self.refusals)

    @property
    def message(self) -> str:
        """One log line ('' when real-time mode is off)."""
        if self.priority <= 0:
            return ''
        if self.refused:
            return (f'real-time mode of the {self.what}: {"; ".join(self.refusals)}; running on'
                    f'{"" if self.scheduled else " with normal scheduling"}')
        main = (f', {self.others} other threads (executor, DDS) at SCHED_FIFO '
                f'{self.others_priority}' if self.others else '')
        return (f'{self.what} at SCHED_FIFO priority {self.priority}{main}, memory '
                f'{"locked" if self.memory_locked else "not locked"}, GIL switch interval '
                f'{1e3 * self.switch_interval_s:g} ms')


def switch_interval_s(environ: dict[str, str] | None = None) -> float:
    """The GIL switch interval to use: ``$BATWING_SWITCH_INTERVAL_S`` or the default."""
    value = (os.environ if environ is None else environ).get(SWITCH_INTERVAL_ENV, '').strip()
    if not value:
        return SWITCH_INTERVAL_S
    try:
        s = float(value)
    except ValueError:
        s = -1.0
    if not 1e-6 <= s <= 1.0:
        raise ValueError(f'{SWITCH_INTERVAL_ENV}={value!r}: expected seconds in [1e-6, 1]')
    return s


@functools.lru_cache(maxsize=1)
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library('c') or None, use_errno=True)


def _mlockall() -> None:
    """mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT); OSError when refused."""
    libc = _libc()
    flags = _MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT
    if libc.mlockall(flags) != 0:
        err = ctypes.get_errno()
        if err == 22:             # EINVAL: a kernel before 4.4 has no MCL_ONFAULT
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                return
            err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def name_thread(name: str) -> None:
    """Name the calling thread for the OS (``/proc/<pid>/task/<tid>/comm``); best effort."""
    try:
        _libc().prctl(_PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def enter_realtime(priority: int, what: str, thread_name: str = '', *,
                   setscheduler: Callable[[int, int, os.sched_param], None] | None = None,
                   lock_memory: Callable[[], None] | None = None,
                   switch_interval: float | None = None,
                   others: str | None = None,
                   list_threads: Callable[[], dict[int, tuple[int, int]]] | None = None
                   ) -> RealtimeReport:
    """Make the calling thread real-time (see the module docstring); never raises for a
    refused privilege. ``setscheduler`` and ``lock_memory`` are injectable for tests (default:
    ``os.sched_setscheduler`` and mlockall, and ``list_threads``: tid -> (policy, real-time
    priority) of the process's threads); ``others`` None: as ``$BATWING_RT_OTHER_THREADS``
    says (default ``all``)."""
    global _memory_locked
    if not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f'realtime priority {priority!r}: expected 0 (off) .. {MAX_PRIORITY}')
    if thread_name:
        name_thread(thread_name)
    if priority == 0:
        return RealtimeReport(what, 0, False, _memory_locked is True, sys.getswitchinterval())
    refusals = []
    scheduled = False
    try:
        (setscheduler or os.sched_setscheduler)(0, _FIFO, os.sched_param(priority))
        scheduled = True
    except (OSError, AttributeError) as exc:
        refusals.append(f'SCHED_FIFO {priority} refused ({_why(exc)}; needs CAP_SYS_NICE or '
                        f'an rtprio limit)')
    if others is None:
        others = os.environ.get(OTHER_THREADS_ENV, '').strip().lower() or 'all'
        if others not in OTHER_THREADS:
            refusals.append(f'{OTHER_THREADS_ENV}={others!r} is not one of '
                            f'{", ".join(OTHER_THREADS)}; using all')
            others = 'all'
    others_prio = max(1, priority - 1)
    moved = 0
    if scheduled and others != 'none':
        me = threading.get_native_id()
        # normal threads, and real-time ones below (a process started under chrt -f 5)
        tids = [os.getpid()] if others == 'main' else [
            t for t, (pol, prio) in (list_threads or _thread_policies)().items()
            if pol == os.SCHED_OTHER or (pol == os.SCHED_FIFO and prio < others_prio)]
        for tid in tids:
            if tid == me:
                continue
            try:      # Linux: a thread id; the main thread's is the pid
                (setscheduler or os.sched_setscheduler)(tid, _FIFO, os.sched_param(others_prio))
                moved += 1
            except ProcessLookupError:
                pass      # ended meanwhile
            except (OSError, AttributeError) as exc:
                refusals.append(f'thread {tid} not at SCHED_FIFO ({_why(exc)})')
                break
    with _lock:
        if _memory_locked is None or lock_memory is not None:
            try:
                (lock_memory or _mlockall)()
                _memory_locked = True
            except (OSError, AttributeError) as exc:
                _memory_locked = False
                refusals.append(f'memory not locked ({_why(exc)}; needs CAP_IPC_LOCK or a '
                                f'memlock limit)')
        locked = _memory_locked
        interval = switch_interval
        if interval is None:
            try:
                interval = switch_interval_s()
            except ValueError as exc:
                refusals.append(f'{exc}; using {SWITCH_INTERVAL_S} s')
                interval = SWITCH_INTERVAL_S
        sys.setswitchinterval(interval)
    return RealtimeReport(what, priority, scheduled, bool(locked), sys.getswitchinterval(),
                          tuple(refusals), others_prio if moved else 0, moved)


def _thread_policies() -> dict[int, tuple[int, int]]:
    """tid -> (scheduling policy, real-time priority) of each thread of this process."""
    out = {}
    for tid in os.listdir('/proc/self/task'):
        try:
            with open(f'/proc/self/task/{tid}/stat') as fh:
                f = fh.read().rsplit(')', 1)[1].split()
            out[int(tid)] = (int(f[38]), int(f[37]))
        except (OSError, ValueError, IndexError):
            pass
    return out


def _why(exc: BaseException) -> str:
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
