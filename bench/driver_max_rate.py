#!/usr/bin/env python3
"""The highest sample rate driver_node holds over the pty for 60 s without a gap.

For each candidate rate a fresh hardware-free rig (its SetSampleRate limit raised above the
Uno's 2 kHz, since a pty has no UART) and a fresh driver_node run for ``--probe-seconds``; a
subscriber in this process drains /batwing/motor_currents straight from the subscription (no
executor: it keeps up with far more than the driver sends) and checks every sequence number.
A rate *holds* when no sample is missing or duplicated at the subscriber, the driver counted no
sequence gap, and the rig dropped nothing. The highest rate that held in the probe is then run
for ``--hold-seconds`` (60 s); if it fails the next lower one is tried. Then the rates from
2 kHz up are held again with a history of 0.5 s of samples on both sides (driver parameter
``samples_qos_depth``) instead of the shared SAMPLES depth (``batwing_common.qos.SAMPLES``, in
the JSON as ``qos_depth``).

Baseline, same run: the link alone (SerialLink in this process, no ROS) at the same rates.
Target: >= 2 kHz.

    source scripts/env.sh && python bench/driver_max_rate.py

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
import time
from batwing_common.topics import MOTOR_CURRENTS, RIG_STATUS, full

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from batwing_testing import wait_until  # noqa: E402
DOMAIN_ID = int(os.environ.get('BATWING_BENCH_DOMAIN', '38'))
RIG_ARGS = ['--max-rate', '20000', '--realtime']


def _rig(rate_hz: int):
    from batwing_driver.rig_process import RigProcess
    return RigProcess(['--rate', str(rate_hz), *RIG_ARGS],
                      directory=tempfile.mkdtemp(prefix='bw-rate-'))


def _rig_losses(rig) -> int:
    st = rig.state()
    return int(st['counters']['tx_dropped_frames']) + int(st['firmware']['samples_skipped'])


def link_only(rate_hz: int, seconds: float) -> dict[str, object]:
    from batwing_driver.link import LinkConfig, SerialLink
    seqs: list[int] = []
    with _rig(rate_hz) as rig:
        link = SerialLink(LinkConfig(port=rig.port, sample_rate_hz=rate_hz),
                          lambda ss: seqs.extend(s.sample.seq for s in ss))
        link.start()
        wait_until(link.is_up, 5.0, what='link up')
        wait_until(lambda: len(seqs) > rate_hz // 2, 5.0, what='samples')
        losses0 = _rig_losses(rig)
        n0 = len(seqs)
        time.sleep(seconds)
        got = seqs[n0:]
        losses = _rig_losses(rig) - losses0
        stats = link.stats()
        link.close()
    gaps = sum(1 for a, b in zip(got, got[1:]) if b != a + 1)
    return {'rate_hz': rate_hz, 'received': len(got), 'expected': int(rate_hz * seconds),
            'gaps': gaps, 'rig_dropped': losses, 'link_sequence_gaps': stats.sequence_gaps,
            'held': gaps == 0 and losses == 0 and len(got) >= 0.97 * rate_hz * seconds}


def through_driver(rate_hz: int, seconds: float, depth: int = 0) -> dict[str, object]:
    import rclpy

    from batwing_common.qos import SAMPLES, STATUS, with_depth
    from batwing_msgs.msg import MotorCurrents, RigStatus

    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    exe = ROOT / 'install' / 'batwing_driver' / 'lib' / 'batwing_driver' / 'driver_node'
    cutoff = min(20.0, 0.4 * rate_hz)
    with _rig(rate_hz) as rig:
        proc = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/batwing',
                                 '-p', f'port:={rig.port}',
                                 '-p', f'sample_rate_hz:={rate_hz}',
                                 '-p', f'lowpass_cutoff_hz:={cutoff}',
                                 '-p', f'samples_qos_depth:={depth}'],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN_ID)
        node = rclpy.create_node('max_rate_probe', context=ctx)
        qos = SAMPLES if depth <= 0 else with_depth(SAMPLES, depth)
        sub = node.create_subscription(MotorCurrents, full(MOTOR_CURRENTS),
                                       lambda m: None, qos)
        st_sub = node.create_subscription(RigStatus, full(RIG_STATUS), lambda m: None,
                                          STATUS)
        seqs: list[int] = []

        def drain(until: float) -> None:
            while time.monotonic() < until:
                with sub.handle:
                    taken = sub.handle.take_message(MotorCurrents, False)
                if taken is None:
                    time.sleep(0.0005)
                    continue
                seqs.append(taken[0].seq)

        def last_status():
            msg = None
            while True:
                with st_sub.handle:
                    taken = st_sub.handle.take_message(RigStatus, False)
                if taken is None:
                    return msg
                msg = taken[0]
        try:
            deadline = time.monotonic() + 30.0
            while len(seqs) < rate_hz // 2 and time.monotonic() < deadline:
                drain(time.monotonic() + 0.1)
            if len(seqs) < rate_hz // 2:
                raise RuntimeError(f'no samples from driver_node at {rate_hz} Hz')
            drain(time.monotonic() + 1.0)        # settle
            st0 = last_status()
            losses0 = _rig_losses(rig)
            seqs.clear()
            drain(time.monotonic() + seconds)
            got = list(seqs)
            drain(time.monotonic() + 0.3)
            st1 = last_status() or st0
            losses = _rig_losses(rig) - losses0
            cpu = _cpu_s(proc.pid)
        finally:
            proc.terminate()
            proc.wait(10)
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    gaps = sum(1 for a, b in zip(got, got[1:]) if b != a + 1)
    dups = len(got) - len(set(got))
    driver_gaps = (st1.sequence_gaps - st0.sequence_gaps) if (st0 and st1) else None
    return {'rate_hz': rate_hz, 'seconds': seconds, 'qos_depth': depth or SAMPLES.depth,
            'received': len(got),
            'expected': int(rate_hz * seconds), 'gaps': gaps, 'duplicates': dups,
            'driver_sequence_gaps': driver_gaps, 'rig_dropped': losses,
            'driver_cpu_s_total': cpu,
            'held': gaps == 0 and dups == 0 and losses == 0 and not driver_gaps and
            len(got) >= 0.97 * rate_hz * seconds}


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rates', default='1000,2000,3000,4000,5000,6000,8000')
    ap.add_argument('--probe-seconds', type=float, default=10.0)
    ap.add_argument('--hold-seconds', type=float, default=60.0)
    args = ap.parse_args()
    rates = sorted(int(r) for r in args.rates.split(','))
    probes = []
    base = []
    for rate in rates:
        try:
            p = through_driver(rate, args.probe_seconds)
        except RuntimeError as exc:
            p = {'rate_hz': rate, 'held': False, 'error': str(exc)}
        b = link_only(rate, args.probe_seconds)
        probes.append(p)
        base.append(b)
        print(f'probe {rate} Hz: driver held={p["held"]} gaps={p.get("gaps")} '
              f'received={p.get("received")}/{p.get("expected")}; link-only held={b["held"]}',
              file=sys.stderr)
        if not p['held'] and not b['held']:
            break
    held = [p['rate_hz'] for p in probes if p['held']]
    holds = []
    best = 0
    for rate in sorted(held, reverse=True):      # step down until one holds
        h = through_driver(rate, args.hold_seconds)
        holds.append(h)
        print(f'hold {rate} Hz for {args.hold_seconds} s: held={h["held"]} gaps={h["gaps"]}',
              file=sys.stderr)
        if h['held']:
            best = rate
            break
    # The same, with a history of 0.5 s of samples on both sides (parameter samples_qos_depth)
    # instead of the shared SAMPLES depth: what a deeper buffer buys against subscriber stalls.
    deep = []
    deep_best = 0
    for rate in sorted(r for r in rates if r >= 2000):
        h = through_driver(rate, args.hold_seconds, depth=max(200, rate // 2))
        deep.append(h)
        print(f'hold {rate} Hz, QoS depth {rate // 2}: held={h["held"]} gaps={h["gaps"]}',
              file=sys.stderr)
        if not h['held']:
            break
        deep_best = rate
    base_best = max([b['rate_hz'] for b in base if b['held']], default=0)
    print(json.dumps({
        'benchmark': 'driver_max_rate', 'max_rate_held_hz': best,
        'hold_seconds': args.hold_seconds, 'target_hz': 2000, 'meets_target': best >= 2000,
        'baseline_link_only_max_rate_hz': base_best,
        'ratio_to_baseline': best / base_best if base_best else None,
        'max_rate_held_hz_deep_qos': deep_best, 'meets_target_deep_qos': deep_best >= 2000,
        'holds_deep_qos': deep,
        'rates_tried': rates, 'probes': probes, 'holds': holds, 'baseline_probes': base,
        'loadavg': os.getloadavg(), 'rig_args': RIG_ARGS,
    }))
    return 0


if __name__ == '__main__':
    sys.exit(main())
