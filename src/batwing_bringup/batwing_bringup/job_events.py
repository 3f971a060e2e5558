"""What happened to the rig during a run, from what batwing-run already hears (ROS-free).

:class:`RigEvents` takes each RigStatus (``link_state``, ``stop_latched``, ``last_error``,
``frames_received``, ``device_resets``, ``reconnects``) and the driver's /diagnostics values
(``wing_resets``, ``wing_domain_exits``: the hardware-free rig's plant) with the job's
monotonic time, and keeps every

- **stop latch** (``stop_latched`` false -> true; its cause from ``last_error``),
- **link loss** longer than the firmware watchdog (UP -> anything else and back, or until the
  end; shorter ones are counted, not listed),
- **rig restart** (``device_resets`` up: a board reset, the firmware rebooted),
- **stretch without rig data** (``frames_received`` standing still, or no RigStatus at all,
  for longer than ``gap_s``), with its length,

so that the progress line, the summary and summary.json say them, and a run with one of them
is "with problems", never "complete" (issue #24: 69 s of 110 without rig data and a watchdog
latch used to end "batwing-run complete"). Tests: src/batwing_bringup/test/test_job_events.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from batwing_common import limits
from batwing_common.link_state import LinkState

LINK_UP = LinkState.UP
#: a stretch without rig data longer than this is one event [s] (the driver's silence timeout)
GAP_S = 0.5
#: a link loss longer than this is one event [s] (the firmware watchdog: the motors stopped)
WATCHDOG_S = limits.WATCHDOG_S


@dataclass
class RigEvent:
    kind: str          # 'latch' | 'link_lost' | 'rig_restart' | 'no_rig_data'
    t: float           # job monotonic time it began [s]
    text: str
    length_s: float | None = None
    open: bool = False     # still going at the end of the run

    def line(self, t0: float) -> str:
        at = f't = {self.t - t0:.1f} s'
        if self.kind == 'no_rig_data':
            return (f'no rig data for {self.length_s:.1f} s from {at}'
                    + (' to the end of the run' if self.open else '') + f' ({self.text})')
        if self.kind == 'link_lost':
            return (f'rig link lost for {self.length_s:.1f} s from {at}'
                    + (' to the end of the run' if self.open else '') + f' ({self.text})')
        if self.kind == 'latch':
            return f'motor stop latched at {at}: {self.text}'
        return f'rig restarted (board reset) at {at}: {self.text}'

    def as_dict(self, t0: float) -> dict[str, Any]:
        return {'kind': self.kind, 't_s': round(self.t - t0, 2),
                'length_s': None if self.length_s is None else round(self.length_s, 2),
                'until_end': self.open, 'text': self.text, 'line': self.line(t0)}


class RigEvents:
    """See the module docstring. Times are the job's monotonic seconds."""

    def __init__(self, gap_s: float = GAP_S, watchdog_s: float = WATCHDOG_S) -> None:
        self.gap_s = gap_s
        self.watchdog_s = watchdog_s
        self.events: list[RigEvent] = []
        self.short_link_losses = 0
        self.wing = {'wing_resets': 0, 'wing_domain_exits': 0}
        self._last: Any = None
        self._last_at: float | None = None      # the last RigStatus
        self._data_at: float | None = None      # the last RigStatus whose frames went up
        self._up_until: float | None = None     # link left UP then (None: UP or never up)
        self._ever_up = False
        self._finished = False
        self._t0: float | None = None           # the run's start (graph ready)

    def started(self, t: float) -> None:
        """The run starts at ``t`` (the graph ready): a stretch without rig data counts from
        here on only. Before it the driver is configured and activated, and batwing-run holds
        the activation until the recorder records (job_lifecycle.wait_recorded): the driver,
        inactive, sends nothing then, and that is no stretch of the run."""
        self._t0 = t

    # ------------------------------------------------------------------ input
    def status(self, t: float, msg: Any) -> None:
        """One RigStatus heard at ``t``."""
        last = self._last
        up = msg.link_state == LINK_UP
        if up:
            self._ever_up = True
        if last is not None:
            if msg.stop_latched and not last.stop_latched:
                self.events.append(RigEvent('latch', t, msg.last_error or 'no cause given'))
            if msg.device_resets > last.device_resets:
                self.events.append(RigEvent(
                    'rig_restart', t, f'device_resets {last.device_resets} -> '
                    f'{msg.device_resets}' + (f'; {msg.last_error}' if msg.last_error else '')))
            if last.link_state == LINK_UP and not up:
                self._up_until = self._last_at
                self._loss_cause = msg.last_error or f'link state {msg.link_state}'
            elif up and self._up_until is not None:
                self._close_loss(t, open_=False)
        if self._ever_up:
            moved = last is None or msg.frames_received > last.frames_received
            if moved:
                if self._data_at is not None:
                    self._close_gap(t, self._data_at, open_=False)
                self._data_at = t
        self._last, self._last_at = msg, t

    def diagnostics(self, values: dict[str, str]) -> None:
        """The driver's /diagnostics values (its rig link status)."""
        for key in self.wing:
            try:
                self.wing[key] = max(self.wing[key], int(values[key]))
            except (KeyError, ValueError):
                pass

    def finish(self, t: float) -> None:
        """The run ends at ``t``: a stretch or a loss still going is closed there."""
        if self._finished:
            return
        self._finished = True
        if self._up_until is not None:
            self._close_loss(t, open_=True)
        if self._data_at is not None:
            self._close_gap(t, self._data_at, open_=True)

    # ------------------------------------------------------------------ state
    def _close_loss(self, t: float, open_: bool) -> None:
        start, self._up_until = self._up_until, None
        assert start is not None
        length = t - start
        if length > self.watchdog_s:
            self.events.append(RigEvent('link_lost', start, self._loss_cause, length, open_))
        else:
            self.short_link_losses += 1

    def _close_gap(self, t: float, since: float, open_: bool) -> None:
        # the graph's start-up (before started(): the driver configured and activated, its
        # executor busy in the transitions) is no stretch of the run: only the part after the
        # start counts (this clamped at 0.0 before, which job times never come near: a
        # start-up gap was a PROBLEM once the activation waited for the recorder)
        if self._t0 is None:
            return
        since = max(since, self._t0)
        length = t - since
        if length > self.gap_s:
            cause = ('no rig status either' if self._last_at is not None
                     and t - self._last_at > self.gap_s else
                     f'frames_received stood at {self._last.frames_received}')
            self.events.append(RigEvent('no_rig_data', since, cause, length, open_))

    def gap_now(self, t: float) -> float:
        """How long there has been no rig data at ``t`` (0 when it flows)."""
        if self._data_at is None or self._finished:
            return 0.0
        return max(0.0, t - self._data_at)

    # ------------------------------------------------------------------ output
    def counts(self) -> dict[str, int]:
        out = {k: 0 for k in ('latch', 'link_lost', 'rig_restart', 'no_rig_data')}
        for e in self.events:
            out[e.kind] += 1
        return out

    def progress_text(self, t: float) -> str:
        """The progress line's part: '' while nothing happened."""
        parts = []
        c = self.counts()
        names = {'latch': 'latched', 'link_lost': 'link lost', 'rig_restart': 'rig restarts',
                 'no_rig_data': 'no-data stretches'}
        for k, n in c.items():
            if n:
                parts.append(f'{names[k]} {n}')
        gap = self.gap_now(t)
        if gap > self.gap_s:
            parts.append(f'NO RIG DATA for {gap:.1f} s')
        if self._last is not None and self._last.stop_latched:
            parts.append('STOP LATCHED')
        return ('  [' + ', '.join(parts) + ']') if parts else ''

    def problems(self, t0: float) -> list[str]:
        """One PROBLEM line per event: a run with any is not complete."""
        return [e.line(t0) for e in sorted(self.events, key=lambda e: e.t)]

    def notes(self) -> list[str]:
        out = []
        if self.short_link_losses:
            out.append(f'{self.short_link_losses} link loss(es) shorter than the watchdog '
                       f'({self.watchdog_s:g} s)')
        if self.wing['wing_resets'] or self.wing['wing_domain_exits']:
            out.append(f"the hardware-free rig's wing was reset {self.wing['wing_resets']} "
                       f"time(s) and left the model's fold range "
                       f"{self.wing['wing_domain_exits']} time(s): its currents are not the "
                       f"model's there (batwing-fit refuses such a bag)")
        return out

    def as_dict(self, t0: float) -> dict[str, Any]:
        """summary.json's ``rig_events``."""
        no_data = [e for e in self.events if e.kind == 'no_rig_data']
        return {'events': [e.as_dict(t0) for e in sorted(self.events, key=lambda e: e.t)],
                'counts': self.counts(), 'short_link_losses': self.short_link_losses,
                'no_rig_data_s': round(sum(e.length_s or 0.0 for e in no_data), 2),
                **self.wing}
