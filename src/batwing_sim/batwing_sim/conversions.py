"""Twin samples <-> ROS messages: the only module besides node.py that imports message types.

Frames: every vector is in the paper's base frame ``batwing_base`` (MODEL.md). The aero wrench's
force is f_aero and its torque is rp x f_aero, the moment about the shoulder (frame origin):
:func:`aero_torque`. JointState efforts are the constraint torques T_cn^T lambda on each joint
(:func:`joint_efforts`): the shoulder's is lambda_1, the torque the gearbox supplies; the
passive joints' are the torques the elastic coupling of eq. 1 applies to hold q3 = 2 q2 and
q4 = 2 q3 - 20 deg. JointState's frame_id is ``batwing_base`` whatever ``frame_id`` the other
messages take.

One encoder per message type, :class:`SampleCdr`: each of the five messages is serialised once
with its constant fields (names, frame_id, source, filter settings), then per sample only the
changing fields are written into those bytes (:mod:`batwing_common.cdr`, the layouts from the
message types' definitions; MotorCurrents' fixed block as :mod:`batwing_common.currents_cdr`
names it, the driver's and analysis' path too), one ``struct`` call per run of adjacent fields,
and published as bytes: rclpy converts no message to C and serialises nothing at ``publish``.
test_sim_conversions checks the bytes field by field against messages built the obvious way.
"""

from __future__ import annotations

import math
from typing import Sequence

from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState

from batwing_common import cdr, currents_cdr
from batwing_msgs.msg import FlapCommand, MotorCurrents, WingState

from batwing_sim.model import JOINT_NAMES
from batwing_sim.twin import TwinSample

FRAME_ID = 'batwing_base'
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')
_XYZ = ('x', 'y', 'z')
#: the twin's MotorCurrents: (filter_cutoff_hz, filter_order, motor_duty): it does not filter
_TWIN_FILTER_DUTY = (0.0, 0, 0.0)


def joint_efforts(lagrange: Sequence[float], ratio_3: float, ratio_4: float
                  ) -> tuple[float, float, float, float]:
    """T_cn^T lambda: the constraint torque on each joint [N m] (model.constraint_jacobian)."""
    lam0, lam1, lam2 = lagrange
    return lam0, -ratio_3 * lam1, lam1 - ratio_4 * lam2, lam2


def aero_torque(force: Sequence[float], center_of_pressure: Sequence[float]
                ) -> tuple[float, float, float]:
    """rp x f_aero: the aerodynamic force's moment about the shoulder (frame origin) [N m]."""
    fx, fy, fz = force
    rx, ry, rz = center_of_pressure
    return ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx


def flap_command(msg: FlapCommand) -> tuple[bool, float, float]:
    """(enable, frequency_hz, ramp_s) of a FlapCommand."""
    return bool(msg.enable), float(msg.frequency_hz), float(msg.ramp_s)


def _wing_state_fields() -> tuple[str, ...]:
    """Every primitive of WingState after the header, in message order."""
    return tuple(it.path for it in cdr.layout(WingState).items
                 if it.kind == 'p' and not it.path.startswith('header.'))


class SampleCdr:
    """The five messages of one twin sample as serialised CDR, for ``Publisher.publish(bytes)``,
    in publishing order: sim/joint_states (JointState), sim/aero_wrench (WrenchStamped),
    sim/tip (PointStamped), sim/motor_currents (MotorCurrents: source twin, the twin does not
    filter: filtered = raw, filter_order 0, motor_duty 0, flap_phase_rad NaN while the wing
    does not run, seq mod 2^32), sim/wing_state (WingState)."""

    def __init__(self, ratio_3: float, ratio_4: float, frame_id: str = FRAME_ID) -> None:
        self.ratio_3, self.ratio_4 = float(ratio_3), float(ratio_4)
        n = len(JOINT_NAMES)
        js = JointState()
        js.header.frame_id = FRAME_ID
        js.name = list(JOINT_NAMES)
        js.position = js.velocity = js.effort = [0.0] * n
        wr, tip, ws = WrenchStamped(), PointStamped(), WingState()
        wr.header.frame_id = tip.header.frame_id = ws.header.frame_id = frame_id
        mc = MotorCurrents()
        mc.source = MotorCurrents.SOURCE_TWIN     # frame_id stays empty: currents are not spatial
        mc.filter_cutoff_hz, mc.filter_order, mc.motor_duty = _TWIN_FILTER_DUTY
        fields = (
            _STAMP + tuple(f'{f}[{i}]' for f in ('position', 'velocity', 'effort')
                           for i in range(n)),
            _STAMP + tuple(f'wrench.{v}.{c}' for v in ('force', 'torque') for c in _XYZ),
            _STAMP + tuple(f'point.{c}' for c in _XYZ),
            _STAMP + currents_cdr.FIXED_FIELDS,
            _STAMP + _wing_state_fields(),
        )
        self._templates = [cdr.Template.of(m) for m in (js, wr, tip, mc, ws)]
        # one plan for the five: (pack_into, buffer, offset, first value, end value) per run
        # of adjacent fields, over the sample's values of the five messages in one tuple
        plan, base = [], 0
        for t, fs in zip(self._templates, fields):
            plan += [(pack_into, t.buffer, at, base + lo, base + hi)
                     for pack_into, at, lo, hi in t.runs(fs)]
            base += len(fs)
        self._plan = tuple(plan)

    def fill(self, sample: TwinSample, stamp_ns: int) -> tuple[bytes, ...]:
        """The five serialised messages of ``sample`` stamped ``stamp_ns`` [ns]."""
        s = sample
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        q, qd, lam = s.q.tolist(), s.qd.tolist(), s.lagrange.tolist()
        f, r, tip = s.aero_force.tolist(), s.center_of_pressure.tolist(), s.tip.tolist()
        t_s, up, down = float(s.time_s), float(s.upstroke_current_a), float(s.downstroke_current_a)
        values = (
            sec, nsec, *q, *qd, *joint_efforts(lam, self.ratio_3, self.ratio_4),
            sec, nsec, *f, *aero_torque(f, r),
            sec, nsec, *tip,
            sec, nsec, s.seq % (1 << 32), t_s, up, down, up, down, *_TWIN_FILTER_DUTY,
            float(s.phase_rad) if s.running else math.nan,
            sec, nsec, t_s, *q, *qd, *s.qdd.tolist(), *lam, float(s.residual), float(s.lift_n),
            float(s.drag_n), *f, *r, *s.membrane_generalized.tolist(), *tip,
            float(s.frequency_hz), up, down,
        )
        for pack_into, buf, at, lo, hi in self._plan:
            pack_into(buf, at, *values[lo:hi])
        tj, tw, tt, tm, ts = self._templates
        return (bytes(tj.buffer), bytes(tw.buffer), bytes(tt.buffer), bytes(tm.buffer),
                bytes(ts.buffer))
