"""sim_node under load: CPU of its process and publish-period jitter at 500 Hz and 1 kHz.

Starts the installed sim_node (flapping at 2.5 Hz after a 1 s ramp) and, as the baseline in the
same run, a bare rclpy node publishing a JointState from a timer at the same rate (no physics).
For each, over ``--seconds``: CPU = (utime + stime) / wall of the process (/proc); the
publish-period jitter |T_k - 1/rate| of the received /batwing/sim/joint_states measured three
ways: from the header stamps (sim_node stamps the exact sample times, so this shows only gaps),
from the arrival times at this probe (includes the probe's own scheduling: an upper bound), and
as sim_node itself measures it between its publish calls (``publish_jitter_p99_ms`` in its
/diagnostics, per diagnostics period: worst and median window reported), and the delay of each
sample's publishing after its sample time (``publish_delay_p99_ms``: wake-up delay plus the
tick's work; the period jitter saturates near one period once late wake-ups are caught up
with back-to-back samples, the delay does not). Prints one JSON object as its last line.

The machine's floor, same run, just before each sim_node measurement: a bare Python loop (no
ROS, no physics) paced like sim_node's publisher thread (``time.sleep`` to each sample time,
due samples at once after a late wake-up), its period jitter measured the way sim_node measures
its own (p99 per 1 s window: worst and median window) and its wake-up delay after each sample
time (the same per-window p99s); once more while sim_node is measured (``floor_during_sim_*``:
the same loop under the same load, the probe and sim_node included). On this 2-core VM the
floor's p99 is 5-60 ms;
``node_over_floor_*`` gives sim_node's figures next to it. ``--compare-gc`` also measures
sim_node with ``BATWING_GC=default`` (the collector untouched; see batwing_common.node_main).

    source scripts/env.sh && python bench/sim_node.py [--seconds 10] [--compare-gc]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from _floor import collect_sleep_loop, start_sleep_loop
from batwing_common.topics import FLAP_COMMAND, SIM_JOINT_STATES, full
from batwing_common.stamps import stamp_s

BASELINE = r'''
import sys, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from batwing_common.qos import SAMPLES
from batwing_common.topics import SIM_JOINT_STATES, full
rate = float(sys.argv[1])
rclpy.init()
n = Node('baseline_publisher')
pub = n.create_publisher(JointState, full(SIM_JOINT_STATES), SAMPLES)
def tick():
    m = JointState(); m.header.stamp = n.get_clock().now().to_msg()
    m.name = ['shoulder', 'arm', 'elbow', 'wrist']; m.position = [0.0] * 4
    m.velocity = [0.0] * 4; m.effort = [0.0] * 4
    pub.publish(m)
n.create_timer(1.0 / rate, tick)
try:
    rclpy.spin(n)
except BaseException:
    pass
'''

def _window_p99s(walls_s: np.ndarray, period_s: float,
                 delays_s: np.ndarray) -> tuple[list[float], list[float]]:
    # p99 of |T - period| and of the delay after the sample time per 1 s window, the way
    # sim_node reports them in /diagnostics [ms]
    jits, dels = [], []
    start = 0
    for i in range(1, len(walls_s)):
        if walls_s[i] - walls_s[start] >= 1.0 or i == len(walls_s) - 1:
            jit = sorted(abs(d - period_s) for d in np.diff(walls_s[start:i + 1]))
            dl = sorted(delays_s[start + 1:i + 1])
            if jit:
                jits.append(1e3 * jit[int(0.99 * (len(jit) - 1))])
                dels.append(1e3 * dl[int(0.99 * (len(dl) - 1))])
            start = i
    return jits, dels


def floor(rate: float, seconds: float, proc: subprocess.Popen | None = None) -> dict:
    # Run the floor loop (or collect one started with start_sleep_loop) and summarise it
    r = collect_sleep_loop(proc or start_sleep_loop(rate, seconds), seconds)
    late = 1e-6 * np.array(r['late_ns'])
    walls = 1e-9 * np.array(r['wall_ns'])
    jit = np.abs(np.diff(walls) - 1.0 / rate)
    win, dwin = _window_p99s(walls, 1.0 / rate, 1e-3 * late)
    return {
        'period_jitter_p99_ms_worst_window': round(max(win), 3),
        'period_jitter_p99_ms_median_window': round(float(np.median(win)), 3),
        'wake_delay_p99_ms_worst_window': round(max(dwin), 3),
        'wake_delay_p99_ms_median_window': round(float(np.median(dwin)), 3),
        'period_jitter_p99_ms': round(1e3 * float(np.percentile(jit, 99)), 3),
        'wake_delay_p50_ms': round(float(np.percentile(late, 50)), 3),
        'wake_delay_p99_ms': round(float(np.percentile(late, 99)), 3),
        'wake_delay_max_ms': round(float(late.max()), 3),
        'cpu_percent_of_one_core': round(100.0 * r['cpu_s'] / r['wall_s'], 1),
        'samples': len(late),
    }


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def _measure(cmd: list[str], rate: float, seconds: float, warm_s: float,
             command: bool, env: dict | None = None, with_floor: bool = False) -> dict:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from batwing_common.qos import COMMANDS, SAMPLES
    from batwing_msgs.msg import FlapCommand

    from diagnostic_msgs.msg import DiagnosticArray

    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    node = Node(f'bench_probe_{proc.pid}')
    stamps: list[float] = []
    arrivals: list[float] = []
    node_jitter: list[float] = []
    node_delay: list[float] = []

    def on_js(m):
        arrivals.append(time.monotonic())
        stamps.append(stamp_s(m.header.stamp))

    def on_diag(m):
        for st in m.status:
            for kv in st.values:
                if kv.key == 'publish_jitter_p99_ms' and measuring[0]:
                    node_jitter.append(float(kv.value))
                if kv.key == 'publish_delay_p99_ms' and measuring[0]:
                    node_delay.append(float(kv.value))
    measuring = [False]
    node.create_subscription(JointState, full(SIM_JOINT_STATES), on_js, SAMPLES)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    pub = node.create_publisher(FlapCommand, full(FLAP_COMMAND), COMMANDS)
    try:
        deadline = time.monotonic() + 30.0
        while not stamps:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f'no messages from {cmd[0]}: {proc.stderr.read()[-2000:]}')
        if command:
            m = FlapCommand()
            m.enable, m.frequency_hz, m.ramp_s = True, 2.5, 1.0
            pub.publish(m)
        end_warm = time.monotonic() + warm_s
        while time.monotonic() < end_warm:
            rclpy.spin_once(node, timeout_sec=0.01)
        stamps.clear()
        arrivals.clear()
        measuring[0] = True
        floor_proc = start_sleep_loop(rate, seconds) if with_floor else None
        c0, w0 = _cpu_s(proc.pid), time.monotonic()
        while time.monotonic() < w0 + seconds:
            rclpy.spin_once(node, timeout_sec=0.01)
        c1, w1 = _cpu_s(proc.pid), time.monotonic()
    finally:
        proc.send_signal(2)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
        node.destroy_node()
    st = np.array(stamps)
    d = np.diff(st)
    jit = np.abs(d - 1.0 / rate)
    arr_jit = np.abs(np.diff(np.array(arrivals)) - 1.0 / rate)
    out = {
        'arrival_jitter_p50_ms': round(1e3 * float(np.percentile(arr_jit, 50)), 3),
        'arrival_jitter_p99_ms': round(1e3 * float(np.percentile(arr_jit, 99)), 3),
        'node_reported_publish_jitter_p99_ms': max(node_jitter) if node_jitter else None,
        'node_reported_publish_jitter_p99_ms_median_window':
            float(np.median(node_jitter)) if node_jitter else None,
        'node_reported_publish_delay_p99_ms': max(node_delay) if node_delay else None,
        'node_reported_publish_delay_p99_ms_median_window':
            float(np.median(node_delay)) if node_delay else None,
        'cpu_percent_of_one_core': round(100.0 * (c1 - c0) / (w1 - w0), 1),
        'received': len(st), 'expected': int(round(rate * (w1 - w0))),
        'rate_hz': round((len(st) - 1) / (st[-1] - st[0]), 2) if len(st) > 1 else 0.0,
        'stamp_jitter_p50_ms': round(1e3 * float(np.percentile(jit, 50)), 3),
        'stamp_jitter_p99_ms': round(1e3 * float(np.percentile(jit, 99)), 3),
        'stamp_jitter_max_ms': round(1e3 * float(jit.max()), 3),
    }
    if floor_proc is not None:
        out['floor_during'] = floor(rate, seconds, floor_proc)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--warm', type=float, default=3.0)
    ap.add_argument('--rates', type=float, nargs='+', default=[500.0, 1000.0])
    ap.add_argument('--compare-gc', action='store_true',
                    help='also run sim_node with BATWING_GC=default (collector untouched)')
    args = ap.parse_args()
    if os.environ.get('BATWING_BENCH_DOMAIN'):
        os.environ['ROS_DOMAIN_ID'] = os.environ['BATWING_BENCH_DOMAIN']
    os.environ.setdefault('ROS_DOMAIN_ID', '12')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    sim = shutil.which('sim_node') or os.path.join(
        os.environ.get('BATWING_ROOT', '.'), 'install/batwing_sim/lib/batwing_sim/sim_node')
    import rclpy
    rclpy.init()
    out = {'bench': 'sim_node', 'seconds': args.seconds,
           'ros_domain_id': os.environ['ROS_DOMAIN_ID']}
    try:
        for rate in args.rates:
            key = f'{int(rate)}hz'
            sim_cmd = [sim, '--ros-args', '-r', '__ns:=/batwing', '-p', f'publish_rate_hz:={rate}']
            out[f'floor_{key}'] = fl = floor(rate, args.seconds)
            out[f'sim_{key}'] = _measure(sim_cmd, rate, args.seconds, args.warm, True,
                                         dict(os.environ, BATWING_GC='freeze'), True)
            fd = out[f'sim_{key}'].pop('floor_during')
            out[f'floor_during_sim_{key}'] = fd
            if args.compare_gc:
                out[f'sim_gc_default_{key}'] = _measure(
                    sim_cmd, rate, args.seconds, args.warm, True,
                    dict(os.environ, BATWING_GC='default'))
            out[f'baseline_{key}'] = _measure(
                [sys.executable, '-c', BASELINE, str(rate)], rate, args.seconds, 1.0, False)
            s, b = out[f'sim_{key}'], out[f'baseline_{key}']
            out[f'cpu_ratio_sim_over_baseline_{key}'] = round(
                s['cpu_percent_of_one_core'] / max(b['cpu_percent_of_one_core'], 0.1), 2)
            nm = s['node_reported_publish_jitter_p99_ms_median_window']
            dm = s['node_reported_publish_delay_p99_ms_median_window']
            out[f'node_over_floor_{key}'] = {
                'period_jitter_p99_ms_worst_window': {
                    'node': s['node_reported_publish_jitter_p99_ms'],
                    'floor': fl['period_jitter_p99_ms_worst_window']},
                'period_jitter_p99_ms_median_window': {
                    'node': nm, 'floor': fl['period_jitter_p99_ms_median_window']},
                'delay_p99_ms_worst_window': {
                    'node': s['node_reported_publish_delay_p99_ms'],
                    'floor': fl['wake_delay_p99_ms_worst_window']},
                'delay_p99_ms_median_window': {
                    'node': dm, 'floor': fl['wake_delay_p99_ms_median_window'],
                    'floor_during': fd['wake_delay_p99_ms_median_window']},
                'delay_p99_ms_worst_window_floor_during': fd['wake_delay_p99_ms_worst_window'],
            }
    finally:
        rclpy.try_shutdown()
    s500 = out.get('sim_500hz')
    if s500:
        out['meets_cpu_target_500hz'] = bool(s500['cpu_percent_of_one_core'] < 30.0)
    sims = [v for k, v in out.items() if k.startswith('sim_') and isinstance(v, dict)]
    out['meets_jitter_target_node_reported'] = all(
        (v['node_reported_publish_jitter_p99_ms'] or 1e9) < 2.0 for v in sims)
    out['meets_jitter_target_arrival'] = all(v['arrival_jitter_p99_ms'] < 2.0 for v in sims)
    out['load_average_1min'] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == '__main__':
    main()
