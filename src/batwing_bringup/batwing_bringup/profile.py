"""Flap-command profiles without ROS: a list of steps, each a frequency reached by a ramp.

A profile is the sequence ``(t_s, frequency_hz, ramp_s)``: at ``t_s`` after the profile starts
the command "flap at frequency_hz, ramping linearly over ramp_s" is sent (FlapCommand
semantics); ``stop_after_s`` > 0 sends ``enable = false`` then. :meth:`FlapProfile.due` says
which commands are due between two instants, so the node only wires a timer to it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Sequence

from batwing_common import limits


class ProfileError(ValueError):
    """A profile that cannot be flown (names the offending step and value)."""


@dataclass(frozen=True)
class Step:
    """One command: at ``t_s`` go to ``frequency_hz`` (0 = stop) over ``ramp_s``."""

    t_s: float
    frequency_hz: float
    ramp_s: float

    @property
    def enable(self) -> bool:
        return self.frequency_hz > 0.0


@dataclass(frozen=True)
class FlapProfile:
    """Ordered steps, plus the stop at ``stop_after_s`` (0 = keep the last frequency)."""

    steps: tuple[Step, ...]
    stop_after_s: float = 0.0
    stop_ramp_s: float = 1.0

    @classmethod
    def from_lists(cls, t_s: Sequence[float], frequency_hz: Sequence[float],
                   ramp_s: Sequence[float], stop_after_s: float = 0.0,
                   stop_ramp_s: float = 1.0,
                   max_frequency_hz: float = limits.MAX_FREQUENCY_HZ) -> FlapProfile:
        """Build and check a profile from parallel lists (as ROS parameters carry them)."""
        if not (len(t_s) == len(frequency_hz) == len(ramp_s)) or not t_s:
            raise ProfileError(f'profile lists must be non-empty and of equal length, got '
                               f'{len(t_s)} times, {len(frequency_hz)} frequencies, '
                               f'{len(ramp_s)} ramps')
        steps = []
        for i, (t, f, r) in enumerate(zip(t_s, frequency_hz, ramp_s)):
            for name, v in (('t_s', t), ('frequency_hz', f), ('ramp_s', r)):
                if not math.isfinite(v) or v < 0.0:
                    raise ProfileError(f'profile step {i}: {name} {v!r} must be finite and '
                                       f'>= 0')
            if f > max_frequency_hz:
                raise ProfileError(f'profile step {i}: frequency_hz {f!r} above the limit '
                                   f'{max_frequency_hz!r}')
            if steps and t <= steps[-1].t_s:
                raise ProfileError(f'profile step {i}: t_s {t!r} not after the previous step '
                                   f'({steps[-1].t_s!r})')
            steps.append(Step(float(t), float(f), float(r)))
        if stop_after_s and stop_after_s <= steps[-1].t_s:
            raise ProfileError(f'stop_after_s {stop_after_s!r} must come after the last step '
                               f'({steps[-1].t_s!r})')
        return cls(tuple(steps), float(stop_after_s), float(stop_ramp_s))

    def all_steps(self) -> tuple[Step, ...]:
        """The steps including the final stop."""
        if self.stop_after_s:
            return (*self.steps, Step(self.stop_after_s, 0.0, self.stop_ramp_s))
        return self.steps

    def due(self, t0_s: float, t1_s: float) -> list[Step]:
        """The steps with ``t0_s < t_s <= t1_s`` (the first step is due at t1_s >= its t_s)."""
        return [s for s in self.all_steps()
                if (t0_s < s.t_s or (t0_s < 0.0 and s.t_s == 0.0)) and s.t_s <= t1_s]

    def current(self, t_s: float) -> Step | None:
        """The last step sent at ``t_s`` (None before the first)."""
        sent = [s for s in self.all_steps() if s.t_s <= t_s]
        return sent[-1] if sent else None

    def target_frequency_hz(self, t_s: float) -> float:
        """The frequency the wing should be at (ramps included) at ``t_s``; 0 before start."""
        f = 0.0
        for s in self.all_steps():
            if s.t_s > t_s:
                break
            start_f = f
            if s.ramp_s > 0.0 and t_s < s.t_s + s.ramp_s:
                f = start_f + (s.frequency_hz - start_f) * (t_s - s.t_s) / s.ramp_s
            else:
                f = s.frequency_hz
        return f

    @property
    def length_s(self) -> float:
        """Time of the last step plus its ramp."""
        last = self.all_steps()[-1]
        return last.t_s + last.ramp_s


#: installed profiles: config/profiles/<name>.yaml (flap_profile's parameters); 'default' is
#: config/main_job.yaml's own flap_profile section
DEFAULT_PROFILE = 'default'


def profile_names(share: Path | None) -> list[str]:
    """The names ``batwing-run --profile`` accepts."""
    names = [DEFAULT_PROFILE]
    if share is not None and (share / 'config' / 'profiles').is_dir():
        names += sorted(p.stem for p in (share / 'config' / 'profiles').glob('*.yaml'))
    return names


def profile_file(name: str, share: Path | None) -> Path | None:
    """The params file of a named profile (None for the default); ProfileError if unknown."""
    if name == DEFAULT_PROFILE:
        return None
    if share is not None:
        path = share / 'config' / 'profiles' / f'{name}.yaml'
        if path.is_file():
            return path
    raise ProfileError(f'profile {name!r} unknown; known: {profile_names(share)}')


def profile_file_length_s(path: Path) -> float:
    """Length of a profile file's flap_profile section (its last step or stop plus ramp)."""
    import yaml
    doc = yaml.safe_load(path.read_text()) or {}
    from batwing_common.params_file import node_parameters
    p = node_parameters(doc, 'flap_profile')
    prof = FlapProfile.from_lists(p.get('t_s', []), p.get('frequency_hz', []),
                                  p.get('ramp_s', []), float(p.get('stop_after_s', 0.0)),
                                  float(p.get('stop_ramp_s', 1.0)))
    return prof.length_s


class LatchGate:
    """Whether the profile may send, from the driver's ``RigStatus.stop_latched``.

    While the driver's stop latch is set (``/batwing/stop``, its duty guard or a firmware
    watchdog trip) every enabling command would be refused, so the profile sends nothing: no
    step, no resend. :meth:`update` returns one line when the latch is set and one when it
    is cleared (``/batwing/arm``), None otherwise; after the clearing the profile's current
    command goes out at its next resend.
    """

    def __init__(self) -> None:
        self.latched = False

    def update(self, latched: bool) -> str | None:
        latched = bool(latched)
        if latched == self.latched:
            return None
        self.latched = latched
        if latched:
            return ('driver stop latched (RigStatus.stop_latched): not sending flap commands '
                    'until it is cleared with /batwing/arm')
        return 'driver stop latch cleared: resending the current flap command'
