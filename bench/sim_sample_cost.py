"""sim_node's per-sample CPU on its paced thread (#13, #27), parts and before/after, in one run.

One sample of sim_node is: the twin's advance to the sample time (``Twin.advance_to``), the
five messages encoded (``conversions.SampleCdr``), five publishes. This times each part with
the thread's own CPU clock (``time.thread_time_ns``: robust to the machine's load, unlike wall
time), paced like the node (one sample per period, ``--rate``, a sleep between: caches as cold
as the node's), over a twin flapping at 2.5 Hz, two variants interleaved in rounds so that both
see the same load:

- ``messages`` (the baseline, kept here only): the five messages built the obvious way, new
  objects per sample, published as messages (rclpy converts each to C and serialises it in
  ``publish``): what sim_node did before #13's second pass;
- ``cdr``: ``conversions.SampleCdr`` (what sim_node runs: one encoder per message type,
  ``batwing_common.cdr``): the five messages serialised once, the changing fields written into
  the bytes, published as bytes;
- ``publish``: the five publishes with one reliable reader per topic in another process (the
  recorder's share of the graph; ``--readers N`` for more), thread CPU and the whole process's
  (the DDS threads' acknowledgement work included).

Prints one JSON object as its last line: per variant and part the mean, p50, p90 [µs] of
thread CPU per sample, ``cdr_<part>_ratio_to_baseline`` (``sample``: the whole sample)
and ``<variant>_sample_cpu_percent_at_rate``.

    source scripts/env.sh && python bench/sim_sample_cost.py [--samples 1500] [--readers 1]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

READER = r'''
import sys, rclpy
from batwing_common.qos import SAMPLES
from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState
from batwing_msgs.msg import MotorCurrents, WingState
rclpy.init(domain_id=int(sys.argv[1]))
node = rclpy.create_node('sim_sample_cost_reader')
subs = [node.create_subscription(T, '/sim_sample_cost/' + n, lambda m: None, SAMPLES, raw=True)
        for _ in range(int(sys.argv[2])) for n, T in (
            ('joint_states', JointState), ('aero_wrench', WrenchStamped), ('tip', PointStamped),
            ('motor_currents', MotorCurrents), ('wing_state', WingState))]
print('ready', flush=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
'''


def baseline_messages():
    """build(sample, stamp_ns, frame, r3, r4): the five messages of a sample built the obvious
    way (new objects, every field set)."""
    import math

    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from sensor_msgs.msg import JointState

    from batwing_msgs.msg import MotorCurrents, WingState
    from batwing_sim.model import JOINT_NAMES
    return lambda s, ns, frame, r3, r4: _build(s, ns, frame, r3, r4, math, Time, JointState,
                                               WrenchStamped, PointStamped, MotorCurrents,
                                               WingState, JOINT_NAMES)


def _build(s, ns, frame, r3, r4, math, Time, JointState, WrenchStamped, PointStamped,
           MotorCurrents, WingState, JOINT_NAMES) -> tuple:
    t = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    lam = s.lagrange.tolist()
    js = JointState()
    js.header.stamp, js.header.frame_id, js.name = t, 'batwing_base', list(JOINT_NAMES)
    js.position, js.velocity = s.q.tolist(), s.qd.tolist()
    js.effort = [lam[0], -r3 * lam[1], lam[1] - r4 * lam[2], lam[2]]
    (fx, fy, fz), (rx, ry, rz) = s.aero_force.tolist(), s.center_of_pressure.tolist()
    wr = WrenchStamped()
    wr.header.stamp, wr.header.frame_id = t, frame
    w = wr.wrench
    w.force.x, w.force.y, w.force.z = fx, fy, fz
    w.torque.x, w.torque.y, w.torque.z = ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx
    tip = PointStamped()
    tip.header.stamp, tip.header.frame_id = t, frame
    tip.point.x, tip.point.y, tip.point.z = s.tip.tolist()
    up, down = float(s.upstroke_current_a), float(s.downstroke_current_a)
    mc = MotorCurrents(source='twin', seq=s.seq % 2**32, device_time_s=float(s.time_s),
                       upstroke_raw_a=up, downstroke_raw_a=down, upstroke_filtered_a=up,
                       downstroke_filtered_a=down,
                       flap_phase_rad=float(s.phase_rad) if s.running else math.nan)
    mc.header.stamp = t
    ws = WingState()
    ws.header.stamp, ws.header.frame_id = t, frame
    ws.time_s = float(s.time_s)
    ws.q, ws.qd, ws.qdd, ws.lagrange = s.q, s.qd, s.qdd, s.lagrange
    ws.constraint_residual, ws.lift_n, ws.drag_n = (float(s.residual), float(s.lift_n),
                                                    float(s.drag_n))
    ws.aero_force, ws.center_of_pressure = s.aero_force, s.center_of_pressure
    ws.membrane_generalized_force, ws.tip = s.membrane_generalized, s.tip
    ws.frequency_hz, ws.upstroke_current_a, ws.downstroke_current_a = (
        float(s.frequency_hz), up, down)
    return js, wr, tip, mc, ws


def stats_us(ns: list[int]) -> dict:
    a = 1e-3 * np.array(ns, dtype=float)
    return {'mean_us': round(float(a.mean()), 2), 'p50_us': round(float(np.median(a)), 2),
            'p90_us': round(float(np.percentile(a, 90)), 2), 'n': int(len(a))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--samples', type=int, default=1500, help='samples per variant')
    ap.add_argument('--rate', type=float, default=500.0, help='pacing [Hz]')
    ap.add_argument('--readers', type=int, default=1, help='readers per topic (0: none)')
    ap.add_argument('--rounds', type=int, default=6)
    args = ap.parse_args()

    import rclpy
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from sensor_msgs.msg import JointState

    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents, WingState
    from batwing_sim import conversions as cv, fast
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin

    domain = int(os.environ.get('BATWING_BENCH_DOMAIN') or os.environ.get('ROS_DOMAIN_ID')
                 or 39)
    fast.warm_up()
    p = load_params(None)
    period_s = 1.0 / args.rate
    period_ns = int(round(1e9 * period_s))
    twins = {'messages': Twin(p), 'cdr': Twin(p)}
    ks = {}
    for v, tw in twins.items():
        tw.command(True, 2.5, 0.0, 0.0)
        for k in range(1, 1001):           # past the start-up transient
            tw.advance_to(k * period_s)
        ks[v] = 1001
    frame = cv.FRAME_ID
    cdr = cv.SampleCdr(p.ratio_3, p.ratio_4, frame)
    build = baseline_messages()

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('sim_sample_cost', context=ctx)
    pubs = [node.create_publisher(T, '/sim_sample_cost/' + n, SAMPLES) for n, T in (
        ('joint_states', JointState), ('aero_wrench', WrenchStamped), ('tip', PointStamped),
        ('motor_currents', MotorCurrents), ('wing_state', WingState))]
    reader = None
    if args.readers:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        reader = subprocess.Popen([sys.executable, '-c', READER, str(domain), str(args.readers)],
                                  stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                                  env=env)
        reader.stdout.readline()
        t_end = time.monotonic() + 30.0
        while any(pb.get_subscription_count() < args.readers for pb in pubs):
            if time.monotonic() > t_end:
                raise SystemExit('the reader process never matched')
            time.sleep(0.05)
        time.sleep(0.5)
    parts = {v: {'advance': [], 'fill': [], 'publish': [], 'sample': [], 'process_publish': []}
             for v in twins}
    per_round = max(1, args.samples // args.rounds)
    clk, pclk = time.thread_time_ns, time.process_time_ns
    try:
        for _ in range(args.rounds):
            for variant in twins:
                out, tw, k = parts[variant], twins[variant], ks[variant]
                for _ in range(per_round):
                    time.sleep(period_s)
                    ns = k * period_ns
                    c0 = clk()
                    s = tw.advance_to(k * period_s)
                    c1 = clk()
                    if variant == 'messages':
                        msgs = build(s, ns, frame, p.ratio_3, p.ratio_4)
                    else:
                        msgs = cdr.fill(s, ns)
                    c2 = clk()
                    pc = pclk()
                    for pb, m in zip(pubs, msgs):
                        pb.publish(m)
                    c3 = clk()
                    out['process_publish'].append(pclk() - pc)
                    out['advance'].append(c1 - c0)
                    out['fill'].append(c2 - c1)
                    out['publish'].append(c3 - c2)
                    out['sample'].append(c3 - c0)
                    k += 1
                ks[variant] = k
    finally:
        if reader is not None:
            reader.kill()
            reader.wait()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    res: dict = {'bench': 'sim_sample_cost', 'rate_hz': args.rate, 'readers_per_topic':
                 args.readers, 'publication_mode': os.environ.get(
                     'RMW_FASTRTPS_PUBLICATION_MODE', 'rmw default'),
                 'load_average_1min': round(os.getloadavg()[0], 2)}
    for variant, out in parts.items():
        res[variant] = {name: stats_us(v) for name, v in out.items()}
    for name in ('advance', 'fill', 'publish', 'sample'):
        res[f'cdr_{name}_ratio_to_baseline'] = round(
            res['cdr'][name]['mean_us'] / res['messages'][name]['mean_us'], 3)
    for v in twins:
        res[f'{v}_sample_cpu_percent_at_rate'] = round(
            100.0 * res[v]['sample']['mean_us'] * 1e-6 * args.rate, 1)
    print(json.dumps(res))
    return 0


if __name__ == '__main__':
    sys.exit(main())
