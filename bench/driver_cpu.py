#!/usr/bin/env python3
"""CPU used by driver_node at 500 Hz (flapping at 2.5 Hz, one subscriber draining its topics),
and a soak: every sample of the measured span accounted for (its seq: none lost, none twice).

The driver runs as its own process against the hardware-free rig (a separate process, at
real-time priority when permitted: the board is not part of the driver's budget); its CPU time
is read from /proc/<pid>/stat over ``--seconds``. Baseline, same run: the link alone
(SerialLink: reader thread, decoder, clock mapping, heartbeats; no ROS, no filter, no
publishing) in a plain Python process against the same kind of rig.

    source scripts/env.sh && python bench/driver_cpu.py [--seconds 30] [--rate 500]
    source scripts/env.sh && python bench/driver_cpu.py --seconds 600     # a 10-minute soak

Prints one JSON object as the last line (``driver.seq_gaps``, ``driver.missing_samples``,
``driver.duplicates``); exits 1 if a sample of the measured span was lost or came twice. The
test suite's soak (tests/test_driver_node.py) is 20 s; a long one belongs here.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from batwing_common import currents_cdr
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, full

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = int(os.environ.get('BATWING_BENCH_DOMAIN', '39'))

LINK_ONLY = r'''
import resource, sys, time
from batwing_driver import protocol as proto
from batwing_driver.link import LinkConfig, SerialLink
port, rate, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
n = [0]
def count(ss):
    n[0] += len(ss)
link = SerialLink(LinkConfig(port=port, sample_rate_hz=rate), count)
link.start()
t0 = time.monotonic()
while not link.is_up() and time.monotonic() - t0 < 5:
    time.sleep(0.01)
link.send(proto.SetEnable(link.next_cmd_seq(), True))
link.send(proto.SetFrequency(link.next_cmd_seq(), 2.5, 0.5))
time.sleep(1.0)
r0 = resource.getrusage(resource.RUSAGE_SELF); n0 = n[0]; w0 = time.monotonic()
time.sleep(seconds)
r1 = resource.getrusage(resource.RUSAGE_SELF); n1 = n[0]; w1 = time.monotonic()
link.close()
cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
print(cpu / (w1 - w0), n1 - n0)
'''


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _rig(rate_hz: int):
    from batwing_driver.rig_process import RigProcess
    return RigProcess(['--rate', str(rate_hz), '--realtime'],
                      directory=tempfile.mkdtemp(prefix='bw-cpu-'))


def link_only(rate_hz: int, seconds: float) -> dict[str, float]:
    with _rig(rate_hz) as rig:
        t0 = _cpu_s(rig.pid)
        w0 = time.monotonic()
        out = subprocess.run([sys.executable, '-c', LINK_ONLY, rig.port, str(rate_hz),
                              str(seconds)], capture_output=True, text=True, timeout=seconds + 30)
        rig_cpu = (_cpu_s(rig.pid) - t0) / (time.monotonic() - w0)
    frac, samples = out.stdout.split()
    return {'cpu_fraction': float(frac), 'samples': int(samples),
            'us_per_sample': float(frac) * seconds / max(int(samples), 1) * 1e6,
            'rig_cpu_fraction': rig_cpu}


def driver(rate_hz: int, seconds: float) -> dict[str, float]:
    import rclpy

    from batwing_common.qos import COMMANDS, SAMPLES
    from batwing_msgs.msg import FlapCommand, MotorCurrents

    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    exe = ROOT / 'install' / 'batwing_driver' / 'lib' / 'batwing_driver' / 'driver_node'
    with _rig(rate_hz) as rig:
        proc = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/batwing',
                                 '-p', f'port:={rig.port}',
                                 '-p', f'sample_rate_hz:={rate_hz}'], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN_ID)
        node = rclpy.create_node('cpu_probe', context=ctx)
        sub = node.create_subscription(MotorCurrents, full(MOTOR_CURRENTS),
                                       lambda m: None, SAMPLES)
        pub = node.create_publisher(FlapCommand, full(FLAP_COMMAND), COMMANDS)
        count = [0]
        seqs = {'measure': False, 'last': None, 'gaps': 0, 'missing': 0, 'dups': 0}

        def drain(seconds_: float) -> None:
            end = time.monotonic() + seconds_
            while time.monotonic() < end:
                with sub.handle:
                    taken = sub.handle.take_message(MotorCurrents, True)
                if taken is None:
                    time.sleep(0.001)
                    continue
                count[0] += 1
                seq = currents_cdr.read(taken[0])[2].seq
                last, seqs['last'] = seqs['last'], seq
                if not seqs['measure'] or last is None:
                    continue
                if seq <= last:
                    seqs['dups'] += 1
                elif seq != last + 1:
                    seqs['gaps'] += 1
                    seqs['missing'] += seq - last - 1
        try:
            deadline = time.monotonic() + 30
            while count[0] < 100 and time.monotonic() < deadline:
                drain(0.1)
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                drain(0.1)
            cmd = FlapCommand()
            cmd.enable, cmd.frequency_hz, cmd.ramp_s = True, 2.5, 0.5
            pub.publish(cmd)
            drain(2.0)
            seqs['measure'] = True
            c0, r0, n0, w0 = _cpu_s(proc.pid), _cpu_s(rig.pid), count[0], time.monotonic()
            drain(seconds)
            c1, r1, n1, w1 = _cpu_s(proc.pid), _cpu_s(rig.pid), count[0], time.monotonic()
            flapping = rig.state()['firmware']['enabled']
        finally:
            proc.terminate()
            proc.wait(10)
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    wall = w1 - w0
    samples = n1 - n0
    return {'cpu_fraction': (c1 - c0) / wall, 'samples': samples,
            'us_per_sample': (c1 - c0) / max(samples, 1) * 1e6,
            'rig_cpu_fraction': (r1 - r0) / wall, 'flapping': flapping,
            'seq_gaps': seqs['gaps'], 'missing_samples': seqs['missing'],
            'duplicates': seqs['dups']}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=30.0)
    ap.add_argument('--rate', type=int, default=500)
    args = ap.parse_args()
    base = link_only(args.rate, args.seconds)
    drv = driver(args.rate, args.seconds)
    print(f'driver_node at {args.rate} Hz: {drv["cpu_fraction"] * 100:.1f} % of a core '
          f'({drv["us_per_sample"]:.0f} us/sample); link alone '
          f'{base["cpu_fraction"] * 100:.1f} %', file=sys.stderr)
    print(json.dumps({
        'benchmark': 'driver_cpu', 'rate_hz': args.rate, 'seconds': args.seconds,
        'driver_cpu_percent_of_core': drv['cpu_fraction'] * 100.0,
        'driver_us_per_sample': drv['us_per_sample'], 'driver': drv,
        'baseline_link_only': base,
        'ratio_to_baseline': drv['cpu_fraction'] / base['cpu_fraction']
        if base['cpu_fraction'] > 0 else None,
        'loadavg': os.getloadavg(),
    }))
    lost = drv['missing_samples'] or drv['duplicates'] or not drv['flapping']
    if lost:
        print(f'soak FAILED: {drv["missing_samples"]} samples missing in {drv["seq_gaps"]} '
              f'gaps, {drv["duplicates"]} duplicates, flapping {drv["flapping"]}',
              file=sys.stderr)
    return 1 if lost else 0


if __name__ == '__main__':
    sys.exit(main())
