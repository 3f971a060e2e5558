#!/usr/bin/env python3
"""Frame-to-topic latency of driver_node over the hardware-free rig's pty, at 500 Hz and 1 kHz.

Latency of a sample = the subscriber's receive time (CLOCK_MONOTONIC, read in the callback)
minus the sample's device time mapped back to CLOCK_MONOTONIC: the rig's device clock is
``micros()`` since its boot, and the rig reports its boot instant on CLOCK_MONOTONIC, so this is
exact (no drift configured) and includes the rig's own wake-up delay before it writes the frame
(an upper bound of write-to-topic latency). The header-stamp latency (receive wall time minus
the driver's clock-mapped stamp) is reported too.

Baselines, same run: the link alone (SerialLink, no ROS) in this process, reading the same rig
(the floor that the pty, the rig and the decoder set), and the machine's own scheduling floor (a
timestamp through a plain pipe between two SCHED_FIFO processes; and a bare Python loop, normal
scheduling, no I/O, sleeping to each sample time: its wake-up delay, the floor of any Python
thread that waits for something here). The driver is measured with
normal scheduling and with its reader thread at SCHED_FIFO (parameter realtime_priority).
Target: p99 < 2 ms. On a virtual machine whose vCPUs the host deschedules, the pipe floor's own
p99 can be tens of milliseconds; compare against it.

    source scripts/env.sh && python bench/driver_latency.py [--seconds 20]

Prints one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, full
from batwing_common.stamps import stamp_s

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from batwing_testing import wait_until  # noqa: E402
from _floor import sleep_loop  # noqa: E402
DOMAIN_ID = int(os.environ.get('BATWING_BENCH_DOMAIN', '37'))


def _percentiles(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {'n': 0}
    s = sorted(xs)
    n = len(s)

    def q(p: float) -> float:
        return s[min(n - 1, int(p * (n - 1) + 0.5))]
    return {'n': n, 'p50_ms': q(0.5) * 1e3, 'p90_ms': q(0.9) * 1e3, 'p99_ms': q(0.99) * 1e3,
            'p999_ms': q(0.999) * 1e3, 'max_ms': s[-1] * 1e3}


def _enable(link) -> None:
    """Flap at 2.5 Hz so the plant and the currents are those of a running rig."""
    from batwing_driver import protocol as proto
    link.send(proto.SetEnable(link.next_cmd_seq(), True))
    link.send(proto.SetFrequency(link.next_cmd_seq(), 2.5, 0.5))


def os_floor(rate_hz: int, seconds: float) -> dict[str, object]:
    """Scheduling floor of this machine: a timestamp per sample period through a plain pipe
    from a SCHED_FIFO writer process to a SCHED_FIFO reader (when permitted). No pty, no
    Python decoder, no ROS: whatever tail this has, nothing above it can beat."""
    import select
    import struct
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - child
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (OSError, AttributeError):
            pass
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            k += 1
            delay = t0 + k / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            os.write(w, struct.pack('<d', time.monotonic()))
        os._exit(0)
    os.close(w)
    policy = 'normal'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        policy = 'SCHED_FIFO'
    except (OSError, AttributeError):
        pass
    lat: list[float] = []
    buf = b''
    try:
        while True:
            ready, _, _ = select.select([r], [], [], 1.0)
            if not ready:
                continue
            now = time.monotonic()
            chunk = os.read(r, 4096)
            if not chunk:
                break
            buf += chunk
            while len(buf) >= 8:
                (t,) = struct.unpack('<d', buf[:8])
                buf = buf[8:]
                lat.append(now - t)
    finally:
        if policy == 'SCHED_FIFO':
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.close(r)
        os.waitpid(pid, 0)
    out = _percentiles(lat)
    out['policy'] = policy
    return out


def sleep_floor(rate_hz: int, seconds: float) -> dict[str, object]:
    """The bare sleep loop of ``_floor`` (normal scheduling, no I/O, no ROS): delay of each
    wake-up after its sample time, in a process of its own."""
    out = _percentiles([1e-9 * x for x in sleep_loop(rate_hz, seconds)['late_ns']])
    out['policy'] = 'normal'
    return out


def baseline(rate_hz: int, seconds: float) -> dict[str, object]:
    """The link alone: device time -> SerialLink callback in this process."""
    from batwing_driver.link import LinkConfig, SerialLink
    from batwing_driver.rig_process import RigProcess
    lat: list[float] = []
    with RigProcess(['--rate', str(rate_hz), '--realtime'],
                    directory=tempfile.mkdtemp(prefix='bw-bl-')) as rig:
        t_boot = rig.state()['t_boot_monotonic']

        def on_samples(samples) -> None:
            now = time.monotonic()
            for s in samples:
                lat.append(now - (t_boot + s.device_time_s))
        link = SerialLink(LinkConfig(port=rig.port, sample_rate_hz=rate_hz), on_samples)
        link.start()
        wait_until(link.is_up, 5.0, what='link up')
        _enable(link)
        time.sleep(1.0)
        lat.clear()
        time.sleep(seconds)
        n = len(lat)
        link.close()
    out = _percentiles(lat[:n])
    return out


def driver(rate_hz: int, seconds: float, realtime_priority: int = 0) -> dict[str, object]:
    """driver_node as its own process; this process subscribes /batwing/motor_currents."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from batwing_common.qos import COMMANDS, SAMPLES
    from batwing_driver.rig_process import RigProcess
    from batwing_msgs.msg import FlapCommand, MotorCurrents

    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    exe = ROOT / 'install' / 'batwing_driver' / 'lib' / 'batwing_driver' / 'driver_node'
    lat: list[float] = []
    stamp_lat: list[float] = []
    seqs: list[int] = []
    lock = threading.Lock()
    with RigProcess(['--rate', str(rate_hz), '--realtime'],
                    directory=tempfile.mkdtemp(prefix='bw-lat-')) as rig:
        t_boot = rig.state()['t_boot_monotonic']
        proc = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/batwing',
                                 '-p', f'port:={rig.port}',
                                 '-p', f'sample_rate_hz:={rate_hz}',
                                 '-p', f'realtime_priority:={realtime_priority}'], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN_ID)
        node = rclpy.create_node('latency_probe', context=ctx)

        def on_msg(msg: MotorCurrents) -> None:
            mono = time.monotonic()
            wall = time.time()
            with lock:
                lat.append(mono - (t_boot + msg.device_time_s))
                stamp_lat.append(wall - (stamp_s(msg.header.stamp)))
                seqs.append(msg.seq)
        node.create_subscription(MotorCurrents, full(MOTOR_CURRENTS), on_msg, SAMPLES)
        pub = node.create_publisher(FlapCommand, full(FLAP_COMMAND), COMMANDS)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        th = threading.Thread(target=ex.spin, daemon=True)
        th.start()
        try:
            wait_until(lambda: len(seqs) > 100, 30.0, what='samples from driver_node')
            wait_until(lambda: pub.get_subscription_count() > 0, 10.0, what='command subscriber')
            cmd = FlapCommand()
            cmd.enable, cmd.frequency_hz, cmd.ramp_s = True, 2.5, 0.5
            pub.publish(cmd)
            wait_until(lambda: rig.state()['firmware']['enabled'], 5.0, what='rig flapping')
            time.sleep(1.0)
            with lock:
                lat.clear()
                stamp_lat.clear()
                seqs.clear()
            time.sleep(seconds)
            with lock:
                lat_c, st_c, seq_c = list(lat), list(stamp_lat), list(seqs)
        finally:
            proc.terminate()
            proc.wait(10)
            ex.shutdown(1.0)
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    gaps = sum(1 for a, b in zip(seq_c, seq_c[1:]) if b != a + 1)
    out = _percentiles(lat_c)
    out['stamp'] = _percentiles(st_c)
    out['seq_gaps'] = gaps
    out['received_rate_hz'] = len(seq_c) / seconds
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--rates', default='500,1000')
    args = ap.parse_args()
    results: dict[str, object] = {'benchmark': 'driver_latency', 'seconds': args.seconds,
                                  'target_p99_ms': 2.0}
    ok = True
    for rate in [int(r) for r in args.rates.split(',')]:
        base = baseline(rate, min(args.seconds, 10.0))
        drv = driver(rate, args.seconds)
        drv['baseline_link_only'] = base
        drv['baseline_os_pipe_floor'] = floor = os_floor(rate, min(args.seconds, 10.0))
        drv['baseline_sleep_loop_floor'] = sfl = sleep_floor(rate, min(args.seconds, 10.0))
        drv['reader_sched_fifo_20'] = driver(rate, args.seconds, realtime_priority=20)
        if base.get('p99_ms'):
            drv['p99_ratio_to_baseline'] = drv['p99_ms'] / base['p99_ms']
            drv['p50_ratio_to_baseline'] = drv['p50_ms'] / base['p50_ms']
        ok = ok and drv.get('p99_ms', 1e9) < 2.0
        rt = drv['reader_sched_fifo_20']
        results[f'{rate}_hz'] = drv
        print(f'{rate} Hz: driver p50 {drv.get("p50_ms", 0):.3f} ms p99 '
              f'{drv.get("p99_ms", 0):.3f} ms; link-only p50 {base.get("p50_ms", 0):.3f} ms '
              f'p99 {base.get("p99_ms", 0):.3f} ms; driver with a SCHED_FIFO reader p50 '
              f'{rt.get("p50_ms", 0):.3f} ms p99 {rt.get("p99_ms", 0):.3f} ms; OS pipe floor '
              f'p50 {floor.get("p50_ms", 0):.3f} ms p99 {floor.get("p99_ms", 0):.3f} ms; '
              f'sleep-loop floor p50 {sfl.get("p50_ms", 0):.3f} ms '
              f'p99 {sfl.get("p99_ms", 0):.3f} ms', file=sys.stderr)
    results['meets_target'] = ok
    results['loadavg'] = os.getloadavg()
    print(json.dumps(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
