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
import struct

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
    msg.source = msg.SOURCE_TWIN     # header.frame_id stays empty: currents are not spatial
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


#: the per-sample double fields of each message of a sample, in SampleCdr's value order
_CDR_SLOTS = (
    [f'position[{i}]' for i in range(4)] + [f'velocity[{i}]' for i in range(4)]
    + [f'effort[{i}]' for i in range(4)],
    ['wrench.force.x', 'wrench.force.y', 'wrench.force.z', 'wrench.torque.x',
     'wrench.torque.y', 'wrench.torque.z'],
    ['point.x', 'point.y', 'point.z'],
    ['device_time_s', 'upstroke_raw_a', 'downstroke_raw_a', 'upstroke_filtered_a',
     'downstroke_filtered_a', 'flap_phase_rad'],
    ['time_s'] + [f'{f}[{i}]' for f in ('q', 'qd', 'qdd') for i in range(4)]
    + [f'lagrange[{i}]' for i in range(3)] + ['constraint_residual', 'lift_n', 'drag_n']
    + [f'{f}[{i}]' for f in ('aero_force', 'center_of_pressure', 'membrane_generalized_force',
                             'tip') for i in range(3)]
    + ['frequency_hz', 'upstroke_current_a', 'downstroke_current_a'],
)


def _slot(msg: object, path: str) -> tuple[object, str, int | None]:
    *head, last = path.split('.')
    for name in head:
        msg = getattr(msg, name)
    if last.endswith(']'):
        name, i = last[:-1].split('[')
        return getattr(msg, name), '', int(i)
    return msg, last, None


def _cdr_offset(serialize, msg: object, set_value, fmt: str, sentinel: float | int) -> int:
    """Byte offset of a field in msg's CDR: set it to a sentinel, find the sentinel's bytes."""
    set_value(sentinel)
    data = serialize(msg)
    packed = struct.pack(fmt, sentinel)
    at = data.find(packed)
    if at < 0 or data.find(packed, at + 1) >= 0:
        raise RuntimeError(f'{type(msg).__name__}: field not found once in its CDR ({fmt})')
    return at


def _runs(offsets: list[int]) -> tuple[tuple, ...]:
    """(pack_into, first offset, first value, end value) per run of adjacent doubles."""
    runs, lo = [], 0
    for i in range(1, len(offsets) + 1):
        if i == len(offsets) or offsets[i] != offsets[i - 1] + 8:
            runs.append((struct.Struct(f'<{i - lo}d').pack_into, offsets[lo], lo, i))
            lo = i
    return tuple(runs)


class SampleCdr:
    """The five messages of a sample as serialised CDR, for ``Publisher.publish(bytes)``: the
    bytes ``serialize_message`` gives for :class:`SampleMessages`' messages, patched in place
    per sample instead of converted field by field from Python objects at every publish (rclpy
    converts a message to C and serialises it on each ``publish``: ~25 µs per message on
    sim_node's paced thread, most of its publish cost before any reader is matched).

    The first fill primes the messages with the builders (so every constant field, strings
    included, is theirs), serialises them as templates and finds each per-sample field's byte
    offset by writing a sentinel into it; later fills write the sample's values at those
    offsets. test_sim_conversions checks the bytes against the builders' messages serialised.
    """

    def __init__(self, ratio_3: float, ratio_4: float, frame_id: str = FRAME_ID,
                 serialize=None) -> None:
        if serialize is None:
            from rclpy.serialization import serialize_message as serialize
        self._serialize = serialize
        self.messages = SampleMessages(ratio_3, ratio_4, frame_id)
        self._plans: list | None = None
        self._seq_at = 0

    def fill(self, sample: TwinSample, stamp_ns: int) -> tuple[bytes, ...]:
        """The five serialised messages of ``sample`` stamped ``stamp_ns`` [ns]."""
        if self._plans is None:
            self._prime(sample, stamp_ns)
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        s = sample
        lam0, lam1, lam2 = s.lagrange.tolist()
        r3, r4 = self.messages.ratio_3, self.messages.ratio_4
        fx, fy, fz = s.aero_force.tolist()
        rx, ry, rz = s.center_of_pressure.tolist()
        t_s, up, down = float(s.time_s), float(s.upstroke_current_a), float(s.downstroke_current_a)
        phase = float(s.phase_rad) if s.running else math.nan
        values = (
            (*s.q.tolist(), *s.qd.tolist(), lam0, -r3 * lam1, lam1 - r4 * lam2, lam2),
            (fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx),
            tuple(s.tip.tolist()),
            (t_s, up, down, up, down, phase),
            (t_s, *s.q.tolist(), *s.qd.tolist(), *s.qdd.tolist(), lam0, lam1, lam2,
             float(s.residual), float(s.lift_n), float(s.drag_n), fx, fy, fz, rx, ry, rz,
             *s.membrane_generalized.tolist(), *s.tip.tolist(), float(s.frequency_hz), up, down),
        )
        out = []
        for (buf, stamp_at, runs), vals in zip(self._plans, values):
            _STAMP.pack_into(buf, stamp_at, sec, nsec)
            for pack_into, at, lo, hi in runs:     # one call per run of adjacent doubles
                pack_into(buf, at, *vals[lo:hi])
            out.append(buf)
        _UINT.pack_into(self._plans[3][0], self._seq_at, s.seq % (1 << 32))
        return tuple(bytes(b) for b in out)

    def _prime(self, sample: TwinSample, stamp_ns: int) -> None:
        ser = self._serialize
        msgs = self.messages.fill(sample, stamp_ns)
        t = self.messages.time
        plans = []
        for k, (m, slots) in enumerate(zip(msgs, _CDR_SLOTS)):
            if ser(m)[:2] != b'\x00\x01':
                raise RuntimeError('SampleCdr writes little-endian CDR only')
            sec0, nsec0 = t.sec, t.nanosec

            def set_sec(v: int) -> None:
                t.sec = v
            stamp_at = _cdr_offset(ser, m, set_sec, '<i', 0x3A5B6C7D)
            t.sec = sec0
            doubles = []
            for j, path in enumerate(slots):
                obj, name, i = _slot(m, path)
                old = obj[i] if i is not None else getattr(obj, name)

                def put(v: float, obj=obj, name=name, i=i) -> None:
                    if i is None:
                        setattr(obj, name, v)
                    else:
                        obj[i] = v
                sentinel = -1.2345678901234567e-299 * (j + 3 + 97 * k)
                doubles.append(_cdr_offset(ser, m, put, '<d', sentinel))
                put(old)
            if k == 3:
                old_seq = m.seq
                self._seq_at = _cdr_offset(ser, m, lambda v, m=m: setattr(m, 'seq', v),
                                           '<I', 0xC0FFEE11)
                m.seq = old_seq
            t.sec, t.nanosec = sec0, nsec0
            plans.append((bytearray(ser(m)), stamp_at, _runs(doubles)))
        self._plans = plans


_STAMP = struct.Struct('<iI')
_UINT = struct.Struct('<I')
