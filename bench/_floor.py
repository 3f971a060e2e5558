"""The machine's pacing floor, shared by the timing benchmarks (not a benchmark itself).

A bare Python loop in a process of its own (no ROS, no I/O) sleeping with ``time.sleep`` to each
sample time t0 + k / rate, as sim_node's publisher thread and a serial reader wait: how late
each wake-up comes after its sample time, the wake-up instants and the loop's CPU time. Start it
with :func:`start_sleep_loop` (to run it beside a measurement) and collect it with
:func:`collect_sleep_loop`, or do both with :func:`sleep_loop`.
"""

from __future__ import annotations

import json
import subprocess
import sys

SLEEP_LOOP = r'''
import json, sys, time
rate, seconds = float(sys.argv[1]), float(sys.argv[2])
period = int(round(1e9 / rate))
t0 = time.monotonic_ns()
k, late, walls = 1, [], []
end = t0 + int(seconds * 1e9)
c0 = time.process_time()
while True:
    target = t0 + k * period
    now = time.monotonic_ns()
    if now < target:
        time.sleep(min((target - now) * 1e-9, 0.05))
        continue
    if now > end:
        break
    late.append(now - target)
    walls.append(time.monotonic_ns())
    k += 1
print(json.dumps({'late_ns': late, 'wall_ns': walls,
                  'cpu_s': time.process_time() - c0, 'wall_s': seconds}))
'''


def start_sleep_loop(rate_hz: float, seconds: float) -> subprocess.Popen:
    """Start the loop at rate_hz for seconds in a child process."""
    return subprocess.Popen([sys.executable, '-c', SLEEP_LOOP, str(rate_hz), str(seconds)],
                            stdout=subprocess.PIPE, text=True)


def collect_sleep_loop(proc: subprocess.Popen, seconds: float) -> dict:
    """Its result: ``late_ns`` and ``wall_ns`` per wake-up, ``cpu_s``, ``wall_s``."""
    stdout, _ = proc.communicate(timeout=seconds + 30.0)
    if proc.returncode != 0:
        raise RuntimeError(f'sleep-loop floor failed with status {proc.returncode}')
    return json.loads(stdout.strip().splitlines()[-1])


def sleep_loop(rate_hz: float, seconds: float) -> dict:
    """Run the loop and return its result (:func:`collect_sleep_loop`)."""
    return collect_sleep_loop(start_sleep_loop(rate_hz, seconds), seconds)
