"""driver_node on the firmware-in-the-loop rig: does simavr keep real time at a sample rate?

For each rate, driver_node runs with ``rig_backend:=simavr`` (the real firmware in simavr in
lock-step with the rig plant, behind the pty) for ``--seconds`` while the motors flap at 2 Hz;
a subscriber counts the samples. Reported: samples per wall second, simulated seconds per wall
second (1.0 = real time), sequence gaps, and as the baseline measured in the same run the speed
of the bare harness (``bw_fil --fast``: simavr with no pacing, no plant, nobody reading).

    python bench/driver_fil_rate.py [--rates 500 1000] [--seconds 20]
Last line: one JSON object. Domain: $BATWING_BENCH_DOMAIN (default 86).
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
from batwing_common.link_state import LinkState

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from batwing_testing import NodeProcess, ros_env, wait_until  # noqa: E402
from test_driver_fil import Probe  # noqa: E402


def bare_harness_speed(seconds: float) -> float:
    """Simulated seconds per wall second of bw_fil --fast alone (the firmware idle)."""
    from batwing_rig.fil_backend import ensure_images
    elf, harness, _ = ensure_images()
    proc = subprocess.Popen([str(harness), '--fast', str(elf)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    stats = []
    t0 = time.monotonic()
    assert proc.stdout is not None and proc.stdin is not None
    for line in proc.stdout:
        if line.startswith('bw stat'):
            stats.append((int(line.split()[2]), int(line.split()[3])))
        if time.monotonic() - t0 > seconds and len(stats) >= 2:
            break
    proc.stdin.write('q\n')
    proc.stdin.close()
    proc.wait(5)
    (s0, w0), (s1, w1) = stats[0], stats[-1]
    return (s1 - s0) / (w1 - w0)


def run_rate(rate: int, seconds: float, domain: int) -> dict[str, object]:
    from batwing_driver.rig_process import RigControl
    probe = Probe(domain)
    log_dir = Path(tempfile.mkdtemp(prefix='bw-fil-bench-'))
    proc = NodeProcess('batwing_driver', 'driver_node', ros_env(domain), log_dir,
                       params={'rig_backend': 'simavr', 'sample_rate_hz': rate,
                               'lowpass_cutoff_hz': 20.0})
    try:
        st = probe.wait_status(lambda s: s.link_state == LinkState.UP, 150.0, 'link UP')
        rig = RigControl(os.path.join(os.path.dirname(st.port), 'control.sock'))
        probe.command(True, 2.0, 1.0)
        wait_until(lambda: rig.state()['driving'], 5.0, what='motors driven')
        time.sleep(2.0)
        s0 = rig.state()
        w0 = time.monotonic()
        probe.recording = True
        time.sleep(seconds)
        probe.recording = False
        s1 = rig.state()
        wall = time.monotonic() - w0
        with probe.lock:
            got = list(probe.samples)
        seqs = [g[0] for g in got]
        gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
        dev_s = got[-1][1] - got[0][1] if len(got) > 1 else 0.0
        sim = s1['sim_time_s'] - s0['sim_time_s']
        return {'rate_hz': rate, 'wall_s': round(wall, 2), 'samples': len(got),
                'samples_per_wall_s': round(len(got) / wall, 1),
                'device_rate_hz': round((len(got) - 1) / dev_s, 2) if dev_s else None,
                'sim_per_wall': round(sim / wall, 3), 'gaps': gaps,
                'driver_sequence_gaps': probe.latest().sequence_gaps,
                'held_real_time': gaps == 0 and sim / wall > 0.98,
                'load_avg_1min': os.getloadavg()[0]}
    finally:
        proc.stop()
        proc.kill()
        probe.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rates', type=int, nargs='+', default=[500, 1000])
    ap.add_argument('--seconds', type=float, default=20.0)
    args = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    domain = int(os.environ.get('BATWING_BENCH_DOMAIN', '86'))
    bare = bare_harness_speed(4.0)
    print(f'bare bw_fil --fast: {bare:.3f} x real time', flush=True)
    runs = []
    for rate in args.rates:
        r = run_rate(rate, args.seconds, domain)
        print(r, flush=True)
        runs.append(r)
    print(json.dumps({'bench': 'driver_fil_rate', 'bare_harness_sim_per_wall': round(bare, 3),
                      'runs': runs,
                      'ratios_sim_per_wall_vs_bare': [round(r['sim_per_wall'] / bare, 3)
                                                      for r in runs]}))


if __name__ == '__main__':
    main()
