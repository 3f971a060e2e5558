#!/usr/bin/env python3
"""Recorder throughput: messages/s that recorder_node writes to its bag without loss.

A publisher process sends batwing_msgs/MotorCurrents (pre-serialized, reliable, as driver_node
does) on /batwing/bench/motor_currents at each rate for a few seconds; recorder_node (installed
executable, own process) records it; the bag is then counted with rosbags. Baseline measured in
the same run: an rclpy SingleThreadedExecutor subscriber (raw) counting the same stream, which is
what a recorder built on callbacks would get.

Usage: python bench/recorder_throughput.py [--rates 5000,10000,15000] [--seconds 4]
Prints one JSON object as its last line.
Needs `source scripts/env.sh` (installed workspace); ROS_DOMAIN_ID defaults to 58.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
from batwing_common.topics import full

PUBLISHER = r'''
import sys, time
import rclpy
from rclpy.node import Node
from batwing_msgs.msg import MotorCurrents
from rclpy.serialization import serialize_message
from rclpy.qos import QoSProfile, ReliabilityPolicy
rate, seconds, topic = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
rclpy.init()
node = Node('bench_publisher')
# reliable with a deep history: a burst after the publisher itself was descheduled must not be
# lost on the publisher's side (that would not measure the recorder)
pub = node.create_publisher(MotorCurrents, topic,
                            QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + 20.0
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(0.5)
n = int(rate * seconds)
msg = MotorCurrents()
t0 = time.monotonic()
i = 0
while i < n:  # paced in 1 ms bursts (sleeping in between, no busy wait)
    due = min(n, int((time.monotonic() - t0) * rate) + 1)
    while i < due:
        msg.seq = i
        pub.publish(serialize_message(msg))
        i += 1
    time.sleep(0.001)
elapsed = time.monotonic() - t0
print(f'SENT {n} {elapsed:.3f}', flush=True)
time.sleep(1.0)
node.destroy_node()
rclpy.shutdown()
'''

BASELINE = r'''
import sys, time, threading
import rclpy
from rclpy.node import Node
from rclpy.executors import SingleThreadedExecutor
from batwing_msgs.msg import MotorCurrents
from batwing_common.qos import SAMPLES
topic, run_s = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = Node('bench_baseline')
count = [0]
node.create_subscription(MotorCurrents, topic, lambda m: count.__setitem__(0, count[0] + 1),
                         SAMPLES, raw=True)
ex = SingleThreadedExecutor(); ex.add_node(node)
end = time.monotonic() + run_s
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
print(f'GOT {count[0]}', flush=True)
'''


def count_bag(bag: Path, topic: str) -> int:
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return sum(1 for _ in reader.messages(connections=conns))


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_recorder(rate: float, seconds: float, topic: str, tmp: Path, env: dict) -> dict:
    bag = tmp / f'bag_{int(rate)}'
    exe = (Path(os.environ['BATWING_ROOT']) / 'install/batwing_bringup/lib/batwing_bringup'
           / 'recorder_node')
    rec = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/batwing', '-p', f'output:={bag}',
                            '-p', f'topics:=[{topic}]', '-p', 'graph_scan_period_s:=0.1'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub = subprocess.run([sys.executable, '-c', PUBLISHER, str(rate), str(seconds), topic],
                         env=env, capture_output=True, text=True, timeout=seconds + 60)
    cpu_s = _cpu_seconds(rec.pid)
    rec.send_signal(signal.SIGINT)
    out, _ = rec.communicate(timeout=30)
    sent_line = [ln for ln in pub.stdout.splitlines() if ln.startswith('SENT')]
    if not sent_line or rec.returncode != 0:
        raise RuntimeError(f'bench failed: rc={rec.returncode}\n{out}\n{pub.stdout}{pub.stderr}')
    _, n, elapsed = sent_line[0].split()
    n, elapsed = int(n), float(elapsed)
    got = count_bag(bag, topic)
    return {'rate_hz': rate, 'sent': n, 'recorded': got, 'lost': n - got,
            'achieved_send_rate_hz': round(n / elapsed, 1),
            'recorder_cpu_s': round(cpu_s, 2),
            'recorder_cpu_us_per_msg': round(cpu_s / max(got, 1) * 1e6, 1)}


def run_baseline(rate: float, seconds: float, topic: str, env: dict) -> dict:
    base = subprocess.Popen([sys.executable, '-c', BASELINE, topic, str(seconds + 6)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub = subprocess.run([sys.executable, '-c', PUBLISHER, str(rate), str(seconds), topic],
                         env=env, capture_output=True, text=True, timeout=seconds + 60)
    out, _ = base.communicate(timeout=60)
    got = int([ln for ln in out.splitlines() if ln.startswith('GOT')][0].split()[1])
    n = int([ln for ln in pub.stdout.splitlines() if ln.startswith('SENT')][0].split()[1])
    return {'rate_hz': rate, 'sent': n, 'received': got, 'lost': n - got}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rates', default='5000,10000,15000')
    ap.add_argument('--seconds', type=float, default=4.0)
    args = ap.parse_args()
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', '58')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    topic = full('bench/motor_currents')
    rates = [float(r) for r in args.rates.split(',')]
    results, baseline = [], []
    with tempfile.TemporaryDirectory(prefix='bw_rec_bench_') as tmp:
        for rate in rates:
            r = run_recorder(rate, args.seconds, topic, Path(tmp), env)
            print(r, flush=True)
            results.append(r)
        b = run_baseline(10000.0, args.seconds, topic, env)
        print('baseline', b, flush=True)
        baseline.append(b)
    lossless = [r['achieved_send_rate_hz'] for r in results if r['lost'] == 0]
    best = max(lossless, default=0.0)
    base_rate = baseline[0]['received'] / max(args.seconds, 1e-9)
    marginal = None
    if len(results) >= 2 and results[-1]['recorded'] > results[0]['recorded']:
        # CPU per message without the process start-up (imports, discovery): the slope
        marginal = round((results[-1]['recorder_cpu_s'] - results[0]['recorder_cpu_s'])
                         / (results[-1]['recorded'] - results[0]['recorded']) * 1e6, 1)
    print(json.dumps({
        'benchmark': 'recorder_throughput',
        'recorder_marginal_cpu_us_per_msg': marginal,
        'recorder': results,
        'baseline_executor_10k': baseline[0],
        'max_lossless_rate_msg_per_s': best,
        'baseline_executor_msg_per_s': round(base_rate, 1),
        'ratio_vs_executor': round(best / base_rate, 2) if base_rate else None,
        'target_msg_per_s': 10000,
        'target_met': best >= 10000 * 0.97,
    }))
    return 0


if __name__ == '__main__':
    sys.exit(main())
