#!/usr/bin/env python3
"""foxglove_node's cost: every batwing stream at 500 Hz relayed to a Foxglove client.

A publisher process offers the main job's eight 500 Hz topics (the rig's and the twin's currents,
both low-pass streams, the twin's joint states, wrench, tip and wing state: 4,000 messages/s,
pre-serialized, reliable) for ``--seconds``, paced in 1 ms bursts, and reports the rate it kept
and how late its bursts ran. Baseline, in the same run: the publisher alone. Then the same with
foxglove_node (installed executable, own process) and a Foxglove client (Foxglove's own
ws-protocol + rosmsg2-serialization code, tests/foxglove_client/client.mjs) subscribed to all
eight and decoding every message. Figures: foxglove_node's CPU (% of one core), the share of
the published messages the client received, and the publisher's rate and lateness with and
without the viewer (the other nodes' stand-in: does the viewer push them off their rates?).

Usage: python bench/foxglove_cost.py [--seconds 10] [--rate 500]
Needs `source scripts/env.sh` and `scripts/bootstrap.sh --clients`; ROS_DOMAIN_ID defaults to 59.
Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time
from batwing_common.topics import ANALYSIS_LOWPASS_RIG, ANALYSIS_LOWPASS_TWIN, MOTOR_CURRENTS, \
    SIM_AERO_WRENCH, SIM_JOINT_STATES, SIM_MOTOR_CURRENTS, SIM_TIP, SIM_WING_STATE, full

ROOT = Path(__file__).resolve().parents[1]
CLIENT = ROOT / 'tests' / 'foxglove_client' / 'client.mjs'
TOPICS = {
    full(MOTOR_CURRENTS): 'batwing_msgs.msg.MotorCurrents',
    full(SIM_MOTOR_CURRENTS): 'batwing_msgs.msg.MotorCurrents',
    full(ANALYSIS_LOWPASS_RIG): 'batwing_msgs.msg.MotorCurrents',
    full(ANALYSIS_LOWPASS_TWIN): 'batwing_msgs.msg.MotorCurrents',
    full(SIM_JOINT_STATES): 'sensor_msgs.msg.JointState',
    full(SIM_AERO_WRENCH): 'geometry_msgs.msg.WrenchStamped',
    full(SIM_TIP): 'geometry_msgs.msg.PointStamped',
    full(SIM_WING_STATE): 'batwing_msgs.msg.WingState',
}

PUBLISHER = r'''
import importlib, json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.serialization import serialize_message
from batwing_common.qos import SAMPLES
rate, seconds, topics = float(sys.argv[1]), float(sys.argv[2]), json.loads(sys.argv[3])
rclpy.init()
node = Node('bench_streams')
pubs = []
for topic, path in topics.items():
    mod, _, name = path.rpartition('.')
    cls = getattr(importlib.import_module(mod), name)
    msg = cls()
    if name == 'JointState':
        msg.name, msg.position = ['shoulder', 'arm', 'elbow', 'wrist'], [0.1, 0.2, 0.3, 0.4]
    pubs.append((node.create_publisher(cls, topic, SAMPLES), serialize_message(msg)))
print('READY', flush=True)
sys.stdin.readline()          # GO
n = int(rate * seconds)
t0 = time.monotonic()
i, late = 0, []
while i < n:
    now = time.monotonic() - t0
    due = min(n, int(now * rate) + 1)
    if due - i > 1:
        late.append((due - i - 1) / rate)
    while i < due:
        for pub, data in pubs:
            pub.publish(data)
        i += 1
    time.sleep(0.001)
elapsed = time.monotonic() - t0
late.sort()
print(json.dumps({'sent_per_topic': n, 'elapsed_s': elapsed, 'rate_hz': n / elapsed,
                  'late_bursts': len(late),
                  'late_p99_ms': 1e3 * late[int(0.99 * (len(late) - 1))] if late else 0.0,
                  'late_max_ms': 1e3 * late[-1] if late else 0.0}), flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def publish(rate: float, seconds: float, env: dict, during=None) -> dict:
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(rate), str(seconds),
                            json.dumps(TOPICS)], env=env, stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    assert pub.stdout.readline().strip() == 'READY'
    extra = during() if during else None
    pub.stdin.write('GO\n')
    pub.stdin.flush()
    result = json.loads(pub.stdout.readline())
    pub.wait(timeout=30)
    return {'publisher': result, 'extra': extra}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=500.0)
    a = ap.parse_args()
    node_exe = shutil.which('node')
    if node_exe is None or not (CLIENT.parent / 'node_modules').is_dir():
        print('needs Node.js and the client packages: scripts/bootstrap.sh --clients',
              file=sys.stderr)
        return 2
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID', '59'), PYTHONUNBUFFERED='1')
    exe = ROOT / 'install' / 'batwing_bringup' / 'lib' / 'batwing_bringup' / 'foxglove_node'

    baseline = publish(a.rate, a.seconds, env)['publisher']

    log = open('/tmp/bench_foxglove_node.log', 'w')
    fox = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/batwing', '-p', 'port:=0', '-p',
                            'graph_scan_period_s:=0.2'], env=env, stdout=log,
                           stderr=subprocess.STDOUT)
    state: dict = {}

    def during() -> dict:
        deadline = time.monotonic() + 60
        text = ''
        while time.monotonic() < deadline:
            text = Path(log.name).read_text()
            if all(f'serving {t} ' in text for t in TOPICS):
                break
            time.sleep(0.1)
        url = re.search(r'server at (ws://\S+)', text).group(1)
        state['client'] = subprocess.Popen(
            [node_exe, str(CLIENT), url, f'for:{a.seconds}', str(a.seconds + 60), *TOPICS],
            stdout=subprocess.PIPE, text=True)
        time.sleep(1.0)   # the client subscribed
        state['cpu0'], state['t0'] = cpu_s(fox.pid), time.monotonic()
        return {}

    try:
        viewed = publish(a.rate, a.seconds, env, during)['publisher']
        cpu = (cpu_s(fox.pid) - state['cpu0']) / (time.monotonic() - state['t0'])
        out, _ = state['client'].communicate(timeout=a.seconds + 90)
        counts = [json.loads(line) for line in out.splitlines() if 'received' in line][-1]
    finally:
        fox.send_signal(signal.SIGINT)
        fox.wait(timeout=10)
    sent = viewed['sent_per_topic'] * len(TOPICS)
    got = sum(counts['received'].values())
    result = {
        'topics': len(TOPICS), 'rate_hz_per_topic': a.rate, 'seconds': a.seconds,
        'load_avg_1min': os.getloadavg()[0],
        'baseline_publisher_rate_hz': round(baseline['rate_hz'], 1),
        'baseline_publisher_late_p99_ms': round(baseline['late_p99_ms'], 2),
        'viewer_publisher_rate_hz': round(viewed['rate_hz'], 1),
        'viewer_publisher_late_p99_ms': round(viewed['late_p99_ms'], 2),
        'foxglove_node_cpu_percent': round(100 * cpu, 1),
        'client_received_per_s': round(got / counts['seconds'], 1),
        'client_received_fraction': round(got / counts['seconds'] / (a.rate * len(TOPICS)), 3),
        'messages_sent': sent,
    }
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
