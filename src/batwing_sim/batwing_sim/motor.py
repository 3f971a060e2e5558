"""DC motor + 58:1 gearbox: shoulder torque and crank speed to the two motor currents.

The gearbox output (crank, angle theta) drives the shoulder through the linkage with
q1 = -A cos(theta) + q1_mean, so the crank torque is tau_crank = lambda_1 dq1/dtheta (virtual
work) with dq1/dtheta = A sin(theta). Two motors turn in unison at N theta_dot (N = gear_ratio).
When the crank delivers power (tau_crank theta_dot >= 0) the motors supply tau_crank / (N eta);
when the wing drives the crank back they see tau_crank eta / N. The load splits between the two
motors: the motor named for the current stroke (upstroke motor while q1_dot > 0, downstroke motor
while q1_dot < 0) carries ``stroke_share`` of it, the other the rest. Each motor's current is
I = tau_motor / K_t + I_0 sign(theta_dot) (I_0: no-load current while turning).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from batwing_sim.params import MotorParams


@dataclass(frozen=True)
class MotorCurrents:
    """Predicted currents of the two motors [A] and the total motor-shaft torque [N m]."""

    upstroke_a: float
    downstroke_a: float
    motor_torque_n_m: float


def crank_torque(shoulder_torque_n_m: float, dq1_dtheta: float) -> float:
    """Torque the crank must supply [N m] for a shoulder torque and the linkage ratio."""
    return shoulder_torque_n_m * dq1_dtheta


def currents(m: MotorParams, shoulder_torque_n_m: float, dq1_dtheta: float,
             crank_rate_rad_s: float, q1_dot: float) -> MotorCurrents:
    """Currents of the upstroke and downstroke motors (see the module docstring)."""
    tau_c = crank_torque(shoulder_torque_n_m, dq1_dtheta)
    if tau_c * crank_rate_rad_s >= 0.0:
        tau_m = tau_c / (m.gear_ratio * m.efficiency)
    else:
        tau_m = tau_c * m.efficiency / m.gear_ratio
    up_share = m.stroke_share if q1_dot > 0.0 else 1.0 - m.stroke_share
    turning = 0.0 if crank_rate_rad_s == 0.0 else math.copysign(1.0, crank_rate_rad_s)
    i0 = m.no_load_current_a * turning
    k = m.torque_constant_n_m_per_a
    return MotorCurrents(upstroke_a=up_share * tau_m / k + i0,
                         downstroke_a=(1.0 - up_share) * tau_m / k + i0,
                         motor_torque_n_m=tau_m)


def voltage(m: MotorParams, current_a: float, crank_rate_rad_s: float) -> float:
    """Terminal voltage of one motor: R I + K_t N theta_dot [V]."""
    return (m.resistance_ohm * current_a
            + m.torque_constant_n_m_per_a * m.gear_ratio * crank_rate_rad_s)
