"""The driver's motor safety, ROS-free: flap commands and link events in, frames and lines out.

:class:`MotorSupervisor` keeps the driver's view of the motors (armed or not, the commanded
frequency, a ramped stop's pending disarm) and decides what goes to the device. It never reads
a clock or a port: every input carries ``now`` (``time.monotonic()`` seconds in the node, a
fake clock in the tests), the device's state comes from ``view()`` (a :class:`LinkView`), and
its outputs are calls of ``send(frame) -> bool`` and ``log(level, line)``.

- **Commands** (:meth:`command`) are coalesced: the latest one wins. One is forwarded at once
  when the previous forward is at least ``min_interval_s`` old; one arriving sooner waits (a
  newer one replaces it, counted in ``coalesced``) and :meth:`tick` forwards it when its slot
  comes. A flood of commands therefore reaches the device at no more than
  ``1 / min_interval_s`` per second, and the device always ends on the newest command.
- A forwarded command is checked (``commands.check_command``, the rules shared with the twin,
  ``batwing_common.flap_rules``: finite, limits, ramp rate from the device's ramped set-point;
  then link UP, not latched); refused ones are counted, logged in one line and never sent. The
  new state is in place before the frames are written (the device's NACK may be read before
  ``send`` returns) and rolled back if a write fails.
- **A stop always stops** (enable false): never refused, latched or not, whatever its other
  fields say. It ramps over its ``ramp_s`` where that is valid, else it is SetEnable(false) at
  once (``flap_rules.DEFAULT_STOP_RAMP_S``); its malformed fields are named in its one log
  line. With the link not UP it is still attempted and the view becomes "disarmed, 0 Hz" (a
  ramped stop's pending disarm dropped): the device watchdog stops the motors, and the link
  disarms them when it reconnects.
- **NACKs** (:meth:`nack`): each cmd_seq counted once; the motors are counted disarmed at 0 Hz
  unless a SetEnable(true) sent after the refused command re-arms them.
- **The stop latch**: :meth:`stop` (the /batwing/stop service), the duty guard (a device
  |duty| above ``max_duty`` in two successive status frames) and a firmware watchdog trip seen
  while this driver runs send SetEnable(false) (the watchdog has already stopped them) and
  latch; so does a stop nobody asked for while the motors were armed (:meth:`link_event`: the
  link leaving UP, TIMEOUT or DOWN, or a board reset; the link disarms the device when it is
  back): every enabling command is refused until :meth:`arm` (the /batwing/arm service). A
  fresh supervisor is not latched, a link lost or a board reset while disarmed does not latch
  (nothing ran, nothing restarts), and a trip that happened before its first status (another
  driver's session) does not latch it. Stops (enable false) are always accepted.
- :meth:`tick` (the node's status timer, 10 Hz, and its command timer) forwards a waiting
  command, sends a ramped stop's SetEnable(false) when the ramp has ended, follows the
  device's own report (a disabled device the driver believed armed: disarmed view), and runs
  the duty guard and the watchdog check.

Thread-safe: the node calls it from the executor and the link's reader thread.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, replace
import threading
from typing import Callable

from batwing_driver import protocol as proto
from batwing_driver.commands import (check_command, check_stop, CommandLimits, CommandRequest,
                                     command_frames, describe_frame, NackReport, seq_after)
from batwing_driver.link import EventKind, LinkEvent, LinkState

#: How long a cmd_seq is remembered (NACK de-duplication, naming the refused command): far
#: longer than the link's retries (0.3 s), far shorter than the 16-bit wrap (~1.8 h).
SEQ_MEMORY_S = 10.0
#: After arming, a disabled device status is not believed for this long (it may predate it).
ARM_GRACE_S = 0.5
#: A flood of commands is said in the log at most this often (all are counted).
COALESCE_LOG_PERIOD_S = 10.0
#: Status frames in a row with |duty| above max_duty before the duty guard stops the motors.
DUTY_FRAMES = 2


@dataclass(frozen=True)
class LinkView:
    """What the supervisor needs to know of the link at one instant."""

    state: LinkState
    status: proto.Status | None = None     # the device's latest Status frame
    watchdog_trips: int = 0                # trips counted by the link (LinkStats)


@dataclass(frozen=True)
class SupervisorState:
    """A snapshot for RigStatus and /diagnostics."""

    armed: bool
    commanded_hz: float
    rejected: int               # refused by the driver (latched ones included)
    device_rejected: int        # NACKed by the device, each cmd_seq once
    duty_stops: int
    latched: bool
    latch_reason: str
    latch_count: int            # times the latch was set
    refused_latched: int        # enabling commands refused while latched
    received: int               # commands handed to command()
    forwarded: int              # commands checked and acted on (sent or refused)
    coalesced: int              # commands replaced by a newer one before their slot
    last_error: str

    def diagnostic_values(self) -> dict[str, object]:
        """The supervisor's part of driver_node's /diagnostics (key: value)."""
        return {'rejected_commands': self.rejected, 'commands_nacked': self.device_rejected,
                'duty_limit_stops': self.duty_stops, 'commanded_frequency_hz': self.commanded_hz,
                'stop_latched': self.latched, 'stop_latch_reason': self.latch_reason,
                'stop_latches': self.latch_count, 'refused_while_latched': self.refused_latched,
                'flap_commands_received': self.received,
                'flap_commands_forwarded': self.forwarded,
                'flap_commands_coalesced': self.coalesced}


Send = Callable[[proto.Frame], bool]
Log = Callable[[str, str], None]          # (level: 'info' | 'warning', line)


class MotorSupervisor:
    """See the module docstring."""

    def __init__(self, limits: CommandLimits, max_duty: float, port: str, send: Send,
                 next_seq: Callable[[], int], view: Callable[[], LinkView], log: Log,
                 min_interval_s: float = 0.02) -> None:
        if not min_interval_s >= 0.0:
            raise ValueError(f'min_interval_s must be >= 0, got {min_interval_s!r}')
        self.limits = limits
        self.max_duty = max_duty
        self._ceiling = (limits, max_duty)     # the start-up limits: set_limits stays below
        self.port = port
        self.min_interval_s = min_interval_s
        self._send, self._next_seq, self._view, self._log = send, next_seq, view, log
        self._lock = threading.RLock()
        self._armed = False
        self._armed_at = -1e9
        self._commanded_hz = 0.0
        self._disarm_at: float | None = None
        self._enable_seq: int | None = None    # cmd_seq of the latest SetEnable(true) sent
        self._enable_at = -1e9
        self._sent: OrderedDict[int, tuple[proto.Frame, float]] = OrderedDict()
        self._nacked: dict[int, float] = {}    # cmd_seq -> when its first NACK came
        self._pending: CommandRequest | None = None
        self._last_forward_at = -1e9
        self._coalesce_logged_at = -1e9
        self._duty_over = 0
        self._duty_status_us: int | None = None
        self._trips_seen: int | None = None    # baseline: trips before our first status
        self._latched = False
        self._latch_reason = ''
        self._last_error = ''
        self._n = dict(rejected=0, device_rejected=0, duty_stops=0, latch_count=0,
                       refused_latched=0, received=0, forwarded=0, coalesced=0)

    # ---------------------------------------------------------------- inputs
    def command(self, req: CommandRequest, now: float) -> None:
        """A flap command arrived: forward it now if its slot is free, else hold it (latest
        wins)."""
        with self._lock:
            self._n['received'] += 1
            if self._pending is not None:
                self._n['coalesced'] += 1
                if now - self._coalesce_logged_at >= COALESCE_LOG_PERIOD_S:
                    self._coalesce_logged_at = now
                    self._log('info', f'flap commands arriving within {self.min_interval_s:g} s '
                              f'of each other: coalescing (the latest wins; '
                              f'{self._n["coalesced"]} superseded so far, /diagnostics '
                              f'flap_commands_coalesced)')
            self._pending = req
            self._forward_due(now)

    def flush(self, now: float) -> bool:
        """Forward a waiting command if its slot has come (the node's command timer); whether
        one still waits."""
        with self._lock:
            self._forward_due(now)
            return self._pending is not None

    @property
    def waiting(self) -> bool:
        """A command waits for its slot (the node runs its command timer only then)."""
        return self._pending is not None

    def tick(self, now: float) -> None:
        """Periodic work: a waiting command, a ramped stop's disarm, the device's report."""
        with self._lock:
            self._forward_due(now)
            if self._disarm_at is not None and now >= self._disarm_at:
                self._send(proto.SetEnable(cmd_seq=self._next_seq(), enable=False))
                self._disarm_at = None
                self._armed = False
            view = self._view()
            st = view.status
            if st is None or view.state != LinkState.UP:
                return
            if self._trips_seen is None:
                self._trips_seen = view.watchdog_trips     # earlier sessions' trips
            elif view.watchdog_trips > self._trips_seen:
                n = view.watchdog_trips - self._trips_seen
                self._trips_seen = view.watchdog_trips
                self._stop_locked(now, f'firmware watchdog tripped ({n} new trip'
                                  f'{"s" if n > 1 else ""}: no heartbeat for its timeout)',
                                  latch=True)
            if not st.enabled and now - self._armed_at >= ARM_GRACE_S and \
                    self._armed and self._disarm_at is None:
                self._set_disarmed()     # a watchdog trip or a NACK stopped them
            if self._duty_status_us == st.device_time_us:
                return                   # the same status frame as last tick
            self._duty_status_us = st.device_time_us
            if abs(st.duty) > self.max_duty + 1e-3:
                self._duty_over += 1
                if self._duty_over == DUTY_FRAMES:
                    self._n['duty_stops'] += 1
                    why = f'duty {st.duty} above max_duty {self.max_duty}'
                    self._stop_locked(now, why, latch=True)
            else:
                self._duty_over = 0

    def set_limits(self, max_frequency_hz: float | None = None,
                   max_ramp_rate_hz_per_s: float | None = None,
                   max_duty: float | None = None) -> None:
        """Change the limits at run time (None: keep): each may be lowered, and raised again
        up to its start-up value, never above it (that takes a restart). A max frequency
        below the frequency now commanded is refused (command a lower one first: a limit
        change never moves the motors). ValueError naming the value, nothing changed."""
        top, top_duty = self._ceiling
        with self._lock:
            f = self.limits.max_frequency_hz if max_frequency_hz is None else max_frequency_hz
            r = (self.limits.max_ramp_rate_hz_per_s if max_ramp_rate_hz_per_s is None
                 else max_ramp_rate_hz_per_s)
            d = self.max_duty if max_duty is None else max_duty
            for name, value, ceiling in (
                    ('max_frequency_hz', f, top.max_frequency_hz),
                    ('max_ramp_rate_hz_per_s', r, top.max_ramp_rate_hz_per_s),
                    ('max_duty', d, top_duty)):
                if not value <= ceiling:
                    raise ValueError(f'{name} {value!r} is above its start-up value {ceiling!r}'
                                     f': lowering is allowed at run time, raising above the '
                                     f'start-up limit only by restarting the driver')
            if not 0.0 < d:
                raise ValueError(f'max_duty {d!r} must be > 0')
            if self._commanded_hz > f:
                raise ValueError(f'max_frequency_hz {f!r} is below the commanded '
                                 f'{self._commanded_hz!r} Hz: command a lower frequency first')
            limits = replace(self.limits, max_frequency_hz=f, max_ramp_rate_hz_per_s=r)
            self.limits, self.max_duty = limits, d

    def stop(self, now: float, why: str) -> bool:
        """Stop at once (SetEnable(false)) and latch; False if nothing could be sent."""
        with self._lock:
            return self._stop_locked(now, why, latch=True)

    def latch(self, why: str) -> None:
        """Set the stop latch without sending anything (driver_node's deactivate, after its
        ramped stop): enabling commands are refused until :meth:`arm`."""
        with self._lock:
            self._latch_locked(why)

    def arm(self, now: float) -> str:
        """Clear the stop latch (the motors stay off until an enabling command)."""
        with self._lock:
            if not self._latched:
                return 'not latched: enabling commands are accepted'
            reason = self._latch_reason
            self._latched = False
            self._latch_reason = ''
        line = (f'stop latch cleared (it was set by: {reason}); the motors stay off until a '
                f'flap command with enable=true')
        self._log('info', line)
        return line

    def nack(self, rep: NackReport, now: float) -> None:
        """A command the device refused: counted once, one line, motors counted disarmed.

        Every NACK leaves the motors off (NOT_ENABLED: they were off; any other code: the
        firmware stopped them, PROTOCOL.md), so the view becomes "disarmed, 0 Hz" at once and
        the refused command is never resent; only a SetEnable(true) sent after the refused
        command (it may re-arm the device) keeps the present view.
        """
        with self._lock:
            for seq in [q for q, t in self._nacked.items() if now - t > SEQ_MEMORY_S]:
                del self._nacked[seq]
            if rep.cmd_seq in self._nacked:
                return      # a resent copy of a command already refused: counted once
            self._nacked[rep.cmd_seq] = now
            self._n['device_rejected'] += 1
            count = self._n['rejected'] + self._n['device_rejected']
            sent = self._sent.get(rep.cmd_seq)
            what = (describe_frame(sent[0]) if sent is not None and
                    now - sent[1] <= SEQ_MEMORY_S else rep.command)
            line = f'device refused {what} (command #{rep.cmd_seq}): {rep.error}'
            # (An enable older than SEQ_MEMORY_S cannot be newer than a command whose reply
            # comes now, and the 16-bit comparison is only good for ~30 min.)
            rearmed = (self._enable_seq is not None and now - self._enable_at <= SEQ_MEMORY_S
                       and seq_after(self._enable_seq, rep.cmd_seq))
            if rearmed:
                line += f' (SetEnable(true) #{self._enable_seq}, sent after it, re-arms them)'
            else:
                self._set_disarmed()
                line += (', the motors were not armed (watchdog trip, board reset or a lost '
                         'SetEnable)' if rep.not_enabled else
                         ', the firmware stopped the motors')
                line += ('; driver now counts them disarmed at 0 Hz: send a flap command '
                         'with enable=true to arm them')
            self._last_error = line
        self._log('warning', f'{line} ({count} commands rejected so far)')

    def link_event(self, event: LinkEvent) -> None:
        """A link event: faults become last_error; a new connection, a board reset or a
        link that is no longer up leave the motors off (the link disarms them). The link
        leaving UP, or a board reset, while the motors were armed latches the stop: they
        stopped without anyone asking, and no resend may restart them (DRIVER.md)."""
        with self._lock:
            if event.kind in (EventKind.ERROR, EventKind.FAULT, EventKind.RESET):
                self._last_error = event.message
            lost = (event.kind == EventKind.STATE and event.previous == LinkState.UP and
                    event.state in (LinkState.TIMEOUT, LinkState.DOWN))
            why = line = None
            if self._armed and lost:
                why = (f'link lost (UP -> {event.state.name}) on {self.port} while the motors '
                       f'were armed at {self._commanded_hz:g} Hz')
                line = (f'motors stopped: {why} (the device watchdog stops them; the link '
                        f'disarms them when it is back)')
            elif self._armed and event.kind == EventKind.RESET:
                why = (f'board reset while the motors were armed at {self._commanded_hz:g} Hz '
                       f'({event.message})')
                line = f'motors stopped: {why} (the reset stopped them; the link disarmed them)'
            if event.kind in (EventKind.CONNECTED, EventKind.RESET) or (
                    event.kind == EventKind.STATE and event.state != LinkState.UP):
                self._set_disarmed()
            if why is not None and line is not None:
                line += self._latch_locked(why)
                self._last_error = line
        if line is not None:
            self._log('warning', line)

    # ---------------------------------------------------------------- outputs
    def snapshot(self) -> SupervisorState:
        with self._lock:
            n = self._n
            return SupervisorState(
                armed=self._armed, commanded_hz=self._commanded_hz, rejected=n['rejected'],
                device_rejected=n['device_rejected'], duty_stops=n['duty_stops'],
                latched=self._latched, latch_reason=self._latch_reason,
                latch_count=n['latch_count'], refused_latched=n['refused_latched'],
                received=n['received'], forwarded=n['forwarded'], coalesced=n['coalesced'],
                last_error=self._last_error)

    # ---------------------------------------------------------------- internals
    def _set_disarmed(self) -> None:
        self._armed = False
        self._commanded_hz = 0.0
        self._disarm_at = None

    def _stop_locked(self, now: float, why: str, latch: bool) -> bool:
        sent = self._send(proto.SetEnable(cmd_seq=self._next_seq(), enable=False))
        self._set_disarmed()
        line = f'motors stopped: {why}' + ('' if sent else
                                           ' (link down: the device watchdog stops them)')
        if latch:
            line += self._latch_locked(why)
        else:
            self._drop_pending()
        self._last_error = line
        self._log('warning', line)
        return sent

    def _drop_pending(self) -> None:
        if self._pending is not None:
            self._pending = None     # a command waiting for its slot never follows a stop
            self._n['coalesced'] += 1

    def _latch_locked(self, why: str) -> str:
        """Set the stop latch (a waiting command dropped); the words for the log line."""
        self._drop_pending()
        if not self._latched:
            self._n['latch_count'] += 1
        self._latched = True
        self._latch_reason = why
        return '; stop latched: enabling commands are refused until /batwing/arm'

    def _forward_due(self, now: float) -> None:
        req = self._pending
        if req is None or now - self._last_forward_at < self.min_interval_s:
            return
        self._pending = None
        self._last_forward_at = now
        self._n['forwarded'] += 1
        self._forward(req, now)

    def _reject(self, reason: str) -> None:
        self._n['rejected'] += 1
        self._last_error = f'flap command rejected: {reason}'
        self._log('warning', f'flap command rejected ({self._n["rejected"]} so far): {reason}')

    def _forward(self, req: CommandRequest, now: float) -> None:
        if not req.enable:
            self._forward_stop(req, now)
            return
        view = self._view()
        armed = self._armed
        # Where the new ramp starts: the device's ramped set-point (<= 100 ms old) if armed.
        setpoint = 0.0
        if armed:
            setpoint = (view.status.frequency_setpoint_hz if view.status is not None
                        else self._commanded_hz)
        reason = check_command(req, self.limits, setpoint)
        if reason is None and view.state != LinkState.UP:
            reason = f'link {view.state.name} on {self.port} (commands need LINK_UP)'
        if reason is None and self._latched:
            self._n['refused_latched'] += 1
            reason = (f'stop latched ({self._latch_reason}): call /batwing/arm '
                      f'(std_srvs/Trigger) to re-arm')
        if reason is not None:
            self._reject(reason)
            return
        plan = command_frames(req, armed, self._next_seq)
        before = (self._armed, self._armed_at, self._commanded_hz, self._disarm_at,
                  self._enable_seq, self._enable_at)
        # The new state is in place before the write: the device's NACK may be read (and
        # disarm the view, nack()) before send() returns.
        self._remember(plan.frames, now)
        self._armed = req.enable or plan.disarm_after_s is not None
        if req.enable and not armed:
            self._armed_at = now
        self._commanded_hz = plan.target_hz
        self._disarm_at = now + plan.disarm_after_s if plan.disarm_after_s is not None else None
        if not all(self._send(f) for f in plan.frames):
            (self._armed, self._armed_at, self._commanded_hz, self._disarm_at,
             self._enable_seq, self._enable_at) = before
            self._reject(f'write to {self.port} failed')
            return
        self._log('info', f'flap command: enable={req.enable} frequency {req.frequency_hz} Hz '
                  f'ramp {req.ramp_s} s -> {", ".join(type(f).__name__ for f in plan.frames)}')

    def _forward_stop(self, req: CommandRequest, now: float) -> None:
        """A stop always stops (module docstring): never refused, latched or not; its ramp
        where valid, else off at once; attempted with the link not UP."""
        verdict = check_stop(req, self.limits)
        view = self._view()
        up = view.state == LinkState.UP
        armed = self._armed
        plan = command_frames(CommandRequest(False, 0.0, verdict.ramp_s), armed and up,
                              self._next_seq)
        self._remember(plan.frames, now)
        self._armed = plan.disarm_after_s is not None
        self._commanded_hz = 0.0
        self._disarm_at = now + plan.disarm_after_s if plan.disarm_after_s is not None else None
        sent = all(self._send(f) for f in plan.frames)
        if not sent and plan.disarm_after_s is not None:
            # the ramp did not go out: off at once instead
            sent = self._send(proto.SetEnable(cmd_seq=self._next_seq(), enable=False))
        if not sent:
            self._set_disarmed()
        line = (f'flap command: enable=False frequency {req.frequency_hz} Hz ramp {req.ramp_s} s '
                f'-> {", ".join(type(f).__name__ for f in plan.frames)}')
        problems = []
        if verdict.ignored:
            problems.append(f'a stop always stops; ignored: {verdict.ignored_text()}')
        if not sent:
            state = 'write failed' if up else 'not UP'
            problems.append(f'link {view.state.name} on {self.port} ({state}): not delivered, '
                            f'the device watchdog stops the motors and the link disarms them '
                            f'when it reconnects; driver counts them disarmed at 0 Hz')
        if not problems:
            self._log('info', line)
            return
        line += ' (' + '; '.join(problems) + ')'
        self._last_error = line
        self._log('warning', line)

    def _remember(self, frames: tuple[proto.Frame, ...], now: float) -> None:
        """Note the motor commands about to be sent (for the NACK line and its re-arm check)."""
        for f in frames:
            seq = getattr(f, 'cmd_seq', None)
            if seq is None:
                continue
            self._sent.pop(seq, None)
            self._sent[seq] = (f, now)
            if isinstance(f, proto.SetEnable) and f.enable:
                self._enable_seq, self._enable_at = seq, now
        while len(self._sent) > 64:
            self._sent.popitem(last=False)


class PublicationGaps:
    """Commands lost before the driver took them, from the publishers' sequence numbers.

    DDS numbers each publisher's messages (rclpy's message info
    ``publication_sequence_number``; Fast DDS fills it). A gap between two messages taken in a
    row from the only matched publisher is messages that publisher sent and the driver never
    took: overwritten in a KEEP_LAST history, the writer's or the reader's. rclpy does not say
    which publisher sent a message, so with several publishers (or a middleware without the
    number) nothing is counted, and the count restarts when the publisher count changes.
    """

    def __init__(self) -> None:
        self.lost = 0
        self._last: int | None = None
        self._publishers = 0

    def observe(self, seq: int | None, publishers: int) -> int:
        """Note one taken message; return how many were newly found lost."""
        if seq is None or publishers != 1 or publishers != self._publishers:
            self._publishers = publishers
            self._last = seq if publishers == 1 else None
            return 0
        last, self._last = self._last, seq
        if last is None or seq <= last:
            return 0          # the first, or a publisher that restarted its numbering
        lost = seq - last - 1
        self.lost += lost
        return lost
