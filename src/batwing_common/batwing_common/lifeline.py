"""A child process ends with its parent: ``PR_SET_PDEATHSIG`` (Linux), the start-up race closed.

A parent that dies by SIGKILL (or a terminal hang-up it does not handle) runs no clean-up, so its
children must be told by the kernel: ``prctl(PR_SET_PDEATHSIG, sig)`` makes the kernel send
``sig`` to the child when the thread that forked it exits. The parent may already have died
between ``fork()`` and the ``prctl`` call; then the child has been re-parented and the signal
never comes, so :func:`tie_to_parent` compares ``getppid()`` with the parent it expects after
arming, and sends itself ``sig`` at once when they differ.

Two ways in, both ROS-free:

* ``subprocess.Popen(cmd, preexec_fn=lifeline.preexec())`` in the parent: armed in the child
  between fork and exec, against the parent's pid taken before the fork (exact). The signal
  survives ``exec`` (not set-uid programs). Fork from the main thread: the kernel signals when
  the *forking thread* exits, so a child started from a worker thread would die with that thread.
* ``lifeline.tie_to_parent()`` in the child itself, at start-up (``parent_pid`` if the parent
  passed its pid, else the parent at the time of the call).

Elsewhere than on Linux both do nothing and return False.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
from typing import Callable

PR_SET_PDEATHSIG = 1
PR_GET_PDEATHSIG = 2


def _load_prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith('linux'):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        fn = libc.prctl
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    fn.restype = ctypes.c_int
    return fn


# Resolved once, at import, in the parent: a preexec_fn then runs no import and no dlopen
# between fork and exec (where another thread may hold a lock the child would wait on forever).
_PRCTL = _load_prctl()


def tie_to_parent(sig: int = signal.SIGTERM, parent_pid: int | None = None) -> bool:
    """Have the kernel send ``sig`` to this process when its parent dies; True if armed.

    ``parent_pid``: the parent this process must live under (default: the current parent).
    If it is already gone (this process was re-parented), ``sig`` is sent to this process now.
    """
    expected = os.getppid() if parent_pid is None else parent_pid
    if _PRCTL is None:
        return False
    if _PRCTL(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        return False
    if os.getppid() != expected:       # died before we armed: the kernel will not tell us
        os.kill(os.getpid(), sig)
    return True


def death_signal() -> int:
    """This process's parent-death signal (0: none), as PR_GET_PDEATHSIG reports it."""
    if _PRCTL is None:
        return 0
    value = ctypes.c_int(0)
    getter = ctypes.CDLL(None).prctl
    getter(PR_GET_PDEATHSIG, ctypes.byref(value), 0, 0, 0)
    return value.value


def preexec(sig: int = signal.SIGTERM, nice: int = 0) -> Callable[[], None]:
    """A ``preexec_fn`` that ties the child to the calling process (its pid taken now) and, if
    ``nice`` is not 0, adds it to the child's nice value (every thread it starts inherits it)."""
    parent = os.getpid()

    def arm() -> None:
        tie_to_parent(sig, parent)
        if nice:
            os.nice(nice)
    return arm


__all__ = ['death_signal', 'preexec', 'tie_to_parent']
