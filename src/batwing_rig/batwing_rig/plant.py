"""The hardware-free rig's physics: motors, gearbox, crank, wing load, current sensors (ROS-free).

The rig: two DC motors in a 58:1 twin-motor gearbox turn one output shaft, the crank, at angle
``theta``; a crank-rocker linkage turns that rotation into the shoulder angle
``q1 = -A cos(theta) + q1_mean`` (batwing_sim's convention). The firmware's speed loop makes
the crank follow the frequency set-point; here the loop is a first-order lag of time constant
``speed_loop_tau_s`` on the crank speed, and no faster than the speed that the clamped duty
(``max_duty`` of the supply) sustains against the present motor current.

The load: the twin's wing (:class:`WingLoad`: the same model, integrator and damping as
:class:`batwing_sim.twin.Twin` in sim_node) driven along the shoulder path
``(q1, q1_dot, q1_ddot)`` the crank makes, constant crank acceleration within a plant step. Its
free coordinate (q2, with q3, q4 tied to it by the constraints) is integrated by
:func:`batwing_sim.fast.rk4_step` at the plant step (``plant_dt_s``, 2 ms; the twin's RK4 step is
2.5 ms), split at the reversals of q1 as the twin splits them, with the passive-joint damping
``joint_damping_n_m_s`` of sim_node (0.002 N m s/rad, batwing_sim config/sim.yaml, = Table I's c_v
as read in MODEL.md). The
shoulder torque ``lambda_1`` comes from the full KKT system (:func:`batwing_sim.fast.solve_full`).
At steady flapping the rig's currents are therefore the twin's predicted currents at the same
crank phase, plus what the rig adds: the crank's speed-loop lag, the gearbox's viscous loss, the
reflected rotor inertia, sensor noise and the ADC. (The arm-joint end stops of earlier versions
are gone: they were a workaround for the wind-up of the earlier wing (semi-implicit Euler, no
damping) when the crank started from rest; this one stays bounded through that start, tested.)
The crank torque is ``lambda_1 * dq1/dtheta = lambda_1 * A sin(theta)`` plus the gearbox's
viscous loss and the reflected rotor inertia.

The motors: ``batwing_sim.motor`` (the same parameters and equations as the twin) maps that
crank torque and the crank speed to the two motor currents (the motor named for the stroke,
upstroke while q1 rises, carries ``stroke_share``); its armature equation
``V = R i + K_t N omega`` gives the duty on a ``supply_v`` supply. With the motors disabled
the H-bridge is open: no current, and the crank coasts to a stop.

The current sensors (ACS712-5A class on the Uno's 10-bit ADC at 5 V: 512 counts at 0 A,
0.0264 A per count) add Gaussian noise and quantise.

Everything takes time as an argument; a seeded ``random.Random`` makes runs reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import random

import numpy as np

from batwing_common import limits
from batwing_sim import motor
from batwing_sim.params import MotorParams

#: 5 V / 10 bit / 185 mV per A = 0.0264 A/count, and the output at 0 A (Vcc / 2): the nominal
#: sensor of batwing_common.limits (the driver converts with the same two by default)
A_PER_COUNT_ACS712_5A = limits.CURRENT_A_PER_COUNT
ADC_OFFSET_COUNTS = limits.CURRENT_OFFSET_COUNTS


@dataclass(frozen=True)
class PlantConfig:
    """Rig hardware values not in the wing parameters (estimates for the lab's bench).

    The defaults are the *ideal* plant: the twin's own wing and motor, no unmodelled effect.
    The hardware-free rig (batwing-fake-rig, both backends) runs the virtual rig's truth
    instead: :func:`load_plant` (``config/plant.yaml``, PLANT.md) fills every field below and
    ``wing_overrides`` / ``motor`` from that file.
    """

    plant_dt_s: float = 0.002            # physics step; samples in between hold the last step
    speed_loop_tau_s: float = 0.08       # crank speed follows the set-point with this lag [s]
    supply_v: float = 6.0                # motor driver supply, open circuit [V]
    rotor_inertia_kg_m2: float = 5.0e-8  # one motor's rotor + pinion inertia [kg m^2]
    gearbox_viscous_n_m_s: float = 2.0e-4  # output-shaft viscous loss [N m s/rad]
    adc_offset_counts: float = ADC_OFFSET_COUNTS
    a_per_count: float = A_PER_COUNT_ACS712_5A
    noise_counts: float = 1.2            # sensor + ADC noise, standard deviation [counts]
    wing: bool = True                    # False: no wing load (motors and gearbox only)
    #: passive-joint damping of the wing [N m s/rad]: sim_node's joint_damping_n_m_s
    #: (batwing_sim config/sim.yaml), so the rig's wing is the twin's; < 0 keeps the file's c_v
    joint_damping_n_m_s: float = 0.002
    seed: int = 1
    # --- what the twin does not model (0 / 1 = absent: the ideal plant)
    electrical_tau_s: float = 0.0        # motor armature L/R: current lags its steady value [s]
    gearbox_coulomb_n_m: float = 0.0     # output-shaft Coulomb friction [N m]
    supply_internal_ohm: float = 0.0     # supply sag: V = V0 - R_int |duty| (|i_up| + |i_down|)
    sensor_offset_up_a: float = 0.0      # current-sensor zero error, upstroke channel [A]
    sensor_offset_down_a: float = 0.0    # ... downstroke channel [A]
    sensor_gain_up: float = 1.0          # current-sensor sensitivity error (1 = exact) [-]
    sensor_gain_down: float = 1.0
    sensor_filter_hz: float = 0.0        # first-order anti-alias RC before the ADC (0: none)
    sensor_delay_s: float = 0.0          # sensor + conversion delay [s]
    #: wing parameter overrides of the default Table I wing (Table I keys, e.g.
    #: (('c_v_n_m_s', 2.6e-3),)) when RigPlant gets no params; joint_damping_n_m_s >= 0 still
    #: replaces c_v (load_plant sets it to -1 so that the file's c_v_n_m_s holds)
    wing_overrides: tuple = ()
    motor: MotorParams | None = None     # None: the wing file's (Table I) motor
    #: the built wing's end stops on q2 (batwing_sim.crank.EndStops; stiffness 0: none, the
    #: ideal plant; plant.yaml's `stops:` section sets them, on)
    stop_low_deg: float = -15.0
    stop_high_deg: float = 19.5
    stop_stiffness_n_m_per_rad: float = 0.0
    stop_damping_n_m_s_per_rad: float = 4.0

    def __post_init__(self) -> None:
        for name in ('plant_dt_s', 'speed_loop_tau_s', 'supply_v', 'a_per_count'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        for name in ('noise_counts', 'electrical_tau_s', 'gearbox_coulomb_n_m',
                     'supply_internal_ohm', 'sensor_filter_hz', 'sensor_delay_s',
                     'rotor_inertia_kg_m2', 'gearbox_viscous_n_m_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        if not self.stop_low_deg < 0.0 < self.stop_high_deg:
            raise ValueError(f'stop_low_deg < 0 < stop_high_deg, got {self.stop_low_deg!r}, '
                             f'{self.stop_high_deg!r}')
        for name in ('stop_stiffness_n_m_per_rad', 'stop_damping_n_m_s_per_rad'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        if self.sensor_delay_s > 0.05:
            raise ValueError(f'sensor_delay_s must be <= 0.05 s, got {self.sensor_delay_s!r}')


@dataclass(frozen=True)
class PlantOutput:
    """One sample of the rig's sensors."""

    adc_up: int              # upstroke motor current sensor [counts 0..1023]
    adc_down: int            # downstroke motor current sensor [counts 0..1023]
    current_up_a: float      # the true currents behind them [A]
    current_down_a: float
    duty: float              # PWM duty [-1, 1]
    phase_rad: float         # crank angle in [0, 2 pi)


class WingLoad:
    """The twin's wing on the shoulder, driven by the crank: integrates it, returns lambda_1.

    A thin holder of :class:`batwing_sim.crank.CrankWing`, the one crank-driven integrator
    (the twin's measured mode and batwing-fit use it too): one RK4 step per plant step along the
    crank's own motion over it (constant crank acceleration within a step), split where q1_dot
    changes sign, the joint damping ``c_v`` the twin node uses (sim_node's
    ``joint_damping_n_m_s``), and the shoulder torque lambda_1 from the full KKT system
    (:func:`batwing_sim.fast.solve_full`) at the end of each step. The wing starts at the
    twin's static equilibrium (:func:`batwing_sim.twin.static_equilibrium`).

    A numerical blow-up (a state that is not finite) puts the wing back at rest and is
    counted in ``resets`` (never set back: the rig reports it); a state outside the model's
    valid fold range (:func:`batwing_sim.monitor.fold_range_rad`) is counted in
    ``domain_exits`` each time it is entered.
    """

    def __init__(self, params: object, max_step_s: float = 0.002,
                 stops: object | None = None) -> None:
        from batwing_sim import crank, fast, monitor
        self._monitor = monitor
        self.params = params
        self.amplitude_rad = float(params.amplitude_rad)  # type: ignore[attr-defined]
        self.q1_mean_rad = float(params.q1_mean_rad)  # type: ignore[attr-defined]
        self.stops = stops
        self._wing = crank.CrankWing(params, max_step_s=max_step_s,  # type: ignore[arg-type]
                                     stops=stops)  # type: ignore[arg-type]
        self._lo, self._hi = monitor.fold_range_rad(params)  # type: ignore[arg-type]
        fast.rk4_step(params.vector(), 0.0, 0.0, 1e-3, np.zeros((3, 3)), 1.0)  # type: ignore
        self.resets = 0
        self.domain_exits = 0
        self._outside = False
        self.reset()

    @property
    def q2(self) -> float:
        return self._wing.u

    @property
    def q2_dot(self) -> float:
        return self._wing.ud

    def reset(self) -> None:
        """The wing at rest in its static equilibrium at the bottom of the stroke (theta = 0)."""
        self._wing.rest(0.0)
        self.lambda1_n_m = 0.0
        self._outside = False

    def advance(self, theta0: float, omega0: float, alpha: float, dt_s: float) -> float:
        """Advance the wing over dt_s along the crank motion theta0 + omega0 t + alpha t^2 / 2.

        Returns lambda_1 [N m] at the end of the step.
        """
        wing = self._wing
        wing.advance(theta0, omega0, alpha, dt_s)
        if not wing.finite:
            self.reset()   # never let a numerical blow-up take the rig down (counted)
            self.resets += 1
            return 0.0
        outside = not self._lo < wing.u < self._hi
        if outside and not self._outside:
            self.domain_exits += 1
        self._outside = outside
        theta1 = theta0 + omega0 * dt_s + 0.5 * alpha * dt_s * dt_s
        self.lambda1_n_m = wing.shoulder_torque(theta1, omega0 + alpha * dt_s, alpha)
        return self.lambda1_n_m


def end_stops(config: PlantConfig) -> object | None:
    """The wing's end stops of a plant config (None where its stiffness is 0)."""
    if config.stop_stiffness_n_m_per_rad == 0.0:
        return None
    from batwing_sim.crank import EndStops
    return EndStops(math.radians(config.stop_low_deg), math.radians(config.stop_high_deg),
                    config.stop_stiffness_n_m_per_rad, config.stop_damping_n_m_s_per_rad)


class RigPlant:
    """Crank + gearbox + motors + wing + sensors, advanced to the time of each sample."""

    def __init__(self, params: object | None = None, config: PlantConfig = PlantConfig()
                 ) -> None:
        if params is None:
            from batwing_sim.params import load_params
            params = load_params(overrides=dict(config.wing_overrides))
        self.params = params
        self.motor = config.motor or params.motor  # type: ignore[attr-defined]
        self.config = config
        if config.joint_damping_n_m_s >= 0.0:
            params = params.with_(c_v_n_m_s=config.joint_damping_n_m_s)  # type: ignore
        self.wing_params = params
        self.wing = WingLoad(params, stops=end_stops(config)) if config.wing else None
        self._rng = random.Random(config.seed)
        self.reset(0.0)

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel a plant step uses, then reset the
        wing.

        RigPlant compiles its RK4 step when built, but the shoulder torque's KKT solve
        (``batwing_sim.fast.solve_full``) was compiled on the first sample: on a fresh clone
        (empty numba cache) that stalled the first poll ~5 s, after the rig had said it was
        ready, so the driver's first Identify went unanswered past its hello timeout and the
        samples due meanwhile were skipped as an overrun (issue #10 item 11).
        """
        if self.wing is not None:
            self.wing.advance(0.0, 2.0 * math.pi, 0.0, self.config.plant_dt_s)
            self.wing.reset()

    def reset(self, t: float) -> None:
        """Crank at rest at theta = 0 (wing at the bottom of its stroke), time origin t."""
        self.t = t
        self.theta_rad = 0.0
        self.omega_rad_s = 0.0
        self.alpha_rad_s2 = 0.0
        self.duty = 0.0
        self.torque_n_m = 0.0
        self.current_up_a = 0.0
        self.current_down_a = 0.0
        self.supply_now_v = self.config.supply_v
        # the sensor chain: RC state per channel and a short history for the delay
        self._sensed = (0.0, 0.0)
        self._history: list[tuple[float, float, float]] = [(t, 0.0, 0.0)]
        if self.wing is not None:
            self.wing.reset()

    def crank_frequency_hz(self) -> float:
        return self.omega_rad_s / (2.0 * math.pi)

    def step_to(self, t: float, setpoint_hz: float | None, open_duty: float, enabled: bool,
                max_duty: float = 1.0) -> PlantOutput:
        """Advance the physics to time t (whole plant steps) and read the sensors."""
        dt = self.config.plant_dt_s
        while self.t + dt <= t:
            self._step(dt, setpoint_hz, open_duty, enabled, max_duty)
            self.t += dt
            self._sense(dt)
        return self._read()

    def _step(self, dt: float, setpoint_hz: float | None, open_duty: float, enabled: bool,
              max_duty: float) -> None:
        cfg = self.config
        m = self.motor
        N, kt, R = m.gear_ratio, m.torque_constant_n_m_per_a, m.resistance_ohm
        # Supply sag: the source's internal resistance carries |duty| x the motor currents.
        supply = cfg.supply_v - cfg.supply_internal_ohm * abs(self.duty) * (
            abs(self.current_up_a) + abs(self.current_down_a))
        supply = max(supply, 0.05 * cfg.supply_v)
        self.supply_now_v = supply
        if not enabled:
            target = 0.0
            tau = cfg.speed_loop_tau_s * 0.5     # motors off: the load and friction stop it
        elif setpoint_hz is None:
            # Open-loop duty: the speed the duty sustains against the present load.
            v = open_duty * supply
            i_total = self.current_up_a + self.current_down_a
            target = (v - R * 0.5 * i_total) / (kt * N)
            tau = cfg.speed_loop_tau_s
        else:
            target = 2.0 * math.pi * setpoint_hz
            tau = cfg.speed_loop_tau_s
            # Duty saturation: no faster than the clamped voltage sustains at this load.
            i_motor = 0.5 * (self.current_up_a + self.current_down_a)
            limit = (max_duty * supply - R * max(i_motor, 0.0)) / (kt * N)
            target = min(target, max(limit, 0.0))
        alpha = (target - self.omega_rad_s) / tau
        # Constant crank acceleration over the step (the wing sees the same motion).
        theta0, omega0 = self.theta_rad, self.omega_rad_s
        omega = omega0 + dt * alpha
        theta = theta0 + dt * omega0 + 0.5 * dt * dt * alpha
        load = 0.0
        if self.wing is not None:
            lam = self.wing.advance(theta0, omega0, alpha, dt)
            load = lam * self.wing.amplitude_rad * math.sin(theta)
        # Output-shaft torque the motors supply: wing, gearbox loss, reflected rotor inertia.
        torque = load + cfg.gearbox_viscous_n_m_s * omega + \
            2.0 * cfg.rotor_inertia_kg_m2 * N * N * alpha
        if cfg.gearbox_coulomb_n_m and omega != 0.0:
            torque += math.copysign(cfg.gearbox_coulomb_n_m, omega)
        q1_dot = math.sin(theta) * omega      # sign of the shoulder rate: which stroke
        if enabled:
            # batwing_sim.motor with the crank torque as the "shoulder torque" at dq1/dtheta 1.
            mc = motor.currents(m, torque, 1.0, omega, q1_dot)
            up, down = mc.upstroke_a, mc.downstroke_a
            if cfg.electrical_tau_s > 0.0:
                # armature L/R: the current approaches its steady value exponentially
                k = 1.0 - math.exp(-dt / cfg.electrical_tau_s)
                up = self.current_up_a + k * (up - self.current_up_a)
                down = self.current_down_a + k * (down - self.current_down_a)
            v = motor.voltage(m, 0.5 * (up + down), omega)
            duty = max(-max_duty, min(max_duty, v / supply))
        else:
            up = down = 0.0      # driver off: no current flows (the H-bridge is open)
            duty = 0.0
        self.theta_rad = theta % (2.0 * math.pi)
        self.omega_rad_s = omega
        self.alpha_rad_s2 = alpha
        self.torque_n_m = torque
        self.current_up_a, self.current_down_a = up, down
        self.duty = duty

    def _sense(self, dt: float) -> None:
        """The sensor chain after a step: gain and zero error, the RC, the delay history."""
        cfg = self.config
        x_up = cfg.sensor_gain_up * self.current_up_a + cfg.sensor_offset_up_a
        x_down = cfg.sensor_gain_down * self.current_down_a + cfg.sensor_offset_down_a
        if cfg.sensor_filter_hz > 0.0:
            k = 1.0 - math.exp(-2.0 * math.pi * cfg.sensor_filter_hz * dt)
            y_up, y_down = self._sensed
            x_up, x_down = y_up + k * (x_up - y_up), y_down + k * (x_down - y_down)
        self._sensed = (x_up, x_down)
        hist = self._history
        hist.append((self.t, x_up, x_down))
        keep = int(cfg.sensor_delay_s / dt) + 3
        if len(hist) > keep:
            del hist[:len(hist) - keep]

    def sensed_a(self) -> tuple[float, float]:
        """What the sensors present to the ADC now [A]: the chain's output at t - delay."""
        delay = self.config.sensor_delay_s
        hist = self._history
        if delay <= 0.0 or len(hist) < 2:
            return hist[-1][1], hist[-1][2]
        t = hist[-1][0] - delay
        for (ta, ua, da), (tb, ub, db) in zip(hist[-2::-1], hist[::-1]):
            if ta <= t:
                w = (t - ta) / (tb - ta) if tb > ta else 1.0
                return ua + w * (ub - ua), da + w * (db - da)
        return hist[0][1], hist[0][2]

    def _read(self) -> PlantOutput:
        cfg = self.config
        gauss = self._rng.gauss
        sd = cfg.noise_counts
        if cfg.sensor_filter_hz == 0.0 and cfg.sensor_delay_s == 0.0:
            s_up = cfg.sensor_gain_up * self.current_up_a + cfg.sensor_offset_up_a
            s_down = cfg.sensor_gain_down * self.current_down_a + cfg.sensor_offset_down_a
        else:
            s_up, s_down = self.sensed_a()

        def adc(i: float) -> int:
            x = cfg.adc_offset_counts + i / cfg.a_per_count + (gauss(0.0, sd) if sd else 0.0)
            return min(1023, max(0, int(round(x))))

        return PlantOutput(adc(s_up), adc(s_down), self.current_up_a,
                           self.current_down_a, self.duty, self.theta_rad % (2.0 * math.pi))



def wing_events(plant: object) -> dict[str, int]:
    """The control socket's account of a plant's wing (``state``): ``wing_resets`` (numerical
    blow-ups put back at rest) and ``wing_domain_exits`` (entries outside the valid fold
    range); 0 and 0 for a plant without a wing load."""
    wing = getattr(plant, 'wing', None)
    return {'wing_resets': int(wing.resets) if wing is not None else 0,
            'wing_domain_exits': int(wing.domain_exits) if wing is not None else 0}
