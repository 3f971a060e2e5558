"""conversions.SampleCdr (the bytes sim_node publishes) against the five messages built the
obvious way from the same twin sample, field by field: over a run from rest (idle samples,
phase NaN) through a flap command, ramp and steady flapping, and over random samples with edge
values (NaN, infinities, -0.0, subnormals, seq past 2^32, stamps at both ends, frames of every
length). The joint efforts and the aero torque (computed once, in conversions) also against
independent computations
(T_cn^T lambda from model.constraint_jacobian, numpy's cross product).

(Compared after deserialising, floats as their bits: CDR's alignment padding is whatever the
serialiser's buffer held, so two serialisations of one message may differ there.)
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message  # noqa: E402

from batwing_sim import conversions as cv  # noqa: E402
from batwing_sim.model import constraint_jacobian, JOINT_NAMES  # noqa: E402
from batwing_sim.params import load_params  # noqa: E402
from batwing_sim.twin import Twin, TwinSample  # noqa: E402
from batwing_testing import message_bits  # noqa: E402


def _obvious(s: TwinSample, ns: int, frame: str, p) -> tuple:
    """The five messages of a sample, each field set from the sample the plain way."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from sensor_msgs.msg import JointState

    from batwing_msgs.msg import MotorCurrents, WingState
    t = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    js = JointState()
    js.header.stamp, js.header.frame_id = t, 'batwing_base'
    js.name = list(JOINT_NAMES)
    js.position, js.velocity = list(s.q), list(s.qd)
    lam = s.lagrange          # T_cn^T lambda, written out (edge values: no 0 * inf terms)
    js.effort = [lam[0], -p.ratio_3 * lam[1], lam[1] - p.ratio_4 * lam[2], lam[2]]
    wr = WrenchStamped()
    wr.header.stamp, wr.header.frame_id = t, frame
    f, r = s.aero_force, s.center_of_pressure
    wr.wrench.force.x, wr.wrench.force.y, wr.wrench.force.z = f
    m = np.cross(r, f)
    wr.wrench.torque.x, wr.wrench.torque.y, wr.wrench.torque.z = m
    tip = PointStamped()
    tip.header.stamp, tip.header.frame_id = t, frame
    tip.point.x, tip.point.y, tip.point.z = s.tip
    mc = MotorCurrents()
    mc.header.stamp = t
    mc.source = 'twin'
    mc.seq = s.seq % 2**32
    mc.device_time_s = s.time_s
    mc.upstroke_raw_a = mc.upstroke_filtered_a = s.upstroke_current_a
    mc.downstroke_raw_a = mc.downstroke_filtered_a = s.downstroke_current_a
    mc.flap_phase_rad = s.phase_rad if s.running else math.nan
    ws = WingState()
    ws.header.stamp, ws.header.frame_id = t, frame
    ws.time_s = s.time_s
    ws.q, ws.qd, ws.qdd, ws.lagrange = s.q, s.qd, s.qdd, s.lagrange
    ws.constraint_residual, ws.lift_n, ws.drag_n = s.residual, s.lift_n, s.drag_n
    ws.aero_force, ws.center_of_pressure = s.aero_force, s.center_of_pressure
    ws.membrane_generalized_force, ws.tip = s.membrane_generalized, s.tip
    ws.frequency_hz = s.frequency_hz
    ws.upstroke_current_a, ws.downstroke_current_a = s.upstroke_current_a, \
        s.downstroke_current_a
    return js, wr, tip, mc, ws


def _assert_same(mine: tuple, ref: tuple, where) -> None:
    assert all(isinstance(b, bytes) for b in mine)
    got = [message_bits(deserialize_message(b, type(m))) for b, m in zip(mine, ref)]
    assert got == [message_bits(m) for m in ref], where


def test_the_bytes_are_the_obvious_messages_over_a_run():
    p = load_params(None)
    tw = Twin(p, dt_s=0.0025)
    frame = 'wing_frame_x'
    enc = cv.SampleCdr(p.ratio_3, p.ratio_4, frame)
    origin_ns = 1_765_000_000_987_654_321
    running = 0
    for k in range(1, 1201):
        if k == 200:
            tw.command(True, 3.0, 0.5, tw.time_s)
        s = tw.advance_to(k * 0.002)
        ns = origin_ns + k * 2_000_000
        _assert_same(enc.fill(s, ns), _obvious(s, ns, frame, p), k)
        running += s.running
    assert 0 < running < 1200         # idle samples (phase NaN) and flapping ones were compared


EDGES = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, -1.7976931348623157e308, 1e-300,
         -3.5]


def _value(rng: random.Random) -> float:
    return rng.choice(EDGES) if rng.random() < 0.25 else rng.uniform(-50.0, 50.0)


def _random_sample(rng: random.Random) -> TwinSample:
    def vec(n: int) -> np.ndarray:
        return np.array([_value(rng) for _ in range(n)])
    return TwinSample(
        seq=rng.choice([0, 1, 2**32 - 1, 2**32, 2**32 + 7, 2**40 + 5, rng.randint(0, 2**50)]),
        time_s=_value(rng), q=vec(4), qd=vec(4), qdd=vec(4), lagrange=vec(3),
        aero_force=vec(3), lift_n=_value(rng), drag_n=_value(rng), center_of_pressure=vec(3),
        membrane_generalized=vec(3), membrane_tension_n=_value(rng), tip=vec(3),
        residual=_value(rng), frequency_hz=_value(rng), phase_rad=_value(rng),
        running=rng.random() < 0.5, upstroke_current_a=_value(rng),
        downstroke_current_a=_value(rng))


@pytest.mark.parametrize('frame', ['', 'a', 'abc', 'batwing_base', 'w\u00e9ng_7'])
def test_the_bytes_are_the_obvious_messages_for_random_and_edge_samples(frame: str):
    rng = random.Random(hash(frame) % 1000)
    p = load_params(None)
    enc = cv.SampleCdr(p.ratio_3, p.ratio_4, frame)
    stamps = [0, 1, 999_999_999, 10**9, (2**31 - 1) * 10**9 + 999_999_999]
    with np.errstate(all='ignore'):             # inf * 0 in the reference's products
        for k in range(300):
            s = _random_sample(rng)
            ns = stamps[k] if k < len(stamps) else rng.randint(0, (2**31 - 1) * 10**9)
            _assert_same(enc.fill(s, ns), _obvious(s, ns, frame, p), (frame, k, s))


def test_efforts_and_aero_torque_against_independent_computations():
    rng = np.random.default_rng(4)
    p = load_params(None)
    jac = constraint_jacobian(p)
    for _ in range(200):
        lam, f, r = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(cv.joint_efforts(lam, p.ratio_3, p.ratio_4), jac.T @ lam,
                                   rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(cv.aero_torque(f, r), np.cross(r, f), rtol=0, atol=1e-15)
