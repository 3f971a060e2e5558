"""Twin samples <-> ROS messages: the only module besides node.py that imports message types.

Frames: every vector is in the paper's base frame ``batwing_base`` (MODEL.md). The aero wrench's
force is f_aero and its torque is rp x f_aero, the moment about the shoulder (frame origin).
JointState efforts are the constraint torques T_cn^T lambda on each joint: the shoulder's is
lambda_1, the torque the gearbox supplies; the passive joints' are the torques the elastic
coupling of eq. 1 applies to hold q3 = 2 q2 and q4 = 2 q3 - 20 deg.
"""

from __future__ import annotations

from array import array
import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState

from batwing_msgs.msg import FlapCommand, MotorCurrents, WingState

from batwing_sim.model import JOINT_NAMES
from batwing_sim.twin import TwinSample

FRAME_ID = 'batwing_base'
# Every builder takes an optional message to fill: the node reuses one per topic (no per-sample
# allocation; rclpy serialises at publish time).


def stamp(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def joint_efforts(sample: TwinSample, ratio_3: float, ratio_4: float) -> list[float]:
    """T_cn^T lambda: the constraint torque on each joint [N m]."""
    lam = sample.lagrange
    return [float(lam[0]), float(-ratio_3 * lam[1]), float(lam[1] - ratio_4 * lam[2]),
            float(lam[2])]


def joint_state(sample: TwinSample, t: Time, efforts: list[float],
                msg: JointState | None = None) -> JointState:
    msg = JointState() if msg is None else msg
    msg.header.stamp = t
    msg.header.frame_id = FRAME_ID
    msg.name = list(JOINT_NAMES)
    msg.position = [float(v) for v in sample.q]
    msg.velocity = [float(v) for v in sample.qd]
    msg.effort = efforts
    return msg


def aero_wrench(sample: TwinSample, t: Time, frame_id: str = FRAME_ID,
                msg: WrenchStamped | None = None) -> WrenchStamped:
    msg = WrenchStamped() if msg is None else msg
    msg.header.stamp = t
    msg.header.frame_id = frame_id
    f = sample.aero_force
    r = sample.center_of_pressure
    m = (r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0])
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in f)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in m)
    return msg


def tip_point(sample: TwinSample, t: Time, frame_id: str = FRAME_ID,
              msg: PointStamped | None = None) -> PointStamped:
    msg = PointStamped() if msg is None else msg
    msg.header.stamp = t
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in sample.tip)
    return msg


def motor_currents(sample: TwinSample, t: Time, msg: MotorCurrents | None = None) -> MotorCurrents:
    """Predicted currents; the twin does not filter (filtered = raw, filter_order 0)."""
    msg = MotorCurrents() if msg is None else msg
    msg.header.stamp = t
    msg.header.frame_id = 'twin'
    msg.seq = sample.seq % (1 << 32)
    msg.device_time_s = float(sample.time_s)
    msg.upstroke_raw_a = float(sample.upstroke_current_a)
    msg.downstroke_raw_a = float(sample.downstroke_current_a)
    msg.upstroke_filtered_a = msg.upstroke_raw_a
    msg.downstroke_filtered_a = msg.downstroke_raw_a
    msg.filter_cutoff_hz = 0.0
    msg.filter_order = 0
    msg.motor_duty = 0.0
    msg.flap_phase_rad = float(sample.phase_rad) if sample.running else math.nan
    return msg


def wing_state(sample: TwinSample, t: Time, frame_id: str = FRAME_ID,
               msg: WingState | None = None) -> WingState:
    msg = WingState() if msg is None else msg
    msg.header.stamp = t
    msg.header.frame_id = frame_id
    msg.time_s = float(sample.time_s)
    msg.q = [float(v) for v in sample.q]
    msg.qd = [float(v) for v in sample.qd]
    msg.qdd = [float(v) for v in sample.qdd]
    msg.lagrange = [float(v) for v in sample.lagrange]
    msg.constraint_residual = float(sample.residual)
    msg.lift_n = float(sample.lift_n)
    msg.drag_n = float(sample.drag_n)
    msg.aero_force = [float(v) for v in sample.aero_force]
    msg.center_of_pressure = [float(v) for v in sample.center_of_pressure]
    msg.membrane_generalized_force = [float(v) for v in sample.membrane_generalized]
    msg.tip = [float(v) for v in sample.tip]
    msg.frequency_hz = float(sample.frequency_hz)
    msg.upstroke_current_a = float(sample.upstroke_current_a)
    msg.downstroke_current_a = float(sample.downstroke_current_a)
    return msg


def flap_command(msg: FlapCommand) -> tuple[bool, float, float]:
    """(enable, frequency_hz, ramp_s) of a FlapCommand."""
    return bool(msg.enable), float(msg.frequency_hz), float(msg.ramp_s)


class SampleMessages:
    """The five messages of one twin sample, reused from sample to sample (sim_node's paced
    thread): :meth:`fill` gives what the builders above give for (sample, stamp), in fewer
    steps. The first fill runs the builders (so every field they set, constant or not, is
    theirs); later fills write only the fields that change from sample to sample, in place:
    one ``Time`` shared by the five headers, the fixed-size arrays copied into the message's
    own numpy arrays, the JointState sequences as ``array('d')``. No per-sample ``Time`` or
    list allocation. test_sim_conversions checks the bytes against the builders'.
    """

    __slots__ = ('frame_id', 'ratio_3', 'ratio_4', 'time', 'joints', 'wrench', 'tip', 'currents',
                 'state', '_primed')

    def __init__(self, ratio_3: float, ratio_4: float, frame_id: str = FRAME_ID) -> None:
        self.frame_id = frame_id
        self.ratio_3, self.ratio_4 = float(ratio_3), float(ratio_4)
        self.time = Time()
        self.joints, self.wrench, self.tip = JointState(), WrenchStamped(), PointStamped()
        self.currents, self.state = MotorCurrents(), WingState()
        self._primed = False

    def fill(self, sample: TwinSample, stamp_ns: int
             ) -> tuple[JointState, WrenchStamped, PointStamped, MotorCurrents, WingState]:
        """The messages of ``sample`` stamped ``stamp_ns`` [ns], in publishing order."""
        t = self.time
        t.sec, t.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        if not self._primed:
            self._prime(sample)
        else:
            self._update(sample)
        return self.joints, self.wrench, self.tip, self.currents, self.state

    def _prime(self, s: TwinSample) -> None:
        t, fr = self.time, self.frame_id
        joint_state(s, t, joint_efforts(s, self.ratio_3, self.ratio_4), self.joints)
        aero_wrench(s, t, fr, self.wrench)
        tip_point(s, t, fr, self.tip)
        motor_currents(s, t, self.currents)
        wing_state(s, t, fr, self.state)
        for m in (self.joints, self.wrench, self.tip, self.currents, self.state):
            m.header.stamp = t     # one Time object for all five: set once per sample
        self._primed = True

    def _update(self, s: TwinSample) -> None:
        q, qd, lam = s.q, s.qd, s.lagrange
        js = self.joints
        js.position = array('d', q.tobytes())
        js.velocity = array('d', qd.tobytes())
        lam0, lam1, lam2 = lam.tolist()
        js.effort = array('d', (lam0, -self.ratio_3 * lam1, lam1 - self.ratio_4 * lam2, lam2))
        fx, fy, fz = s.aero_force.tolist()
        rx, ry, rz = s.center_of_pressure.tolist()
        w = self.wrench.wrench
        f, tq = w.force, w.torque
        f.x, f.y, f.z = fx, fy, fz
        tq.x, tq.y, tq.z = ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx
        p = self.tip.point
        p.x, p.y, p.z = s.tip.tolist()
        up, down = float(s.upstroke_current_a), float(s.downstroke_current_a)
        mc = self.currents
        mc.seq = s.seq % (1 << 32)
        mc.device_time_s = float(s.time_s)
        mc.upstroke_raw_a = mc.upstroke_filtered_a = up
        mc.downstroke_raw_a = mc.downstroke_filtered_a = down
        mc.flap_phase_rad = float(s.phase_rad) if s.running else math.nan
        ws = self.state
        ws.time_s = mc.device_time_s
        ws.q[:] = q
        ws.qd[:] = qd
        ws.qdd[:] = s.qdd
        ws.lagrange[:] = lam
        ws.constraint_residual = float(s.residual)
        ws.lift_n = float(s.lift_n)
        ws.drag_n = float(s.drag_n)
        ws.aero_force[:] = s.aero_force
        ws.center_of_pressure[:] = s.center_of_pressure
        ws.membrane_generalized_force[:] = s.membrane_generalized
        ws.tip[:] = s.tip
        ws.frequency_hz = float(s.frequency_hz)
        ws.upstroke_current_a = up
        ws.downstroke_current_a = down
