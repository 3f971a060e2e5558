"""The twin following the rig's crank phase (no ROS).

Rig and twin each start the flap schedule when a command reaches them, and the rig's crank then
trails its own schedule by a constant time: its speed loop is a first-order lag (PLANT.md), so
at steady state the crank runs the loop's time constant behind the set-point (78 ms at
tau = 0.08 s), plus the command's longer path to the firmware. Nothing removes that offset, so a
twin on its own schedule is compared with the rig at another crank angle. With a follower the
twin's schedule phase is steered onto the rig's reported crank phase
(``MotorCurrents.flap_phase_rad``), so rig and twin are compared at the same crank angle; where
the rig reports none (NaN, a board without an encoder) the schedule is the fallback.

The steering is a first-order loop on the wrapped phase error, time constant ``tau_s``: the
offset moves by ``(1 - exp(-dt / tau_s))`` of the error at each rig sample (dt since the last
one), so it is independent of the sample rate and, for tau_s well above one flap period, slow
against the wing's own dynamics (the prescribed shoulder path changes by a small phase step per
sample; the twin does not see a jump).

Steering is held while the rig does not turn at the twin's frequency (its crank frequency,
estimated from successive phases and smoothed over ``tau_s / 2``, off by more than
``frequency_tolerance``): during a ramp, or where the drive saturates (the virtual rig at 3.5 Hz
turns at 3.38 Hz). Dragging the twin's phase at another rate would leave its path's velocity
at the schedule's frequency; the schedule is then the better twin.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_pi(x: float) -> float:
    """``x`` wrapped into [-pi, pi)."""
    return (x + math.pi) % TWO_PI - math.pi


class PhaseFollower:
    """Offset [rad] to add to the twin's schedule phase so that it tracks the rig's phase."""

    def __init__(self, tau_s: float = 0.5, rig_phase_offset_rad: float = 0.0,
                 frequency_tolerance: float = 0.02) -> None:
        if not (math.isfinite(tau_s) and tau_s > 0.0):
            raise ValueError(f'tau_s {tau_s!r} must be finite and > 0')
        if not math.isfinite(rig_phase_offset_rad):
            raise ValueError(f'rig_phase_offset_rad {rig_phase_offset_rad!r} must be finite')
        self.tau_s = float(tau_s)
        self.rig_phase_offset_rad = float(rig_phase_offset_rad)
        self.frequency_tolerance = float(frequency_tolerance)
        self._last_t: float | None = None
        self._last_rig: float = math.nan
        self.rig_frequency_hz = math.nan
        self.updates = 0
        self.held = 0                      # samples not used: the rig off the twin's frequency
        self.last_error_rad = math.nan

    def step(self, t_s: float, rig_phase_rad: float, twin_phase_rad: float,
             twin_frequency_hz: float = math.nan) -> float:
        """The change of the offset for one rig sample at ``t_s`` (0.0 if it cannot be used).

        ``twin_phase_rad``: the twin's schedule phase at ``t_s``, offset included;
        ``twin_frequency_hz``: its frequency there (NaN: no frequency check).
        """
        if not (math.isfinite(t_s) and math.isfinite(rig_phase_rad)
                and math.isfinite(twin_phase_rad)):
            return 0.0
        error = wrap_pi(rig_phase_rad + self.rig_phase_offset_rad - twin_phase_rad)
        self.last_error_rad = error
        if self._last_t is None:
            self._last_t, self._last_rig = t_s, rig_phase_rad
            return 0.0
        if t_s <= self._last_t:
            return 0.0
        dt = t_s - self._last_t
        f = wrap_pi(rig_phase_rad - self._last_rig) / (TWO_PI * dt)
        beta = 1.0 - math.exp(-dt / (0.5 * self.tau_s))
        self.rig_frequency_hz = f if math.isnan(self.rig_frequency_hz) else \
            self.rig_frequency_hz + beta * (f - self.rig_frequency_hz)
        alpha = 1.0 - math.exp(-min(dt, self.tau_s) / self.tau_s)
        self._last_t, self._last_rig = t_s, rig_phase_rad
        if math.isfinite(twin_frequency_hz) and abs(self.rig_frequency_hz - twin_frequency_hz) \
                > self.frequency_tolerance * max(twin_frequency_hz, 1e-9):
            self.held += 1
            return 0.0
        self.updates += 1
        return alpha * error

    def reset(self) -> None:
        """Forget the last sample time (a restart of the twin, a stop of the rig)."""
        self._last_t = None
        self._last_rig = math.nan
        self.rig_frequency_hz = math.nan
        self.last_error_rad = math.nan
