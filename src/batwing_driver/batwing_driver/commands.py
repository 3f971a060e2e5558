"""Flap commands: validation against the driver's limits, and the frames that carry them.

ROS-free. :func:`check_command` says why a command is refused (``None`` if it is fine);
:func:`command_frames` turns an accepted command into protocol frames; :func:`nack_report`
reports a device NACK and the command it refused, :func:`describe_frame` names a command.
The semantics are those of ``batwing_msgs/FlapCommand`` and PROTOCOL.md: SetEnable(true) arms
the motors at 0 Hz (only sent when they are not armed, since it resets the set-point),
SetFrequency ramps the set-point linearly from where it is to the target over ramp_s; a stop
with ramp_s > 0 ramps to 0 Hz and then disarms (the caller sends SetEnable(false) at
``disarm_after_s``); ramp_s = 0 disarms at once.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

from batwing_driver import protocol as proto


@dataclass(frozen=True)
class CommandRequest:
    """A flap command as received (FlapCommand fields)."""

    enable: bool
    frequency_hz: float
    ramp_s: float


@dataclass(frozen=True)
class CommandLimits:
    """The driver's limits (below the firmware's own)."""

    max_frequency_hz: float
    max_ramp_rate_hz_per_s: float
    max_ramp_s: float = 65.0       # the wire carries ramp_s as uint16 milliseconds

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_frequency_hz) and self.max_frequency_hz > 0.0):
            raise ValueError(f'max_frequency_hz must be finite and > 0, got '
                             f'{self.max_frequency_hz!r}')
        if not (math.isfinite(self.max_ramp_rate_hz_per_s) and
                self.max_ramp_rate_hz_per_s > 0.0):
            raise ValueError(f'max_ramp_rate_hz_per_s must be finite and > 0, got '
                             f'{self.max_ramp_rate_hz_per_s!r}')


def check_command(req: CommandRequest, limits: CommandLimits, setpoint_hz: float
                  ) -> str | None:
    """Why ``req`` must be refused, or None. ``setpoint_hz``: where the ramp would start.

    Refused: a non-finite or negative frequency or ramp; an enabling command with frequency
    <= 0 or above max_frequency_hz; a ramp longer than the wire carries; a frequency change
    faster than max_ramp_rate_hz_per_s (|f - f0| / ramp_s, a step when ramp_s = 0). A stop
    (enable false) is never refused for its ramp rate: stopping at once is always allowed.
    """
    f, r = req.frequency_hz, req.ramp_s
    if not math.isfinite(f):
        return f'frequency_hz {f!r} is not finite'
    if not math.isfinite(r):
        return f'ramp_s {r!r} is not finite'
    if f < 0.0:
        return f'frequency_hz {f!r} is negative'
    if r < 0.0:
        return f'ramp_s {r!r} is negative'
    if r > limits.max_ramp_s:
        return f'ramp_s {r!r} above the longest ramp {limits.max_ramp_s} s'
    if not req.enable:
        return None
    if f <= 0.0:
        return f'frequency_hz {f!r} must be > 0 when enable is true (send enable false to stop)'
    if f > limits.max_frequency_hz:
        return f'frequency_hz {f!r} above max_frequency_hz {limits.max_frequency_hz}'
    delta = abs(f - max(setpoint_hz, 0.0))
    rate = math.inf if r == 0.0 else delta / r
    if delta > 1e-9 and rate > limits.max_ramp_rate_hz_per_s * (1.0 + 1e-9):  # rounding
        return (f'ramp from {setpoint_hz:.3f} Hz to {f!r} Hz over {r!r} s is '
                f'{rate:.3g} Hz/s, above max_ramp_rate_hz_per_s '
                f'{limits.max_ramp_rate_hz_per_s}')
    return None


@dataclass(frozen=True)
class CommandPlan:
    """Frames to send now (in order) and, for a ramped stop, when to disarm."""

    frames: tuple[proto.Frame, ...]
    disarm_after_s: float | None      # send SetEnable(false) this long after the frames
    target_hz: float                  # the commanded frequency once the ramp ends


def command_frames(req: CommandRequest, armed: bool, seq: Callable[[], int]) -> CommandPlan:
    """The frames for an accepted command. ``seq()`` gives fresh cmd_seq values."""
    if req.enable:
        frames: list[proto.Frame] = []
        if not armed:
            frames.append(proto.SetEnable(cmd_seq=seq(), enable=True))
        frames.append(proto.SetFrequency(cmd_seq=seq(),
                                         frequency_hz=req.frequency_hz, ramp_s=req.ramp_s))
        return CommandPlan(tuple(frames), None, req.frequency_hz)
    if req.ramp_s > 0.0 and armed:
        return CommandPlan((proto.SetFrequency(cmd_seq=seq(),
                                               frequency_hz=0.0, ramp_s=req.ramp_s),),
                           req.ramp_s, 0.0)
    return CommandPlan((proto.SetEnable(cmd_seq=seq(), enable=False),),
                       None, 0.0)


CMD_SEQ_MODULUS = proto.CMD_SEQ_MODULUS  # cmd_seq wraps at 2^16 (protocol.CMD_SEQ_MODULUS)


@dataclass(frozen=True)
class NackReport:
    """A device NACK, with the refused command (SerialLink's ``on_nack``)."""

    cmd_seq: int
    command: str          # the refused frame's repr, or "type N" if no longer pending
    error: str            # the ErrorCode name (or the number if unknown)

    @property
    def not_enabled(self) -> bool:
        return self.error == proto.ErrorCode.NOT_ENABLED.name


def nack_report(nack: proto.Nack, refused: proto.Frame | None) -> NackReport:
    """The report of a device Nack and the command it refused (None: no longer pending)."""
    name = getattr(nack.error, 'name', None)
    return NackReport(nack.cmd_seq, repr(refused) if refused is not None else
                      f'type {nack.cmd_type}', name if isinstance(name, str) else str(nack.error))


def seq_after(a: int, b: int) -> bool:
    """True if cmd_seq ``a`` was issued after ``b`` (modulo the 16-bit wrap)."""
    d = (a - b) % CMD_SEQ_MODULUS
    return 0 < d < CMD_SEQ_MODULUS // 2


def describe_frame(frame: proto.Frame) -> str:
    """A command in a few words for a log line: 'SetFrequency(3.0 Hz, ramp 1.0 s)'."""
    if isinstance(frame, proto.SetFrequency):
        return f'SetFrequency({frame.frequency_hz:g} Hz, ramp {frame.ramp_s:g} s)'
    if isinstance(frame, proto.SetDuty):
        return f'SetDuty({frame.duty:g})'
    if isinstance(frame, proto.SetEnable):
        return f'SetEnable({str(frame.enable).lower()})'
    if isinstance(frame, proto.SetSampleRate):
        return f'SetSampleRate({frame.sample_rate_hz} Hz)'
    return type(frame).__name__
