"""The kernel threads that move serial bytes, at SCHED_FIFO in real-time mode (ROS-free).

Bytes written to a tty do not reach its reader directly: the driver side (``pty_write`` of a
pseudo-terminal, the USB read callback of ``cdc_acm`` for an Uno on ``/dev/ttyACM0``) puts
them in the port's flip buffer and queues ``flush_to_ldisc`` on the kernel's unbound workqueue;
a worker thread of that queue (``kworker/uN:M``) runs it, and only then is the reader woken.
Those workers run at normal priority (SCHED_OTHER, nice 0). In real-time mode the graph's
paced threads are at SCHED_FIFO, so every byte of the rig waits until no real-time thread
wants the CPU: bench/graph_timing.py measured a SCHED_FIFO C reader of a pty at p99 1.4-2 ms
in the graph against 0.1 ms for the SCHED_FIFO sleep loop beside it, and driver_node's
frame-to-topic latency went from p99 1.7-1.9 ms to 0.5 ms at 1 kHz with the workers at
SCHED_FIFO (the ``kworkers_normal`` suspect there).

:class:`KworkerBoost` puts the unbound workers (children of ``kthreadd`` named ``kworker/u*``)
at a SCHED_FIFO priority and puts back the ones it raised. The kernel starts and retires
workers as the load asks, so :meth:`KworkerBoost.apply` is meant to be called again now and
then (driver_node: every few seconds); it raises only the new ones. This is machine-wide, as
the priorities of IRQ threads on a PREEMPT_RT kernel are: other queued kernel work on those
workers runs at that priority too (it is short; the kernel's RT throttling still bounds it).
Refused (no ``CAP_SYS_NICE``): one line says so and nothing else changes.
"""

from __future__ import annotations

from dataclasses import dataclass
import os

KTHREADD_PID = 2
UNBOUND_PREFIX = 'kworker/u'


@dataclass(frozen=True)
class BoostReport:
    """What one :meth:`KworkerBoost.apply` did."""

    priority: int
    raised: int              # workers put at SCHED_FIFO by this call
    total: int               # workers at that priority or above now (ours or not)
    refused: str = ''        # the error of the first refusal ('' when none)

    @property
    def message(self) -> str:
        if self.refused:
            return (f'kernel tty workers (kworker/u*) not raised to SCHED_FIFO {self.priority} '
                    f'({self.refused}): serial bytes reach the reader at normal priority')
        return (f'{self.total} kernel tty workers (kworker/u*, they move serial bytes to the '
                f'reader) at SCHED_FIFO {self.priority}')

    @property
    def status(self) -> str:
        """A short form for /diagnostics: '<total> at <priority>' (' (refused)')."""
        return f'{self.total} at {self.priority}' + (' (refused)' if self.refused else '')


def unbound_kworkers(proc: str = '/proc') -> list[int]:
    """Pids of the kernel's unbound workqueue workers (``kworker/u*``, children of kthreadd)."""
    try:
        with open(f'{proc}/{KTHREADD_PID}/task/{KTHREADD_PID}/children') as fh:
            pids = [int(p) for p in fh.read().split()]
    except OSError:     # no CONFIG_PROC_CHILDREN: every process
        pids = [int(d) for d in os.listdir(proc) if d.isdigit()]
    out = []
    for pid in pids:
        try:
            with open(f'{proc}/{pid}/comm') as fh:
                if fh.read().startswith(UNBOUND_PREFIX):
                    out.append(pid)
        except OSError:  # gone meanwhile
            pass
    return out


class KworkerBoost:
    """Unbound kworkers at SCHED_FIFO ``priority`` (1-99) while the owner runs."""

    def __init__(self, priority: int, proc: str = '/proc') -> None:
        if not 1 <= priority <= 99:
            raise ValueError(f'kworker priority {priority}: expected 1..99')
        self.priority = priority
        self.proc = proc
        self.raised: set[int] = set()
        self.last: BoostReport | None = None     # what the latest apply() did

    def apply(self) -> BoostReport:
        """Raise the workers not yet at ``priority`` or above; idempotent (kept in ``last``)."""
        raised, total, refused = 0, 0, ''
        workers = unbound_kworkers(self.proc)
        self.raised &= set(workers)      # retired ones: their pids may be reused
        for pid in workers:
            try:
                if (os.sched_getscheduler(pid) == os.SCHED_FIFO and
                        os.sched_getparam(pid).sched_priority >= self.priority):
                    total += 1
                    continue
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(self.priority))
            except ProcessLookupError:
                continue
            except OSError as exc:
                refused = refused or exc.strerror or str(exc)
                break
            self.raised.add(pid)
            raised += 1
            total += 1
        self.last = BoostReport(self.priority, raised, total, refused)
        return self.last

    def restore(self) -> int:
        """Put the workers this raised (and still at its priority) back at SCHED_OTHER; how
        many."""
        n = 0
        for pid in sorted(self.raised & set(unbound_kworkers(self.proc))):
            try:
                if (os.sched_getscheduler(pid) == os.SCHED_FIFO and
                        os.sched_getparam(pid).sched_priority == self.priority):
                    os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
                    n += 1
            except OSError:
                pass
        self.raised.clear()
        return n


__all__ = ['BoostReport', 'KworkerBoost', 'unbound_kworkers']
