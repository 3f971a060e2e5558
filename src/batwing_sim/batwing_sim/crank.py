"""The wing driven by a crank: one integrator for the twin's measured mode, the virtual rig's
plant and batwing-fit's recordings (ROS-free, time passed in).

**The crank-driven wing** (:class:`CrankWing`). Over an interval of length h the crank turns
at constant acceleration, ``theta(tau) = theta0 + omega0 tau + alpha tau^2 / 2``; the shoulder
follows it through :func:`batwing_sim.shoulder.shoulder_path`. The free coordinate u = q2 is
advanced by the compiled RK4 step (:func:`batwing_sim.fast.rk4_step`, the twin's), in equal
sub-steps no longer than ``max_step_s``, each split where q1_dot changes sign (the crank
crossing k pi, or its rate crossing 0: eq. 9's sign switch) so that every RK4 stage sees a
smooth right-hand side. :meth:`CrankWing.solution` gives the full KKT solution (qdd, the
multipliers, the aerodynamic outputs) at the present state. Each is one compiled call
(:func:`batwing_sim.fast.crank_advance`, :func:`batwing_sim.fast.crank_solution`), the same
arithmetic as the interpreted loop it replaced (src/batwing_sim/test/test_sim_crank_compiled.py
keeps that loop as its reference): paced at 500 Hz, with cold caches, a measured twin step went
from 174 to 83 us of thread CPU (p50) by it, its orbit shadows' from 99 to 55 us.

**The crank estimate** (:class:`CrankEstimator`). The rig reports its crank angle wrapped into
[0, 2 pi) at each sample (the 16-bit wire value: 9.6e-5 rad). The estimator unwraps it against
its own prediction (the turn count that puts the new angle nearest to
``theta + omega dt + alpha dt^2 / 2``), then fits, by least squares and causally, a quadratic
in time through the newest angle exactly, ``theta_k + omega (t - t_k) + alpha (t - t_k)^2 / 2``,
to the previous ``window`` angles no older than ``window_s``: omega and alpha are that
quadratic's rate and acceleration at t_k (a one-sided Savitzky-Golay estimate). Exact for a
crank at constant acceleration; its error against the virtual rig's true crank is measured in
``test/test_sim_crank.py`` and MODEL.md ("Measured drive").

**The measured-drive twin** (:class:`MeasuredTwin`): one rig sample in, at most one twin sample
out, stamped as the rig's and carrying its seq. The interval from the previous rig sample to
this one is integrated along the quadratic fitted at this sample (it passes through this
sample's measured angle; at the previous sample it lies within the phase noise of that one).
Gaps (MODEL.md, "Measured drive"):

- a NaN phase: no twin sample, the state held, counted (``no_phase``);
- a sequence jump with a stamp gap up to ``bridge_max_s``: bridged (the fit spans the gap),
  counted (``gaps``, ``samples_missing``);
- a stamp gap above ``bridge_max_s``, a stamp that goes back (a device-clock restart, the
  driver's clock mapping reset) or a device time that goes back (a board reset): the wing
  restarts from rest at the new crank angle, counted (``restarts``, with the reason in
  ``last_event``);
- a duplicated sample (same seq and stamp): dropped, counted (``duplicates``);
- a state that has left the model (:func:`batwing_sim.monitor.divergence`): the wing restarts
  from rest, counted (``divergences``); that sample is not published.

With ``follow`` (sim_node's ``orbit_follow``) the twin also follows the rig's orbit: where the
model has two settled orbits at the rig's settled frequency, the wing's state is moved to the
one whose currents match the rig's (:mod:`batwing_sim.orbit_follow`; ``follower.state``).

The twin's output is a function of the rig samples alone (no clock is read), so
``batwing-twin-replay`` recomputes it from a bag, bit for bit.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from batwing_sim import fast, monitor
from batwing_sim.orbit_follow import FollowConfig, OrbitFollower
from batwing_sim.params import WingParams
from batwing_sim.shoulder import shoulder_path

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EndStops:
    """A built wing's mechanical stops on the fold q2 (the model has none): one-sided
    spring-dampers that push the fold back inside [q2_low, q2_high] (MODEL.md, "The model's
    valid domain"). The defaults sit 2.1 and 1.8 deg inside the fold range where the linkage
    folds through itself (-17.06..21.27 deg at Table I); stiffness 2900 N m/rad on the fold's
    generalized inertia (~6e-3 kg m^2) rings at ~700 rad/s, damping 4 N m s/rad is ~0.5 of
    critical: |lambda| dt ~1.75 at 2.5 ms steps, inside RK4's stability region. They hold an
    undamped wing (c_v = 0) started with a step to 10 Hz inside -16.1..20.4 deg, where without
    them it winds round the joints (test)."""

    q2_low_rad: float = math.radians(-15.0)
    q2_high_rad: float = math.radians(19.5)
    stiffness_n_m_per_rad: float = 2900.0
    damping_n_m_s_per_rad: float = 4.0

    def __post_init__(self) -> None:
        vals = (self.q2_low_rad, self.q2_high_rad, self.stiffness_n_m_per_rad,
                self.damping_n_m_s_per_rad)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f'end stops must be finite, got {vals!r}')
        if not self.q2_low_rad < 0.0 < self.q2_high_rad:
            raise ValueError(f'end stops need q2_low < 0 < q2_high, got {self.q2_low_rad!r}, '
                             f'{self.q2_high_rad!r} rad')
        if self.stiffness_n_m_per_rad < 0.0 or self.damping_n_m_s_per_rad < 0.0:
            raise ValueError('end-stop stiffness and damping must be >= 0')

    def array(self) -> np.ndarray:
        return np.array([self.q2_low_rad, self.q2_high_rad, self.stiffness_n_m_per_rad,
                         self.damping_n_m_s_per_rad])


#: the stops argument of the compiled step when there are none (never read then)
_NO_STOPS = np.zeros(4)


class CrankWing:
    """The wing's free coordinate driven along a crank motion (see the module docstring)."""

    def __init__(self, params: WingParams, max_step_s: float = 0.0025,
                 stops: EndStops | None = None) -> None:
        if not (math.isfinite(max_step_s) and max_step_s > 0.0):
            raise ValueError(f'max_step_s {max_step_s!r} must be finite and > 0')
        self.stops = stops
        self._stops = stops.array() if stops is not None else None
        self.params = params
        self._pv = params.vector()
        self.A = float(params.amplitude_rad)
        self.q1_mean = float(params.q1_mean_rad)
        self.max_step_s = float(max_step_s)
        self._stage = np.empty((3, 3))
        self.u = 0.0
        self.ud = 0.0

    def set_params(self, params: WingParams) -> None:
        """New wing parameters from the next step on (the state carries on)."""
        self.params = params
        self._pv = params.vector()
        self.A = float(params.amplitude_rad)
        self.q1_mean = float(params.q1_mean_rad)

    def rest(self, theta: float) -> None:
        """The wing at rest in its static equilibrium with the crank held at theta."""
        from batwing_sim.twin import static_equilibrium
        self.u = static_equilibrium(self.params, shoulder_path(self.A, self.q1_mean, theta,
                                                               0.0, 0.0)[0])
        self.ud = 0.0

    def advance(self, theta0: float, omega0: float, alpha: float, h: float) -> None:
        """Integrate over h [s] along theta0 + omega0 t + alpha t^2 / 2 (sub-steps no longer
        than max_step_s, split at the reversals of q1): one compiled call
        (:func:`batwing_sim.fast.crank_advance`)."""
        self.u, self.ud = fast.crank_advance(
            self._pv, self.u, self.ud, theta0, omega0, alpha, h, self.max_step_s, self.A,
            self.q1_mean, self._stops if self._stops is not None else _NO_STOPS,
            self._stops is not None, self._stage)

    @property
    def finite(self) -> bool:
        return math.isfinite(self.u) and math.isfinite(self.ud)

    def path(self, theta: float, omega: float, alpha: float) -> tuple[float, float, float]:
        return shoulder_path(self.A, self.q1_mean, theta, omega, alpha)

    def solution(self, theta: float, omega: float, alpha: float) -> tuple:
        """(q, qd, qdd, lambda, Q_k, outputs, path) at the present state, the crank at
        (theta, omega, alpha): the full KKT solution, one compiled call
        (:func:`batwing_sim.fast.crank_solution`)."""
        return fast.crank_solution(self._pv, self.u, self.ud, theta, omega, alpha, self.A,
                                   self.q1_mean)

    def shoulder_torque(self, theta: float, omega: float, alpha: float) -> float:
        """lambda_1 [N m] at the present state."""
        lam = self.solution(theta, omega, alpha)[3]
        return float(lam[0])


def wrap_pi(x: float) -> float:
    """x wrapped into [-pi, pi)."""
    return (x + math.pi) % TWO_PI - math.pi


class CrankEstimator:
    """Causal estimate of the crank's unwrapped angle, rate and acceleration (module doc)."""

    def __init__(self, window: int = 8, window_s: float = 0.02) -> None:
        if window < 1:
            raise ValueError(f'window {window!r} must be >= 1')
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f'window_s {window_s!r} must be finite and > 0')
        self.window = int(window)
        self.window_s = float(window_s)
        self._hist: deque[tuple[float, float]] = deque(maxlen=self.window)
        self.theta = self.omega = self.alpha = 0.0
        self.t: float | None = None

    def reset(self) -> None:
        self._hist.clear()
        self.theta = self.omega = self.alpha = 0.0
        self.t = None

    def predict(self, t: float) -> float:
        """The unwrapped angle the last estimate predicts at t."""
        if self.t is None:
            return 0.0
        d = t - self.t
        return self.theta + self.omega * d + 0.5 * self.alpha * d * d

    def update(self, t: float, phase: float) -> tuple[float, float, float]:
        """Take the wrapped angle ``phase`` [rad] at t [s]; (theta, omega, alpha) at t."""
        if self.t is None:
            theta = float(phase)
        else:
            pred = self.predict(t)
            theta = pred + wrap_pi(phase - pred)
        hist = self._hist
        if self.t is not None:
            hist.append((self.t, self.theta))
        while hist and t - hist[0][0] > self.window_s:
            hist.popleft()
        omega = alpha = 0.0
        n = len(hist)
        if n == 1:
            (ti, th), = hist
            omega = (theta - th) / (t - ti)
        elif n >= 2:
            # min sum (theta_i - theta - omega tau_i - alpha tau_i^2 / 2)^2, tau_i = t_i - t
            s2 = s3 = s4 = b1 = b2 = 0.0
            for ti, th in hist:
                tau = ti - t
                y = th - theta
                t2 = tau * tau
                s2 += t2
                s3 += t2 * tau
                s4 += t2 * t2
                b1 += y * tau
                b2 += y * t2
            # unknowns (omega, a = alpha / 2): [s2 s3; s3 s4] [omega a] = [b1 b2]
            det = s2 * s4 - s3 * s3
            if det > 1e-30 * s4 * s2:
                omega = (b1 * s4 - b2 * s3) / det
                alpha = 2.0 * (s2 * b2 - s3 * b1) / det
            else:
                omega = b1 / s2
        self.t, self.theta, self.omega, self.alpha = t, theta, omega, alpha
        return theta, omega, alpha


@dataclass
class MeasuredCounters:
    """What the measured-drive twin met (sim_node's /diagnostics)."""

    samples_in: int = 0         # rig samples taken
    samples_out: int = 0        # twin samples produced
    no_phase: int = 0           # rig samples without a crank angle (NaN): none out
    gaps: int = 0               # sequence jumps bridged
    samples_missing: int = 0    # rig samples missing in them (and in restarts)
    restarts: int = 0           # restarts from rest (long gap, clock or device reset)
    duplicates: int = 0         # the same sample twice: dropped
    divergences: int = 0        # states that left the model (not finite, or outside the
    #                             valid fold range): restarted from rest, not published


@dataclass(frozen=True)
class RigSample:
    """What the measured twin needs of one rig MotorCurrents."""

    stamp_ns: int
    seq: int
    phase_rad: float
    device_time_s: float
    upstroke_a: float = math.nan      # the rig's raw currents (the orbit follower's evidence)
    downstroke_a: float = math.nan


SEQ_MODULUS = 1 << 32
#: seq gaps kept in MeasuredTwin.missed (more are counted in ``missed_dropped``)
MAX_MISSED = 1000


class MeasuredTwin:
    """The twin driven by the rig's measured crank (module docstring)."""

    def __init__(self, params: WingParams, max_step_s: float = 0.0025,
                 bridge_max_s: float = 0.1, window: int = 8, window_s: float = 0.02,
                 stops: EndStops | None = None, follow: FollowConfig | None = None) -> None:
        if not (math.isfinite(bridge_max_s) and bridge_max_s > 0.0):
            raise ValueError(f'bridge_max_s {bridge_max_s!r} must be finite and > 0')
        self.params = params
        #: the orbit follower (batwing_sim.orbit_follow; None: off)
        self.follower = (OrbitFollower(params, follow, max_step_s, stops=stops)
                         if follow is not None else None)
        self.wing = CrankWing(params, max_step_s, stops)
        self.crank = CrankEstimator(window, window_s)
        self.bridge_max_s = float(bridge_max_s)
        self.n = MeasuredCounters()
        self.last_event = ''
        self._origin_ns: int | None = None
        self._last: RigSample | None = None
        self._started = False     # the wing has a state (a sample since the last restart)
        self._pending: tuple | None = None    # the follower's step for the last sample
        #: the rig samples this twin never got: (seq, stamp_ns) of the sample before each
        #: seq gap and of the one after (batwing_sim.live_record; at most MAX_MISSED kept)
        self.missed: list[tuple[int, int, int, int]] = []
        self.missed_dropped = 0
        self._seen: RigSample | None = None     # the last sample taken, phase or not

    @property
    def origin_ns(self) -> int | None:
        """The stamp of the first rig sample taken: twin time 0."""
        return self._origin_ns

    def set_params(self, params: WingParams) -> None:
        self.params = params
        self.wing.set_params(params)
        if self.follower is not None:
            self.follower.set_params(params)

    def close(self) -> None:
        """Stop the orbit follower's search thread."""
        if self.follower is not None:
            self.follower.close()

    def _restart(self, why: str | None) -> None:
        if why is not None:
            self.n.restarts += 1
            self.last_event = why
        self.crank.reset()
        self._started = False
        self._pending = None
        if self.follower is not None:
            self.follower.reset()

    def step(self, rs: RigSample, follow: bool = True):
        """Take one rig sample; the twin's sample at its stamp (a TwinSample, seq = the rig's
        seq), or None (no phase, a duplicate, a divergence).

        The orbit follower sees the sample after the twin's sample is built: a move sets the
        state at this sample's time, and the next sample is the first on the new orbit.
        ``follow=False`` leaves that step to :meth:`follow`, which sim_node calls once the
        sample is published (the shadows' steps are not in the sample's latency); the samples
        are the same either way."""
        from batwing_sim.twin import build_sample
        n = self.n
        n.samples_in += 1
        last = self._last
        if last is not None and rs.seq == last.seq and rs.stamp_ns == last.stamp_ns:
            n.duplicates += 1
            return None
        seen, self._seen = self._seen, rs        # every sample, with a phase or without
        if seen is not None and 1 < (rs.seq - seen.seq) % SEQ_MODULUS < SEQ_MODULUS // 2:
            self._missed(seen, rs)
        if not math.isfinite(rs.phase_rad):
            n.no_phase += 1
            return None
        if self._origin_ns is None:
            self._origin_ns = rs.stamp_ns
        if last is not None:
            dt_s = (rs.stamp_ns - last.stamp_ns) * 1e-9
            jump = (rs.seq - last.seq) % SEQ_MODULUS
            if dt_s <= 0.0:
                self._restart(f'stamp went back by {-dt_s:.6f} s at rig seq {rs.seq} '
                              f'(clock mapping restarted): restarted from rest')
            elif rs.device_time_s < last.device_time_s:
                self._restart(f'device clock went back at rig seq {rs.seq} (board reset): '
                              f'restarted from rest')
            elif dt_s > self.bridge_max_s:
                n.samples_missing += max(0, jump - 1)
                self._restart(f'{dt_s:.3f} s without rig crank samples before seq {rs.seq} '
                              f'(> bridge_max_s {self.bridge_max_s:g} s): restarted from rest')
            elif jump != 1:
                n.gaps += 1
                n.samples_missing += (jump - 1) if jump < SEQ_MODULUS // 2 else 0
                self.last_event = f'{jump - 1} rig samples missing before seq {rs.seq}: bridged'
        t_prev = self.crank.t
        theta, omega, alpha = self.crank.update((rs.stamp_ns - self._origin_ns) * 1e-9,
                                                rs.phase_rad)
        t = self.crank.t
        wing = self.wing
        h = 0.0
        if not self._started:
            wing.rest(theta)
            self._started = True
        else:
            h = t - t_prev
            # the fitted quadratic over [t_prev, t]: its angle, rate at t_prev
            wing.advance(theta - omega * h + 0.5 * alpha * h * h, omega - alpha * h, alpha, h)
        self._last = rs
        sample = None
        why = None
        if wing.finite:
            out = wing.solution(theta, omega, alpha)
            why = monitor.divergence(self.params, out[0], out[1])
        else:
            why = 'state not finite'
        if why is not None:
            n.divergences += 1
            self.last_event = f'diverged at rig seq {rs.seq}: {why}: restarted from rest'
            self._restart(None)
            return None
        # the published crank angle is the rig's own (wrapped; theta % 2 pi of the unwrapped
        # estimate can round to 2 pi where the rig says 0)
        sample = build_sample(self.params, rs.seq, t, out, rs.phase_rad, omega / TWO_PI,
                              True)
        n.samples_out += 1
        if self.follower is not None:
            self._pending = (rs, t, theta, omega, alpha, h)
            if follow:
                self.follow()
        return sample

    def _missed(self, before: RigSample, after: RigSample) -> None:
        if len(self.missed) < MAX_MISSED:
            self.missed.append((before.seq, before.stamp_ns, after.seq, after.stamp_ns))
        else:
            self.missed_dropped += 1

    def follow(self) -> None:
        """The orbit follower's step for the last sample :meth:`step` built (with
        ``follow=False``): its shadows advanced, and the twin moved to the rig's orbit when
        the evidence says so (batwing_sim.orbit_follow). Nothing to do without one."""
        pending, self._pending = self._pending, None
        fol, wing = self.follower, self.wing
        if pending is None or fol is None or not wing.finite:
            return
        rs, t, theta, omega, alpha, h = pending
        move = fol.observe(t, theta, omega, alpha, h, rs.upstroke_a, rs.downstroke_a,
                           wing.u, wing.ud)
        if move is not None:
            wing.u, wing.ud = move
            st = fol.state
            self.last_event = (f'moved to orbit {st.labels[st.twin_orbit]} at rig seq '
                               f'{rs.seq}: the rig\'s currents match it best (residual '
                               f'{min(st.residuals_a):.3f} A against '
                               f'{max(st.residuals_a):.3f} A)')


def measured_twin(params: WingParams, values: Mapping[str, Any]) -> MeasuredTwin:
    """The measured twin as sim_node builds it from its parameters (``dt_s``, ``bridge_max_s``,
    ``crank_window``, ``crank_window_s``, ``end_stops``, ``orbit_follow``): batwing-twin-replay
    builds the same."""
    return MeasuredTwin(params, max_step_s=float(values['dt_s']),
                        bridge_max_s=float(values['bridge_max_s']),
                        window=int(values['crank_window']),
                        window_s=float(values['crank_window_s']),
                        stops=EndStops() if values.get('end_stops') else None,
                        follow=FollowConfig() if values.get('orbit_follow') else None)
