#!/usr/bin/env python3
"""sim_node's per-sample CPU on its paced thread (#13), parts and before/after, in one run.

One sample of sim_node is: the twin's advance to the sample time (``Twin.advance_to``), the
five messages filled (``conversions``), five publishes. This times each part with the thread's
own CPU clock (``time.thread_time_ns``: robust to the machine's load, unlike wall time), paced
like the node (one sample per period, ``--rate``, a sleep between: caches as cold as the
node's), over a twin flapping at 2.5 Hz:

- ``fill``: the baseline (the builders with a new ``Time`` per sample, as sim_node did before
  #13's second pass) against ``conversions.SampleMessages`` (reused messages, only the changing
  fields written), interleaved in rounds so that both see the same load;
- ``cdr``: ``conversions.SampleCdr`` (what sim_node runs now): the five messages serialised
  once, the changing fields patched into the bytes, published as bytes (no message
  conversion inside ``publish``);
- ``publish``: the five publishes with one reliable reader per topic in another process (the
  recorder's share of the graph; ``--readers N`` for more), thread CPU and the whole process's
  (the DDS threads' acknowledgement work included);
- ``advance``: the twin: the baseline's RK4 stages built through ``FlapSchedule.shoulder``
  (``BaselineTwin``, the code before this pass) against ``Twin._stages`` (the same arithmetic
  written out once; bit-identical samples).

Prints one JSON object as its last line: per variant and part the mean, p50, p90 [µs] of
thread CPU per sample, ``<variant>_<part>_ratio_to_baseline`` (``sample``: the whole sample)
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


def baseline_fill(cv, s, ns: int, frame: str, r3: float, r4: float, m: tuple) -> tuple:
    """The per-sample message work of sim_node before this pass (node.py's _tick)."""
    stamp = cv.stamp(ns)
    efforts = cv.joint_efforts(s, r3, r4)
    return (cv.joint_state(s, stamp, efforts, m[0]), cv.aero_wrench(s, stamp, frame, m[1]),
            cv.tip_point(s, stamp, frame, m[2]), cv.motor_currents(s, stamp, m[3]),
            cv.wing_state(s, stamp, frame, m[4]))


def baseline_twin_class():
    """Twin with the per-step code sim_node ran before this pass (twin.py's old _step)."""
    from batwing_sim import fast
    from batwing_sim.twin import Twin

    class BaselineTwin(Twin):
        def _step(self, u, ud, ta, tb):
            extra = self.schedule.breakpoints(ta, tb) + self._reversals(ta, tb)
            edges = [ta] + sorted(extra) + [tb]
            for a, b in zip(edges[:-1], edges[1:]):
                h = b - a
                if h <= 1e-12:
                    continue
                st = self._stage
                st[0], st[1], st[2] = self._path(a), self._path(a + 0.5 * h), self._path(b)
                s = float(np.sign(st[1, 1]))
                u, ud = fast.rk4_step(self._pv, u, ud, h, st, s)
            return u, ud
    return BaselineTwin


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
    twins = {'baseline': baseline_twin_class()(p), 'reused': Twin(p), 'cdr': Twin(p)}
    ks = {}
    for v, tw in twins.items():
        tw.command(True, 2.5, 0.0, 0.0)
        for k in range(1, 1001):           # past the start-up transient
            tw.advance_to(k * period_s)
        ks[v] = 1001
    frame = cv.FRAME_ID
    old_msgs = (JointState(), WrenchStamped(), PointStamped(), MotorCurrents(), WingState())
    reused = cv.SampleMessages(p.ratio_3, p.ratio_4, frame)
    cdr = cv.SampleCdr(p.ratio_3, p.ratio_4, frame)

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
                    if variant == 'baseline':
                        msgs = baseline_fill(cv, s, ns, frame, p.ratio_3, p.ratio_4, old_msgs)
                    elif variant == 'reused':
                        msgs = reused.fill(s, ns)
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
    for v in ('reused', 'cdr'):
        for name in ('advance', 'fill', 'publish', 'sample'):
            res[f'{v}_{name}_ratio_to_baseline'] = round(
                res[v][name]['mean_us'] / res['baseline'][name]['mean_us'], 3)
    for v in twins:
        res[f'{v}_sample_cpu_percent_at_rate'] = round(
            100.0 * res[v]['sample']['mean_us'] * 1e-6 * args.rate, 1)
    print(json.dumps(res))
    return 0


if __name__ == '__main__':
    sys.exit(main())
