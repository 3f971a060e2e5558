"""sim_node under load: CPU of its process and publish-period jitter at 500 Hz and 1 kHz.

Starts the installed sim_node (flapping at 2.5 Hz after a 1 s ramp) and, as the baseline in the
same run, a bare rclpy node publishing a JointState from a timer at the same rate (no physics).
For each, over ``--seconds``: CPU = (utime + stime) / wall of the process (/proc); the
publish-period jitter |T_k - 1/rate| of the received /batwing/sim/joint_states measured three
ways: from the header stamps (sim_node stamps the exact sample times, so this shows only gaps),
from the arrival times at this probe (includes the probe's own scheduling: an upper bound), and
as sim_node itself measures it between its publish calls (``publish_jitter_p99_ms`` in its
/diagnostics, per diagnostics period: worst and median window reported). Prints one JSON
object as its last line.

    source scripts/env.sh && python bench/sim_node.py [--seconds 10]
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

BASELINE = r'''
import sys, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from batwing_common.qos import SAMPLES
rate = float(sys.argv[1])
rclpy.init()
n = Node('baseline_publisher')
pub = n.create_publisher(JointState, '/batwing/sim/joint_states', SAMPLES)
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


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def _measure(cmd: list[str], rate: float, seconds: float, warm_s: float,
             command: bool) -> dict:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from batwing_common.qos import COMMANDS, SAMPLES
    from batwing_msgs.msg import FlapCommand

    from diagnostic_msgs.msg import DiagnosticArray

    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    node = Node(f'bench_probe_{proc.pid}')
    stamps: list[float] = []
    arrivals: list[float] = []
    node_jitter: list[float] = []

    def on_js(m):
        arrivals.append(time.monotonic())
        stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)

    def on_diag(m):
        for st in m.status:
            for kv in st.values:
                if kv.key == 'publish_jitter_p99_ms' and measuring[0]:
                    node_jitter.append(float(kv.value))
    measuring = [False]
    node.create_subscription(JointState, '/batwing/sim/joint_states', on_js, SAMPLES)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    pub = node.create_publisher(FlapCommand, '/batwing/flap_command', COMMANDS)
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
    return {
        'arrival_jitter_p50_ms': round(1e3 * float(np.percentile(arr_jit, 50)), 3),
        'arrival_jitter_p99_ms': round(1e3 * float(np.percentile(arr_jit, 99)), 3),
        'node_reported_publish_jitter_p99_ms': max(node_jitter) if node_jitter else None,
        'node_reported_publish_jitter_p99_ms_median_window':
            float(np.median(node_jitter)) if node_jitter else None,
        'cpu_percent_of_one_core': round(100.0 * (c1 - c0) / (w1 - w0), 1),
        'received': len(st), 'expected': int(round(rate * (w1 - w0))),
        'rate_hz': round((len(st) - 1) / (st[-1] - st[0]), 2) if len(st) > 1 else 0.0,
        'stamp_jitter_p50_ms': round(1e3 * float(np.percentile(jit, 50)), 3),
        'stamp_jitter_p99_ms': round(1e3 * float(np.percentile(jit, 99)), 3),
        'stamp_jitter_max_ms': round(1e3 * float(jit.max()), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--warm', type=float, default=3.0)
    ap.add_argument('--rates', type=float, nargs='+', default=[500.0, 1000.0])
    args = ap.parse_args()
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
            out[f'sim_{key}'] = _measure(
                [sim, '--ros-args', '-p', f'publish_rate_hz:={rate}'], rate, args.seconds,
                args.warm, True)
            out[f'baseline_{key}'] = _measure(
                [sys.executable, '-c', BASELINE, str(rate)], rate, args.seconds, 1.0, False)
            s, b = out[f'sim_{key}'], out[f'baseline_{key}']
            out[f'cpu_ratio_sim_over_baseline_{key}'] = round(
                s['cpu_percent_of_one_core'] / max(b['cpu_percent_of_one_core'], 0.1), 2)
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
