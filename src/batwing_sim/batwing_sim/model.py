"""The wing's equations of motion (eq. 3-9): the constrained TMT system, solved at one instant.

Given the joint state (q, qd) and the prescribed shoulder path at that instant
``q1_path = (q1, q1_dot, q1_ddot)`` -- the paper's cosine (eq. 1), the flap schedule, or the
rig's crank angle -- :func:`solve` assembles M_bar = T^T M T, d_EOM, T_cn, d_lambda and solves

    [ M_bar  T_cn^T ] [  qdd    ]   [ d_EOM    ]
    [ T_cn   0      ] [ -lambda ] = [ d_lambda ]

so lambda[0] is the shoulder torque the gearbox supplies to keep q1 on its path [N m]. No
clock is read and nothing here assumes A cos(omega t). Pure numpy; the fast path (reduced to
the single free coordinate q2) lives in :mod:`batwing_sim.fast`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

import numpy as np

from batwing_sim import _generated as gen
from batwing_sim import outputs as ov
from batwing_sim.params import WingParams

JOINT_NAMES = ('shoulder', 'arm', 'elbow', 'wrist')

#: diagonal of the 18x18 TMT mass matrix M, from the parameter vector (eq. 4)
_IDX = {'m': (0, 1, 2), 'I': tuple(range(6, 15))}


@dataclass(frozen=True)
class Solution:
    """Everything the model says about one instant (SI units, base frame unless stated)."""

    q: np.ndarray                 # joint angles q1..q4 [rad]
    qd: np.ndarray                # joint velocities [rad/s]
    qdd: np.ndarray               # joint accelerations [rad/s^2]
    lagrange: np.ndarray          # multipliers (3); [0] = shoulder torque from the gearbox [N m]
    aero_force: np.ndarray        # aerodynamic force f_aero, base frame [N]
    lift_n: float                 # wing-normal aerodynamic force f_nw (>= 0) [N]
    drag_n: float                 # wing-tangential force, positive aft (= -f_tw) [N]
    center_of_pressure: np.ndarray  # CoP rp, base frame [m]
    aero_generalized: np.ndarray  # Q_aero (4) [N m]
    membrane_generalized: np.ndarray  # Q_k (4) [N m]
    membrane_tension_n: float     # total spring force k_w (l_k - l0) c_r [N]
    tip: np.ndarray               # hand-tip position, base frame [m]
    tip_wing: np.ndarray          # hand-tip position r_tw, wing frame [m]
    residual: float               # |c(q)| [rad]
    kinetic_energy_j: float
    potential_energy_j: float     # gravity only [J]


def constraint_jacobian(p: WingParams) -> np.ndarray:
    """T_cn = dc/dq (eq. 5) for c = [q1 - q1_path, q3 - r3 q2, q4 + off - r4 q3]."""
    return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, -p.ratio_3, 1.0, 0.0],
                     [0.0, 0.0, -p.ratio_4, 1.0]])


def constraint(p: WingParams, q: Sequence[float], q1_path: float) -> np.ndarray:
    """c(q) of eq. 1 with the shoulder path value q1_path (MODEL.md fixes the signs)."""
    return np.array([q[0] - q1_path, q[2] - p.ratio_3 * q[1],
                     q[3] + p.q4_offset_rad - p.ratio_4 * q[2]])


def free_direction(p: WingParams) -> np.ndarray:
    """Null space of T_cn: q moves along n = [0, 1, r3, r3 r4] at fixed q1."""
    return np.array([0.0, 1.0, p.ratio_3, p.ratio_3 * p.ratio_4])


def on_manifold(p: WingParams, q2: float, q2_dot: float,
                q1_path: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd) satisfying c = 0 and dc/dt = 0 from the free coordinate q2 and the q1 path."""
    n = free_direction(p)
    q = np.array([q1_path[0], 0.0, 0.0, -p.q4_offset_rad]) + n * q2
    qd = np.array([q1_path[1], 0.0, 0.0, 0.0]) + n * q2_dot
    return q, qd


def mass_and_rhs(p: WingParams, q: Sequence[float], qd: Sequence[float],
                 sign_qd1: float | None = None, pv: np.ndarray | None = None,
                 kernels: Any = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """M_bar (4x4), d_EOM (4), Q_k (4), Q_aero (4) from the generated derivation.

    ``kernels``: the module providing ``eom``/``outputs`` (default the generated numpy code;
    :mod:`batwing_sim.fast` provides the same compiled).
    """
    pv = p.vector() if pv is None else pv
    s = float(np.sign(qd[0])) if sign_qd1 is None else sign_qd1
    out = (kernels or gen).eom(*q, *qd, s, pv)
    M = np.empty((4, 4))
    k = 0
    for i in range(4):
        for j in range(i, 4):
            M[i, j] = M[j, i] = out[k]
            k += 1
    h = np.array(out[10:14])
    Qk = np.array(out[14:18])
    Qa = np.array(out[18:22])
    d_eom = h + Qk + Qa - p.c_v_n_m_s * np.asarray(qd, dtype=float)
    return M, d_eom, Qk, Qa


def tmt_mass_and_rhs(p: WingParams, q: Sequence[float], qd: Sequence[float],
                     sign_qd1: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """M_bar and d_EOM the paper's way: numeric T (18x4), M_bar = T^T M T, d = T^T(f - M g).

    Same equations as :func:`mass_and_rhs`; kept for the cross-check and the benchmark baseline.
    """
    pv = p.vector()
    out = gen.tmt(*q, *qd, pv)
    T = np.array(out[:72]).reshape(18, 4)
    gconv = np.array(out[72:90])
    w = np.array(out[90:99]).reshape(3, 3)
    masses = pv[list(_IDX['m'])]
    inertias = pv[list(_IDX['I'])].reshape(3, 3)
    Mdiag = np.concatenate([np.repeat(masses, 3), inertias.ravel()])
    f = np.zeros(18)
    for i in range(3):
        f[3 * i] = -p.g_m_s2 * masses[i] * math.sin(p.alpha_a_rad)
        f[3 * i + 2] = -p.g_m_s2 * masses[i] * math.cos(p.alpha_a_rad)
    gyro = np.zeros(18)
    if p.gyroscopic:
        for i in range(3):
            gyro[9 + 3 * i: 12 + 3 * i] = np.cross(w[i], inertias[i] * w[i])
    Mbar = T.T @ (Mdiag[:, None] * T)
    s = float(np.sign(qd[0])) if sign_qd1 is None else sign_qd1
    eo = gen.eom(*q, *qd, s, pv)
    Qk, Qa = np.array(eo[14:18]), np.array(eo[18:22])
    d_eom = T.T @ (f - Mdiag * gconv - gyro) + Qk + Qa - p.c_v_n_m_s * np.asarray(qd, float)
    return Mbar, d_eom


def accelerations(p: WingParams, q: Sequence[float], qd: Sequence[float],
                  q1_path: Sequence[float], sign_qd1: float | None = None,
                  baumgarte: tuple[float, float] = (0.0, 0.0), pv: np.ndarray | None = None,
                  kernels: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """qdd (4) and lambda (3) from the full KKT system of eq. 3.

    ``baumgarte = (a, b)`` adds -2 a dc/dt - b^2 c to d_lambda (0, 0: none; the integrators
    project onto the constraints instead, see :mod:`batwing_sim.integrate`).
    """
    M, d_eom, _, _ = mass_and_rhs(p, q, qd, sign_qd1, pv, kernels)
    Tcn = constraint_jacobian(p)
    d_lam = np.array([q1_path[2], 0.0, 0.0])
    if baumgarte != (0.0, 0.0):
        c = constraint(p, q, q1_path[0])
        cd = Tcn @ np.asarray(qd, float) - np.array([q1_path[1], 0.0, 0.0])
        d_lam = d_lam - 2.0 * baumgarte[0] * cd - baumgarte[1] ** 2 * c
    K = np.zeros((7, 7))
    K[:4, :4] = M
    K[:4, 4:] = Tcn.T
    K[4:, :4] = Tcn
    x = np.linalg.solve(K, np.concatenate([d_eom, d_lam]))
    return x[:4], -x[4:]


def solve(p: WingParams, q: Sequence[float], qd: Sequence[float], q1_path: Sequence[float],
          sign_qd1: float | None = None, pv: np.ndarray | None = None,
          kernels: Any = None) -> Solution:
    """Solve eq. 3 at one instant and evaluate every output."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    pv = p.vector() if pv is None else pv
    k = kernels or gen
    s = float(np.sign(qd[0])) if sign_qd1 is None else sign_qd1
    M, d_eom, Qk, Qa = mass_and_rhs(p, q, qd, s, pv, k)
    Tcn = constraint_jacobian(p)
    K = np.zeros((7, 7))
    K[:4, :4] = M
    K[:4, 4:] = Tcn.T
    K[4:, :4] = Tcn
    x = np.linalg.solve(K, np.concatenate([d_eom, [q1_path[2], 0.0, 0.0]]))
    qdd, lam = x[:4], -x[4:]
    o = ov.unpack(k.outputs(*q, *qd, s, pv))
    return Solution(
        q=q, qd=qd, qdd=qdd, lagrange=lam, aero_force=np.array(o.aero_force),
        lift_n=float(o.lift_n), drag_n=float(o.drag_n),
        center_of_pressure=np.array(o.center_of_pressure), aero_generalized=Qa,
        membrane_generalized=Qk, membrane_tension_n=float(o.tension_per_chord * p.c_r_m),
        tip=np.array(o.tip), tip_wing=np.array(o.tip_wing),
        residual=float(np.linalg.norm(constraint(p, q, q1_path[0]))),
        kinetic_energy_j=float(o.kinetic_energy_j),
        potential_energy_j=float(o.potential_energy_j))


def cosine_path(p: WingParams, t: float | np.ndarray) -> tuple:
    """The paper's shoulder path (eq. 1): q1 = A cos(omega t + pi) + q1_mean and derivatives."""
    A, w = p.amplitude_rad, p.omega_rad_s
    c, s = np.cos(w * t), np.sin(w * t)
    return (-A * c + p.q1_mean_rad, A * w * s, A * w * w * c)
