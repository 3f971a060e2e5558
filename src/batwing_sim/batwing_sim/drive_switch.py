"""Which drive sim_node's twin is on, without ROS: the rig's measured crank, waiting for it, or
the command schedule (MODEL.md, "Measured drive"). Time (``time.monotonic`` seconds) is passed
in; sim_node holds one :class:`DriveSwitch` and does what its answers say (start a schedule
twin, log the reason once).

With ``drive: measured`` the twin starts **waiting**: nothing to twin until the rig's first
sample with a crank angle. It stops waiting (the schedule starts, with a reason) when

- rig samples have come for ``phase_timeout_s`` without a crank angle (NaN phase), or
- no rig publishes: ``rig_wait_s`` after the start for a driver to appear (its process,
  discovery), ``phase_timeout_s`` after the last one went away.

A sample with a crank angle puts it on the **measured** drive (at once, also from the
schedule); ``phase_timeout_s`` without one there falls back to the **command** schedule (a
reason, counted in ``fallbacks``), until angles come again. With ``drive: command`` the
schedule always publishes.

**Stalls.** The timeouts count only time the node ran: :meth:`DriveSwitch.check` is called at
least every ``stall_s`` (sim_node's publisher thread: every MEASURED_CHECK_S at most), so a
longer interval between two calls is a stall of the process (an overloaded or suspended
machine, a debugger), not silence of the rig; it is taken off every timeout (counted in
``stalls``, the longest in ``longest_stall_s``). Without that, a 2 s stall of a loaded machine
ran the timeout out while the rig's samples of those 2 s waited in the queue: the schedule
took over and the twin published nothing for them (CI, 25 December).
Tests: src/batwing_sim/test/test_sim_drive_switch.py.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

#: how often (at most) the graph is asked whether a rig publishes while waiting [s]
GRAPH_CHECK_S = 0.1


@dataclass(frozen=True)
class Decision:
    """:meth:`DriveSwitch.check`'s answer."""

    rig_drives: bool                 # the rig's crank drives the twin (or it waits for it)
    why: str | None = None           # the schedule takes over now, and why (one WARN)
    fallback: bool = False           # from the measured drive: start from the measured wing


@dataclass
class DriveSwitch:
    """The drive state (module docstring); ``now`` is monotonic seconds."""

    measured_drive: bool          # drive: measured (else command: the schedule always)
    phase_timeout_s: float
    rig_wait_s: float
    started: float
    topic: str = 'motor_currents'     # for the reasons' words
    stall_s: float = math.inf         # a longer interval between two checks: a stall

    def __post_init__(self) -> None:
        self.waiting = self.measured_drive
        self.measured_on = False
        self.fallbacks = 0
        self.last_phase = -math.inf
        self.rig_first: float | None = None
        self.no_rig_since = self.started
        self._checked = -math.inf
        self._last_check: float | None = None
        self.stalls = 0
        self.longest_stall_s = 0.0

    @property
    def now_label(self) -> str:
        """/diagnostics ``drive_now``."""
        return ('measured' if self.measured_on else
                'waiting for the rig' if self.waiting else 'command')

    def rig_sample(self, now: float) -> None:
        """A rig sample arrived (with or without a crank angle)."""
        if self.rig_first is None:
            self.rig_first = now

    def measured_sample(self, now: float) -> bool:
        """A twin sample from the rig's crank; True if the measured drive starts with it."""
        self.last_phase = now
        switched = not self.measured_on
        self.measured_on = True
        self.waiting = False
        return switched

    def recheck_in(self, now: float, period_s: float) -> float:
        """On the measured drive: how long until the timeout could run out [s] (at least one
        period: the schedule thread's sleep)."""
        return max(self.last_phase + self.phase_timeout_s - now, period_s)

    def check(self, now: float, rig_publishers: Callable[[], int]) -> Decision:
        """What drives the twin now, and whether the schedule takes over with this call.

        ``rig_publishers`` counts the rig topic's publishers (asked at most every
        GRAPH_CHECK_S while waiting, never otherwise)."""
        self._discount_stall(now)
        if self.waiting:
            why = self._wait_over(now, rig_publishers)
            if why is None:
                return Decision(True)
            self.waiting = False
            return Decision(False, why)
        if not self.measured_on:
            return Decision(False)
        if now - self.last_phase <= self.phase_timeout_s:
            return Decision(True)
        self.measured_on = False
        self.fallbacks += 1
        return Decision(False, f'no rig crank angle for {self.phase_timeout_s:g} s: the twin '
                               f"follows its flap schedule until the rig's crank returns",
                        fallback=True)

    def _discount_stall(self, now: float) -> None:
        """An interval since the last check longer than ``stall_s`` is taken off every
        timeout (module docstring, Stalls)."""
        last, self._last_check = self._last_check, now
        if last is None or not now - last > self.stall_s:
            return
        gap = now - last
        self.stalls += 1
        self.longest_stall_s = max(self.longest_stall_s, gap)
        self.last_phase += gap
        self.started += gap
        self.no_rig_since += gap      # before any rig it stays equal to started
        if self.rig_first is not None:
            self.rig_first += gap

    def _wait_over(self, now: float, rig_publishers: Callable[[], int]) -> str | None:
        timeout = self.phase_timeout_s
        if self.rig_first is not None:
            if now - self.rig_first <= timeout:
                return None
            return (f'the rig sends samples without a crank angle (flap_phase_rad NaN) for '
                    f'{timeout:g} s: the twin follows its flap schedule until one comes')
        if now - self._checked >= GRAPH_CHECK_S:        # a graph query, not every sample
            self._checked = now
            if rig_publishers() > 0:
                self.no_rig_since = now
        # before any rig: rig_wait_s for a driver to start; after one went away: timeout
        wait = self.rig_wait_s if self.no_rig_since == self.started else timeout
        if now - self.no_rig_since <= wait:
            return None
        return (f'no rig publishes {self.topic} ({wait:g} s): the twin follows its flap '
                f"schedule until the rig's crank angles come")
