"""analysis_node live cost: CPU at 2 sources x 2 signals x 500 Hz (and 1 kHz), per message.

Starts the installed analysis_node as its own process (LOCALHOST discovery, ROS_DOMAIN_ID
from the environment, default 47), publishes MotorCurrents for the rig and the twin at each
rate for --duration seconds, and reads the node's CPU time from /proc over the loaded window.
Counts what arrived (the node's /diagnostics message counts against what was sent).
Baselines measured in the same run: the same node idle, and a bare rclpy subscriber that
receives the same streams through executor callbacks and does nothing else (what the
callback path alone costs). Also the library's in-process cost per message (conversions +
batched numpy). Target: < 20 % of one core at 500 Hz. Prints one JSON object last.

    python bench/analysis_live.py [--duration 15] [--rates 500,1000]
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import threading
import time
from batwing_common.topics import MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, full

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / 'install' / 'batwing_analysis' / 'lib' / 'batwing_analysis' / 'analysis_node'
TICK = os.sysconf('SC_CLK_TCK')

BARE_SUBSCRIBER = r'''
import rclpy, sys
from rclpy.executors import ExternalShutdownException
from batwing_msgs.msg import MotorCurrents
from batwing_common.qos import SAMPLES
from batwing_common.topics import CURRENTS, full
rclpy.init()
n = rclpy.create_node('bench_bare_subscriber')
count = [0]
def cb(m):
    count[0] += 1
for t in CURRENTS.values():
    n.create_subscription(MotorCurrents, full(t), cb, SAMPLES)
try:
    rclpy.spin(n)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print('received', count[0], flush=True)
'''


def cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def env() -> dict[str, str]:
    e = dict(os.environ)
    e.setdefault('ROS_DOMAIN_ID', '47')
    e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return e


def library_cost_per_message(n_msgs: int = 20000, batch: int = 5) -> float:
    """In-process µs per MotorCurrents message: conversions + both signals' analysis."""
    from batwing_msgs.msg import MotorCurrents
    from rclpy.serialization import serialize_message

    from batwing_analysis.conversions import currents_arrays_cdr, lowpass_cdr
    from batwing_analysis.pipeline import AnalysisConfig, SourceAnalysis
    cfg = AnalysisConfig()
    src = SourceAnalysis('rig', cfg)     # the node's path: both motors, flap phase, peaks
    msgs = []
    for i in range(n_msgs):
        m = MotorCurrents()
        t = i / 500.0
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
        m.upstroke_raw_a = 0.3 + 0.2 * math.sin(2 * math.pi * 2 * t)
        m.downstroke_raw_a = 0.3 + 0.2 * math.cos(2 * math.pi * 2 * t)
        m.flap_phase_rad = (2 * math.pi * 2 * t) % (2 * math.pi)
        msgs.append(serialize_message(m))      # the node takes them serialised
    t0 = time.perf_counter()
    for i in range(0, n_msgs, batch):
        chunk = msgs[i:i + batch]
        a = currents_arrays_cdr(chunk)
        out = src.process(a['t'], a['seq'], a['upstroke'], a['downstroke'], a['phase'])
        ys = [out['upstroke'][0], out['downstroke'][0]]
        for j, m in enumerate(chunk):
            lowpass_cdr(m, float(ys[0][j]), float(ys[1][j]), 20.0, 4)
    return (time.perf_counter() - t0) / n_msgs * 1e6


class Load:
    """Publishes rig and twin MotorCurrents at rate_hz each from a thread of this process."""

    def __init__(self, node, rate_hz: float) -> None:
        from batwing_common.qos import SAMPLES
        from batwing_msgs.msg import MotorCurrents
        self.node = node
        self.rate_hz = rate_hz
        self.pubs = [node.create_publisher(MotorCurrents, t, SAMPLES)
                     for t in (full(MOTOR_CURRENTS), full(SIM_MOTOR_CURRENTS))]
        self.msg_type = MotorCurrents
        self.sent = 0

    def wait_matched(self, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not all(p.get_subscription_count() >= 1 for p in self.pubs):
            if time.monotonic() > deadline:
                raise TimeoutError('no subscriber matched the load publishers')
            time.sleep(0.05)

    def run(self, duration_s: float) -> None:
        n = int(duration_s * self.rate_hz)
        wall0 = time.perf_counter()
        for i in range(n):
            t = i / self.rate_hz
            for k, pub in enumerate(self.pubs):
                m = self.msg_type()
                m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
                m.seq = i
                m.upstroke_raw_a = 0.3 + 0.2 * math.sin(2 * math.pi * 2 * t + k)
                m.downstroke_raw_a = 0.3 + 0.2 * math.cos(2 * math.pi * 2 * t + k)
                pub.publish(m)
                self.sent += 1
            delay = wall0 + (i + 1) / self.rate_hz - time.perf_counter()
            if delay > 0:
                time.sleep(delay)


def measure(proc: subprocess.Popen, load: Load, duration_s: float, warmup_s: float = 2.0
            ) -> dict[str, float]:
    th = threading.Thread(target=load.run, args=(duration_s + warmup_s,))
    sent0 = load.sent
    th.start()
    time.sleep(warmup_s)
    c0, w0, s0 = cpu_s(proc.pid), time.perf_counter(), load.sent
    time.sleep(duration_s - 0.5)
    c1, w1, s1 = cpu_s(proc.pid), time.perf_counter(), load.sent
    th.join()
    cpu = (c1 - c0) / (w1 - w0)
    msgs = s1 - s0
    return {'cpu_fraction_of_core': cpu, 'messages_per_s': msgs / (w1 - w0),
            'cpu_us_per_message': (c1 - c0) / msgs * 1e6 if msgs else math.nan,
            'sent': load.sent - sent0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=15.0)
    ap.add_argument('--rates', default='500,1000')
    ap.add_argument('--param', action='append', default=[],
                    help='analysis_node parameter override name:=value (repeatable)')
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(',')]

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    e = env()
    os.environ.update({k: e[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    library_cost_per_message(2000)  # warm-up (first calls of scipy/numpy paths)
    lib_us = library_cost_per_message()
    rclpy.init()
    node = rclpy.create_node('bench_analysis_live')
    diags: list = []
    node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    result: dict = {'benchmark': 'analysis_live', 'library_us_per_message': lib_us,
                    'ros_domain_id': int(e['ROS_DOMAIN_ID'])}
    cmd = [str(EXE), '--ros-args', '-r', '__ns:=/batwing'] + [a for p in args.param
                                                              for a in ('-p', p)]
    result['node_params'] = args.param
    proc = subprocess.Popen(cmd, env=e, stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT)
    try:
        load = Load(node, rates[0])
        load.wait_matched()
        time.sleep(1.0)
        c0, w0 = cpu_s(proc.pid), time.perf_counter()
        time.sleep(3.0)
        result['idle_cpu_fraction_of_core'] = (cpu_s(proc.pid) - c0) / (
            time.perf_counter() - w0)
        for rate in rates:
            load.rate_hz = rate
            m = measure(proc, load, args.duration)
            result[f'node_{int(rate)}hz'] = m
            print(f'analysis_node at 2 x {rate:g} Hz: {m["cpu_fraction_of_core"] * 100:.1f} % '
                  f'of a core, {m["cpu_us_per_message"]:.0f} us/message', flush=True)
        time.sleep(1.5)
        received = {}
        for st in (diags[-1].status if diags else []):
            vals = {kv.key: kv.value for kv in st.values}
            received[st.hardware_id] = int(vals.get('messages', 0))
        result['sent_per_source'] = load.sent // 2
        result['received_per_source'] = received
        result['lost'] = sum(load.sent // 2 - v for v in received.values()) if received \
            else None
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    # Baseline: a bare executor-callback subscriber on the same load at the first rate.
    base = subprocess.Popen([sys.executable, '-c', BARE_SUBSCRIBER], env=e,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        load = Load(node, rates[0])
        load.wait_matched()
        time.sleep(1.0)
        m = measure(base, load, args.duration)
        result[f'baseline_bare_callback_subscriber_{int(rates[0])}hz'] = m
    finally:
        base.terminate()
        base.wait(timeout=10)
    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    n500 = result[f'node_{int(rates[0])}hz']
    b = result[f'baseline_bare_callback_subscriber_{int(rates[0])}hz']
    result['target_cpu_fraction_500hz'] = 0.20
    result['meets_target'] = n500['cpu_fraction_of_core'] < 0.20
    result['ratio_node_vs_bare_callback_subscriber'] = (
        n500['cpu_fraction_of_core'] / b['cpu_fraction_of_core'])
    print(json.dumps(result))


if __name__ == '__main__':
    main()
