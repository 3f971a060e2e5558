#!/usr/bin/env python3
"""How long a running participant takes to see nodes that start together (a job's start),
with batwing's Fast DDS profile (src/batwing_bringup/config/fastdds.xml: 30 initial
announcements at 100 ms) and with Fast DDS's defaults (5), alternated round by round in the
same run.

Each round, in a process of its own (Fast DDS keeps a loaded profile for the process's life):
a fresh domain, one rclpy participant up (as batwing-run's progress node), ``--delay`` seconds
later ``--nodes`` processes each creating one node at once; the time from each node's creation
to its name in the participant's ``get_node_names()`` is recorded (``--timeout`` if never).

    source scripts/env.sh && python bench/discovery.py [--rounds 6] [--nodes 5] [--delay 0.5]

Prints one JSON object as the last line: per variant the worst time of each round, the
rounds with a node seen only after 1 s, and the median and worst over all nodes.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import time

PROFILE = Path(__file__).resolve().parents[1] / 'src' / 'batwing_bringup' / 'config' / \
    'fastdds.xml'
CHILD = '''
import rclpy, sys, time
rclpy.init()
n = rclpy.create_node(sys.argv[1])
print(time.monotonic(), flush=True)
sys.stdin.read()
'''


def one_round(domain: int, nodes: int, profile: str | None, timeout_s: float,
              delay_s: float) -> list[float]:
    import rclpy
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp')
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    if profile:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile
    os.environ.clear()
    os.environ.update(env)        # this process's participant takes the same profile
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    probe = rclpy.create_node('discovery_probe', context=ctx)
    time.sleep(delay_s)
    procs = [subprocess.Popen([sys.executable, '-c', CHILD, f'target{i}'], env=env,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for i in range(nodes)]
    try:
        ups = [float(p.stdout.readline()) for p in procs]
        seen: dict[int, float] = {}
        end = time.monotonic() + timeout_s
        while len(seen) < nodes and time.monotonic() < end:
            names = set(probe.get_node_names())
            now = time.monotonic()
            for i in range(nodes):
                if i not in seen and f'target{i}' in names:
                    seen[i] = now - ups[i]
            time.sleep(0.005)
        return [seen.get(i, timeout_s) for i in range(nodes)]
    finally:
        for p in procs:
            p.stdin.close()
            p.wait(10)
        probe.destroy_node()
        rclpy.shutdown(context=ctx)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rounds', type=int, default=6)
    ap.add_argument('--nodes', type=int, default=5)
    ap.add_argument('--timeout', type=float, default=10.0)
    ap.add_argument('--domain', type=int, default=150, help='first domain (one per round)')
    ap.add_argument('--delay', type=float, default=0.5,
                    help='seconds between the participant and the nodes (batwing-run: ~0.5)')
    ap.add_argument('--one-round', nargs=2, metavar=('DOMAIN', 'PROFILE'), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one_round:
        profile = None if args.one_round[1] == '-' else args.one_round[1]
        print(json.dumps(one_round(int(args.one_round[0]), args.nodes, profile, args.timeout,
                                   args.delay)))
        return 0
    variants = {'batwing_profile': str(PROFILE), 'fast_dds_defaults': None}
    out: dict[str, dict] = {k: {'round_worst_s': []} for k in variants}
    every: dict[str, list[float]] = {k: [] for k in variants}
    domain = args.domain
    for r in range(args.rounds):
        for name, profile in (variants.items() if r % 2 == 0 else
                              reversed(list(variants.items()))):
            times = json.loads(subprocess.run(
                [sys.executable, __file__, '--one-round', str(domain), profile or '-',
                 '--nodes', str(args.nodes), '--timeout', str(args.timeout),
                 '--delay', str(args.delay)], capture_output=True, text=True, check=True,
                timeout=60).stdout.strip().splitlines()[-1])
            domain += 1
            out[name]['round_worst_s'].append(round(max(times), 3))
            every[name] += times
            print(f'round {r} {name:18s} ' + ' '.join(f'{t:.2f}' for t in times), flush=True)
    for name in variants:
        worst = out[name]['round_worst_s']
        out[name].update(rounds_over_1s=sum(w > 1.0 for w in worst),
                         median_s=round(statistics.median(every[name]), 3),
                         worst_s=round(max(every[name]), 3))
    print(json.dumps({'discovery': out, 'rounds': args.rounds, 'nodes': args.nodes,
                      'delay_s': args.delay}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
