"""The twin's steady per-cycle motor currents at a flapping frequency, on its fast path.

At a constant crank frequency f the twin's wing settles onto a periodic orbit (MODEL.md: an
attractor). :meth:`TwinModel.cycle` integrates the free coordinate from the static equilibrium
with :func:`batwing_sim.fast.cosine_run` (numba RK4, the same kernel and reversal splitting as
the twin) for ``cycles`` periods and keeps the last one, ``points`` steps per period, with the
shoulder torque lambda_1 at each step from the full KKT system (:func:`batwing_sim.fast.
solve_full`). :func:`motor_currents` is :func:`batwing_sim.motor.currents` vectorised over a
cycle (the same equations: motoring / back-driven efficiency, stroke share, no-load current).
Changing only motor parameters reuses the cached orbits: only wing parameters integrate again.

**Which orbit** (issue #22 section 2). Where the wing has more than one settled orbit at a
frequency, the run along the dwell path (``path``: each dwell from the previous one's orbit, the
first from rest) reaches one of them, and the rig may sit on another. An :class:`OrbitHold`
(``hold=`` of :meth:`TwinModel.cycle`) puts a window on a chosen orbit instead: the run starts
from the hold's Poincare point (crank phase 0) and, when valid, moves the hold to the run's end,
so the next evaluation (the least squares' next step) starts on the same branch, a small step
from the new orbit (continuation). :meth:`TwinModel.orbits` is :func:`batwing_sim.orbits.orbits`
at the fit's steps per cycle, cached per wing values and frequency; :mod:`batwing_fit.
orbit_choice` picks the orbit per window.

**Where the twin integrates.** An orbit is only a solution of the model while q2 stays inside
the valid fold range (:func:`batwing_sim.monitor.fold_range_rad`, -17.06..21.27 deg at Table
I; past it the linkage folds through itself) and the state stays finite. A run that leaves it
anywhere (its transient included) gives a :class:`Cycle` with ``valid`` False, the reason in
``invalid``, and NaN currents: the fit treats such parameter values as a rejected step, never
as a crash (:func:`batwing_sim.fast.solve_full` refuses a non-finite state with LinAlgError).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import itertools
import math
from typing import Any, Mapping, Sequence

import numpy as np

from batwing_sim import fast, model
from batwing_sim.params import MotorParams, WingParams, from_dict, load_raw
from batwing_sim.shoulder import shoulder_path

TWO_PI = 2.0 * math.pi
#: a wing value that is no table1.yaml key: the three link lengths (l_a_m, l_f_m, l_h_m) times
#: this factor, everything else (masses, inertias, membrane chords) as in the file (issue #22
#: section 5: one length scale for a built wing whose links are not Table I's)
LENGTH_SCALE = 'length_scale'
LINKS = ('l_a_m', 'l_f_m', 'l_h_m')
#: the rig's drive train beyond table1.yaml's motor block, as the lab knows it (fixed in the
#: fit unless named in --fit; PLANT.md gives the values): the gearbox's loss at the output
#: shaft, Coulomb + viscous, which the motors supply through the gearbox like the wing's
#: torque (so it passes the efficiency: / eta while motoring, * eta while back-driven), and the
#: supply the duty is a share of (open-circuit voltage, internal resistance: its sag)
RIG_DEFAULTS = {
    'gearbox.coulomb_n_m': 1.5e-3,
    'gearbox.viscous_n_m_s': 2.0e-4,
    'supply.voltage_v': 6.0,
    'supply.internal_ohm': 0.25,
}
#: sim_node's drive train: no gearbox loss (its motor model is batwing_sim.motor's), for
#: scoring a params.yaml as sim_node runs it
SIM_NODE_RIG = {**RIG_DEFAULTS, 'gearbox.coulomb_n_m': 0.0, 'gearbox.viscous_n_m_s': 0.0}


#: the orbit finder's start grid for the fit (batwing_sim.orbits.orbits arguments): 6 x 4
#: starts (+ rest) settled 30 cycles, against its default 16 x 16 and 60. It finds both orbits
#: at 2.5 Hz (c_v 1e-3, 1.3e-3), 2.75 Hz (c_v 1e-3..1.5e-3), 3.5 and 6 Hz (Table I), as the
#: default grid does, in about 0.1 s per frequency instead of 1.3 s (each basin holds 17-35 %
#: of the starts; the multipliers |0.45-0.6|^30 < 1e-6 settle them)
ORBIT_GRID = {'n_u': 6, 'n_ud': 4, 'settle': 30}
_HOLD_IDS = itertools.count()


@dataclass(eq=False)
class OrbitHold:
    """A window held on one settled orbit: the Poincare point (q2, q2_dot at crank phase 0)
    its next run starts from, moved to each valid run's end (continuation along the branch)."""

    u_rad: float
    ud_rad_s: float
    key: int = field(default_factory=lambda: next(_HOLD_IDS))

    def restart(self, u_rad: float, ud_rad_s: float) -> None:
        """Back to this point, its earlier runs forgotten (a new cache key)."""
        self.u_rad, self.ud_rad_s = float(u_rad), float(ud_rad_s)
        self.key = next(_HOLD_IDS)


def is_rig_key(name: str) -> bool:
    return name.startswith(('gearbox.', 'supply.'))


@dataclass(frozen=True)
class Cycle:
    """One steady period of the twin at frequency_hz: phase grid and lambda_1 on it."""

    frequency_hz: float
    phase_rad: np.ndarray      # 0, 2 pi / n, ...
    lambda1_n_m: np.ndarray    # shoulder torque along the cycle [N m]
    q2_range_rad: float        # the fold on the orbit (for reports)
    settled_rad: float         # |q2| change over the last cycle (how settled the orbit is)
    u_end: float = 0.0         # q2 and its rate at the end (crank phase 0): the next start
    ud_end: float = 0.0
    q2_min_rad: float = 0.0    # over the whole run (transient included)
    q2_max_rad: float = 0.0
    invalid: str = ''          # why the run is not a solution of the model ('' = valid)

    @property
    def valid(self) -> bool:
        return not self.invalid


def gearbox_loss_n_m(rig: Mapping[str, float], omega: float) -> float:
    """The gearbox's loss torque at the output shaft at crank rate omega [N m]."""
    if omega == 0.0:
        return 0.0
    return math.copysign(rig.get('gearbox.coulomb_n_m', 0.0), omega) + \
        rig.get('gearbox.viscous_n_m_s', 0.0) * omega


def motor_currents(m: MotorParams, cycle: Cycle, amplitude_rad: float,
                   rig: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two motor currents along a cycle (batwing_sim.motor.currents, vectorised), with
    the gearbox's loss torque (``rig``, RIG_DEFAULTS' keys; none if None) added to the crank
    torque before the efficiency, as the rig's drive train does."""
    ph = cycle.phase_rad
    omega = TWO_PI * cycle.frequency_hz
    sin = np.sin(ph)
    tau_c = cycle.lambda1_n_m * amplitude_rad * sin
    if rig:
        tau_c = tau_c + gearbox_loss_n_m(rig, omega)
    motoring = tau_c * omega >= 0.0
    tau_m = np.where(motoring, tau_c / (m.gear_ratio * m.efficiency),
                     tau_c * m.efficiency / m.gear_ratio)
    q1_dot = amplitude_rad * omega * sin
    up_share = np.where(q1_dot > 0.0, m.stroke_share, 1.0 - m.stroke_share)
    i0 = m.no_load_current_a if omega != 0.0 else 0.0
    k = m.torque_constant_n_m_per_a
    return up_share * tau_m / k + i0, (1.0 - up_share) * tau_m / k + i0


def duty(m: MotorParams, frequency_hz: float, up_a: np.ndarray, down_a: np.ndarray,
         rig: Mapping[str, float]) -> np.ndarray:
    """The drive's duty along a cycle: each motor's armature voltage R i + K_t N omega (at the
    two motors' mean current) as a share of the supply after its sag,
    d (V0 - R_int |d| (|i_up| + |i_down|)) = V, solved for d (the rig's plant and firmware)."""
    omega = TWO_PI * frequency_hz
    v = m.resistance_ohm * 0.5 * (up_a + down_a) + \
        m.torque_constant_n_m_per_a * m.gear_ratio * omega
    v0 = rig['supply.voltage_v']
    a = rig['supply.internal_ohm'] * (np.abs(up_a) + np.abs(down_a))
    av = np.abs(v)
    with np.errstate(invalid='ignore', divide='ignore'):
        disc = np.maximum(v0 * v0 - 4.0 * a * av, 0.0)
        d = np.where(a > 1e-12, (v0 - np.sqrt(disc)) / (2.0 * np.maximum(a, 1e-12)), av / v0)
    return np.sign(v) * d


def _invalid(f: float, n: int, why: str, q2_min: float = math.nan,
             q2_max: float = math.nan) -> Cycle:
    """A cycle that is no solution of the model: NaN torque (so NaN currents), the reason."""
    ph = TWO_PI * np.arange(n) / n
    return Cycle(f, ph, np.full(n, math.nan), math.nan, math.nan, math.nan, math.nan,
                 q2_min, q2_max, why)


def split_values(values: Mapping[str, float]) -> tuple[dict[str, Any], dict[str, float]]:
    """{'c_v_n_m_s': .., 'motor.efficiency': ..} -> (wing overrides, motor overrides)."""
    wing = {k: v for k, v in values.items()
            if not k.startswith('motor.') and not is_rig_key(k)}
    motor = {k.split('.', 1)[1]: v for k, v in values.items() if k.startswith('motor.')}
    return wing, motor


class TwinModel:
    """The twin of a parameter file (Table I by default) with parameter values changed."""

    def __init__(self, params_path: str | None = None, points: int = 400, cycles: int = 30,
                 rig: Mapping[str, float] | None = None) -> None:
        self.raw = load_raw(params_path)
        #: the drive train's values beyond the motor block (RIG_DEFAULTS unless given)
        self.rig = dict(RIG_DEFAULTS if rig is None else rig)
        self.points = points
        self.cycles = cycles
        self._cache: dict[tuple, dict[Any, Cycle]] = {}
        self._orbits: dict[tuple, dict[str, Any]] = {}
        self.integrations = 0
        self.orbit_searches = 0

    def params(self, values: Mapping[str, float]) -> WingParams:
        """The wing parameters of the file with ``values`` (table1.yaml keys) applied."""
        raw = dict(self.raw)
        wing, motor = split_values(values)
        for key, value in wing.items():
            if key == LENGTH_SCALE:
                continue
            if key not in raw:
                raise KeyError(key)
            raw[key] = value
        if LENGTH_SCALE in wing:
            for key in LINKS:
                raw[key] = float(raw[key]) * float(wing[LENGTH_SCALE])
        if motor:
            raw['motor'] = {**raw.get('motor', {}), **motor}
        return from_dict(raw)

    def cycle(self, values: Mapping[str, float], frequency_hz: float,
              path: Sequence[float] = (), hold: OrbitHold | None = None) -> Cycle:
        """The steady cycle at frequency_hz for these (wing) values (cached).

        ``hold``: the window is held on a chosen orbit (:class:`OrbitHold`): the run starts
        from the hold's point instead of along ``path``, and moves the hold to its end.

        ``path``: the dwell frequencies the wing went through before this one since it last
        started from rest (oldest first). The wing can have more than one attractor at a
        frequency (with little damping: MODEL.md's fold mode); which one it settles on depends
        on where it comes from, so the orbit is continued along the same path as the rig's:
        each dwell starts from the previous one's orbit at crank phase 0, the first from the
        static equilibrium.
        """
        wing, _ = split_values(values)
        key = tuple(sorted(wing.items()))
        per = self._cache.setdefault(key, {})
        if hold is not None:
            held = ('hold', hold.key, float(frequency_hz))
            if held not in per:
                c = self._integrate(self.params(wing), float(frequency_hz),
                                    (hold.u_rad, hold.ud_rad_s))
                if c.valid:
                    hold.u_rad, hold.ud_rad_s = c.u_end, c.ud_end
                per[held] = c
                self.integrations += 1
                self._trim()
            return per[held]
        chain = tuple(float(f) for f in path) + (float(frequency_hz),)
        if chain not in per:
            p = self.params(wing)
            start = None
            prev = None
            if len(chain) > 1:
                prev = self.cycle(values, chain[-2], chain[:-2])
                start = (prev.u_end, prev.ud_end)
            if prev is not None and not prev.valid:
                per[chain] = _invalid(chain[-1], self.points,
                                      f'continued from {chain[-2]:g} Hz: {prev.invalid}')
            else:
                per[chain] = self._integrate(p, chain[-1], start)
            self.integrations += 1
            self._trim()
        return per[chain]

    def _trim(self) -> None:
        if len(self._cache) > 64:
            self._cache.pop(next(iter(self._cache)))

    def orbits(self, values: Mapping[str, float], frequency_hz: float) -> dict[str, Any]:
        """The wing's settled orbits at frequency_hz for these values
        (:func:`batwing_sim.orbits.orbits` on ORBIT_GRID at this model's steps per cycle;
        cached per wing values and frequency)."""
        from batwing_sim import orbits
        wing, _ = split_values(values)
        key = (tuple(sorted(wing.items())), float(frequency_hz))
        if key not in self._orbits:
            self._orbits[key] = orbits.orbits(self.params(wing), float(frequency_hz),
                                              steps=self.points, **ORBIT_GRID)
            self.orbit_searches += 1
            if len(self._orbits) > 64:
                self._orbits.pop(next(iter(self._orbits)))
        return self._orbits[key]

    def run_from(self, values: Mapping[str, float], frequency_hz: float, u_rad: float,
                 ud_rad_s: float) -> Cycle:
        """The cycle after ``cycles`` periods from (u, u_dot) at crank phase 0 (not cached)."""
        self.integrations += 1
        return self._integrate(self.params(values), float(frequency_hz), (u_rad, ud_rad_s))

    def _integrate(self, p: WingParams, f: float,
                   start: tuple[float, float] | None = None) -> Cycle:
        from batwing_sim.twin import static_equilibrium
        n = self.points
        w = TWO_PI * f
        dt = 1.0 / (f * n)
        A, qm = p.amplitude_rad, p.q1_mean_rad
        pv = p.vector()
        u0, ud0 = (static_equilibrium(p, -A + qm), 0.0) if start is None else start
        from batwing_sim import monitor
        us, uds = fast.cosine_run(pv, A, w, qm, u0, ud0, 0.0, dt, n * self.cycles, 1)
        lo, hi = monitor.fold_range_rad(p)
        if not (np.all(np.isfinite(us)) and np.all(np.isfinite(uds))):
            return _invalid(f, n, f'the twin\'s orbit at {f:g} Hz is not finite (blew up)')
        q2_min, q2_max = float(us.min()), float(us.max())
        if not (lo < q2_min and q2_max < hi):
            return _invalid(f, n, f'the twin\'s wing at {f:g} Hz leaves the valid fold range '
                            f'({math.degrees(lo):.2f}..{math.degrees(hi):.2f} deg): q2 '
                            f'{math.degrees(q2_min):.1f}..{math.degrees(q2_max):.1f} deg',
                            q2_min, q2_max)
        u, ud = us[-n - 1:-1], uds[-n - 1:-1]
        ph = TWO_PI * np.arange(n) / n
        lam = np.empty(n)
        try:
            for i in range(n):
                path = shoulder_path(A, qm, float(ph[i]), w, 0.0)
                q, qd = model.on_manifold(p, float(u[i]), float(ud[i]), path)
                sg = 1.0 if path[1] > 0.0 else (-1.0 if path[1] < 0.0 else 0.0)
                lam[i] = fast.solve_full(q, qd, path[2], sg, pv)[1][0]
        except (np.linalg.LinAlgError, ValueError, ZeroDivisionError) as exc:
            return _invalid(f, n, f'the twin\'s KKT solve at {f:g} Hz failed: {exc}',
                            q2_min, q2_max)
        if not np.all(np.isfinite(lam)):
            return _invalid(f, n, f'the twin\'s shoulder torque at {f:g} Hz is not finite',
                            q2_min, q2_max)
        return Cycle(f, ph, lam, float(np.ptp(u)), float(abs(us[-1] - us[-n - 1])),
                     float(us[-1]), float(uds[-1]), q2_min, q2_max)

    def currents(self, values: Mapping[str, float], frequency_hz: float,
                 path: Sequence[float] = (), hold: OrbitHold | None = None,
                 cycle: Cycle | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phase grid, upstroke, downstroke current) of the steady cycle (``cycle``: of
        that cycle instead, e.g. a candidate orbit's)."""
        cyc = cycle if cycle is not None else self.cycle(values, frequency_hz, path, hold)
        p = self.params(values)
        up, down = motor_currents(p.motor, cyc, p.amplitude_rad, self.rig_values(values))
        return cyc.phase_rad, up, down

    def rig_values(self, values: Mapping[str, float]) -> dict[str, float]:
        """The drive train's values: this model's, with any of ``values`` (gearbox.*,
        supply.*) applied."""
        return {**self.rig, **{k: float(v) for k, v in values.items() if is_rig_key(k)}}

    def duty(self, values: Mapping[str, float], frequency_hz: float,
             path: Sequence[float] = (), hold: OrbitHold | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """(phase grid, the drive's duty) along the steady cycle (:func:`duty`)."""
        ph, up, down = self.currents(values, frequency_hz, path, hold)
        p = self.params(values)
        return ph, duty(p.motor, frequency_hz, up, down, self.rig_values(values))
