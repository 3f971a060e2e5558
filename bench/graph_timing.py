#!/usr/bin/env python3
"""Timing inside the whole graph (#13): the main job's nodes together, default and real-time mode.

For each rate (500 Hz, 1 kHz) and mode (``default``; ``realtime``: ``realtime_priority`` of
driver_node and sim_node, as ``batwing-run --realtime`` sets it) this starts the main job's
graph as batwing-run does (``batwing_bringup.main_job.build_children``: recorder_node,
driver_node on the hardware-free rig, sim_node, analysis_node, flap_profile at a steady 2.5 Hz),
and measures over ``--duration`` seconds:

- ``sim_delay``: how late each sample of sim_node goes out after its sample time: the DDS
  source timestamp of /batwing/sim/wing_state (set by the publisher's write; wing_state is the
  last of the five topics of a sample) minus its header stamp (the sample time). Read from the
  message info in this process, so the probe's own scheduling is not in it;
- ``driver_latency``: frame-to-topic latency of driver_node: the source timestamp of
  /batwing/motor_currents minus the sample's device time mapped to the host clock (the rig
  reports its boot instant; no drift configured, so this is exact). It includes the rig's own
  wake-up before it writes the frame; the rig stands for a board (its own CPU), so in both
  modes it runs at SCHED_FIFO (``--realtime``, raised by the bench to :data:`RIG_PRIORITY`,
  above the nodes' threads) where permitted;
- ``rig_write_lateness`` / ``driver_after_write``: the driver's latency split at the rig's
  ``write()`` to the pty (the rig's ``write_log``: seq and CLOCK_MONOTONIC once write()
  returned): the rig's own lateness (its wake-up, plant and encoding: compare with the
  SCHED_FIFO sleep floor) and the rest, the pty's hand-off plus driver_node's reader and
  publish (compare with ``floor_pty_fifo``, which is write() -> read() alone);
- ``*_delivered``: the same to the DDS receive time in this process (delivery included);
- p50, p99, max, and per 1 s window (by sample time) the p99: median and worst window;
- CPU of every node's process [% of one core] and, for sim_node and driver_node, per thread:
  the executor (main thread), the sample-paced thread (``sim_publisher``, ``bw_reader``) and DDS;
- the machine's floor, same run, during the measurement: a compiled loop (``_floor.C_LOOP``, C
  ``clock_nanosleep`` paced like sim_node) at normal priority and at SCHED_FIFO, and the
  pseudo-terminal's floor (``_floor.C_PTY_LOOP``: the same loop writing to a pty, a SCHED_FIFO
  reader on the other end; the kernel hands pty bytes over in a kworker, which real-time mode
  raises: driver_node's ``kworker_priority``, batwing_common.kworkers), and the hypervisor's
  share of the CPUs (``steal_percent``);
- per 1 s window, the node's worst window beside the SCHED_FIFO floor's same window
  (``worst_window``: a window where the floor itself was milliseconds late is a machine stall,
  not the node's; ``excess_over_floor_ms`` is the largest excess of a window over the floor's);
- the machine's speed, same run: ``reference_sample_us``, this process's thread CPU for one
  sample of the twin's work (``Twin.advance_to`` and the CDR fill, hot, in a tight loop) just
  before and just after the run. The same code on these VMs ran 1.5-3x faster or slower from
  one hour (or session) to the next, so a node's CPU share is compared across runs through
  ``sim_cpu_per_sample_us`` / ``reference_sample_us`` (``sim_cpu_in_reference_samples``);
- ``--hogs N``: N busy processes at normal priority beside the graph for the whole run (a
  viewer or a compile on the lab PC), in every mode: what real-time mode holds against;
- the rclpy floor (#23), after the graph has stopped, at the same rate: one bare rclpy process
  per node carrying that node's topics at its rates (``_rclpy_floor.py``), its CPU per role
  (``rclpy_floor_cpu_percent``) and each node's ratio to it (``over_rclpy_floor``); the graph
  without the probe (``graph_cpu_without_probe_percent``) and #23's goals
  (``targets_issue23``); ``--no-rclpy-floor`` skips it;
- ``graph_share_of_machine_percent``: the graph's CPU (the probe and the stand-in rig included)
  over all cores; ``graph_near_capacity`` above 80 %, where normal-priority tasks starve and
  the kernel's fair server (Linux 6.12+) runs them for tens of ms ahead of real-time threads.

Keys ``<mode>.sim_delay_p99_ms``, ``<mode>.driver_latency_p99_ms``, ``<mode>.floor_p99_ms`` (the
SCHED_FIFO floor), ``<mode>.twin_after_arrival_p99_ms`` (measured drive, #21's definition:
from rig sample k's arrival at sim_node to the twin's sample k out, from sim_node's
``timing_trace_path``, which every run sets) and ``<mode>.twin_after_rig_p99_ms`` (from rig
sample k's DDS write to the twin's sample k's, paired by stamp: the same plus the transit
from the driver) are the worst over the rates; per rate under
``<mode>.<rate>hz``. When a run's floor p99 is above 1 ms, ``floor_above_1ms`` says so and
``ratio_to_floor`` is the figure.
``--suspects`` adds, at ``--suspect-rate`` in real-time mode, one run per suspect of the tail
with it taken away (``suspects.<name>``, and its change against the full graph): the recorder,
the analysis node, diagnostics and status timers, the collector freeze, the short GIL switch
interval, the DDS threads and the executor's at SCHED_FIFO (batwing_common.realtime), the
kernel's tty workers raised, the analysis node niced rather than at SCHED_FIFO 5, the twin's and
the rig's compute-ahead (``compute_lead_s``, ``--lead-us``) and its earlier, shorter leads, the
recorder's drain period.

    source scripts/env.sh && python bench/graph_timing.py              # quiet machine: ~4 min
    python bench/graph_timing.py --duration 10 --rates 500 --modes realtime   # a quick look
    python bench/graph_timing.py --suspects                            # + the tail's causes
    python bench/graph_timing.py --rates 1000 --hogs 2                 # against a busy machine

Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, SIM_JOINT_STATES, SIM_WING_STATE, \
    full
from batwing_common.stamps import stamp_ns

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from _floor import collect_compiled_loop, start_compiled_loop  # noqa: E402
from batwing_common.realtime import enter_realtime  # noqa: E402
from batwing_sim.timing_trace import summarize, trace_file  # noqa: E402
from batwing_testing import wait_until  # noqa: E402

FLAP_HZ = 2.5
RIG_ARGS = '--realtime'   # the hardware-free rig stands for a board: SCHED_FIFO if permitted
RIG_PRIORITY = 80         # and the bench raises it above the nodes (the board's own CPU)
FLOOR_PRIORITY = 90       # the compiled floor's SCHED_FIFO priority
PROBE_PRIORITY = 5        # the probe's poller (under every node thread of real-time mode)
#: A suspect of the tail, taken away: nodes skipped, extra -p per node, environment
SUSPECTS = {
    'no_recorder': {'skip': ['recorder_node']},
    'no_analysis': {'skip': ['analysis_node']},
    'slow_diagnostics': {'params': {'sim_node': ['diagnostics_period_s:=60.0'],
                                    'driver_node': ['status_rate_hz:=1.0']}},
    'gc_not_frozen': {'env': {'BATWING_GC': 'default'}},
    'switch_interval_5ms': {'env': {'BATWING_SWITCH_INTERVAL_S': '0.005'}},
    'dds_threads_normal': {'env': {'BATWING_RT_OTHER_THREADS': 'main'}},
    'executor_and_dds_threads_normal': {'env': {'BATWING_RT_OTHER_THREADS': 'none'}},
    # (sim_node's publish path before #13's second pass, messages converted by rclpy at each
    # publish, is no longer selectable in the node (#27): bench/sim_sample_cost.py compares it)
    # the kernel's tty workers (they move the rig's bytes to the driver) left at normal priority
    'kworkers_normal': {'params': {'driver_node': ['kworker_priority:=0']}},
    # the analysis node and the profile at SCHED_FIFO 5 beside the recorder, not niced (#13's
    # second pass)
    'analysis_fifo': {'graph_fifo': 5},
    # the twin and the rig compute each sample at its time instead of ahead (compute_lead_s,
    # --lead-us): what the lead buys, and its CPU (one more wake-up per sample)
    'no_compute_lead': {'params': {'sim_node': ['compute_lead_s:=0.0']},
                        'rig_args': '--lead-us 0'},
    # the leads of #13's third pass (0.8 ms, 0.4 ms: two wake-ups per sample, not one)
    'short_compute_lead': {'params': {'sim_node': ['compute_lead_s:=0.0008']},
                           'rig_args': '--lead-us 400'},
    # the recorder taking messages as they come (polled every 0.5 ms) instead of every 5 ms
    'recorder_polls': {'params': {'recorder_node': ['drain_period_s:=0.0']}},
}


# --- statistics ------------------------------------------------------------------------------
def _q(s: np.ndarray, p: float) -> float:
    return float(s[min(len(s) - 1, int(p * (len(s) - 1) + 0.5))])


def timing_stats(t_s: np.ndarray, d_ms: np.ndarray) -> dict:
    """p50/p99/max of delays d_ms [ms] at sample times t_s [s], and the p99 per 1 s window."""
    if len(d_ms) == 0:
        return {'n': 0}
    s = np.sort(d_ms)
    win = np.floor(t_s - t_s.min()).astype(int)
    by_window = [round(_q(np.sort(d_ms[win == w]), 0.99), 3) if np.count_nonzero(win == w) > 10
                 else None for w in range(int(win.max()) + 1)]
    p99s = [x for x in by_window if x is not None]
    return {'n': int(len(s)), 'p50_ms': round(_q(s, 0.5), 3), 'p99_ms': round(_q(s, 0.99), 3),
            'window_p99_ms': by_window,
            'max_ms': round(float(s[-1]), 3),
            'max_at_s': round(float(t_s[int(np.argmax(d_ms))] - t_s.min()), 3),
            'p99_ms_median_window': round(float(np.median(p99s)), 3) if p99s else None,
            'p99_ms_worst_window': round(float(max(p99s)), 3) if p99s else None,
            'windows': len(p99s)}


def floor_stats(r: dict, rate: float) -> dict:
    late = 1e-6 * np.array(r['late_ns'], dtype=float)
    out = timing_stats(np.arange(1, len(late) + 1) / rate, late)
    out.update(policy=r['policy'], cpu_percent=round(100.0 * r['cpu_s'] / r['wall_s'], 2))
    return out


# --- /proc ---------------------------------------------------------------------------------
def _stat(path: str) -> list[str]:
    with open(path) as fh:
        return fh.read().rsplit(')', 1)[1].split()


def cpu_s(pid: int) -> float:
    f = _stat(f'/proc/{pid}/stat')
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def threads(pid: int) -> dict[int, tuple[str, float, int]]:
    """tid -> (comm, cpu_s, scheduling policy) of each thread of pid."""
    out = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            f = _stat(f'/proc/{pid}/task/{tid}/stat')
            with open(f'/proc/{pid}/task/{tid}/comm') as fh:
                comm = fh.read().strip()
        except OSError:
            continue
        out[int(tid)] = (comm, (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK'),
                         int(f[38]))
    return out


def thread_groups(pid: int, before: dict, after: dict, wall_s: float, paced: str) -> dict:
    """CPU [% of one core] of the executor (main thread), the paced thread, DDS, the rest."""
    groups = {'executor': 0.0, paced: 0.0, 'dds': 0.0, 'other': 0.0}
    policy = None
    for tid, (comm, c1, pol) in after.items():
        c0 = before.get(tid, (comm, 0.0, pol))[1]
        key = ('executor' if tid == pid else paced if comm == paced else
               'dds' if comm.startswith('dds.') else 'other')
        groups[key] += c1 - c0
        if comm == paced:
            policy = {0: 'normal', 1: 'SCHED_FIFO', 2: 'SCHED_RR'}.get(pol, str(pol))
    out = {k: round(100.0 * v / wall_s, 1) for k, v in groups.items()}
    out[f'{paced}_policy'] = policy
    return out


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs (/proc/stat): the hypervisor's share of a VM."""
    with open('/proc/stat') as fh:
        f = [int(x) for x in fh.readline().split()[1:]]
    return f[7], sum(f[:8])


def children_of(pid: int) -> list[int]:
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                if int(_stat(f'/proc/{d}/stat')[1]) == pid:
                    out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


# --- the machine's speed and load ----------------------------------------------------------
def reference_sample_us(samples: int = 400, rounds: int = 5) -> float:
    """Thread CPU [µs] of one sample of the twin's work (advance 2 ms at 2.5 Hz flapping, the
    five messages' CDR filled), hot, median of ``rounds``: the machine's speed for this code."""
    from batwing_sim import conversions, fast
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    fast.warm_up()
    p = load_params(None)
    twin = Twin(p, dt_s=0.0025, t0_s=0.0, max_frequency_hz=6.0)
    twin.command(True, FLAP_HZ, 0.0, 0.0)
    cdr = conversions.SampleCdr(p.ratio_3, p.ratio_4, 'batwing_base')
    k, per = 0, []
    for r in range(rounds + 1):
        c0 = time.thread_time_ns()
        for _ in range(samples):
            k += 1
            cdr.fill(twin.advance_to(k * 0.002), k * 2_000_000)
        if r:                                    # the first round warms the caches
            per.append((time.thread_time_ns() - c0) * 1e-3 / samples)
    return round(float(np.median(per)), 2)


HOG = 'while True: pass'


def start_hogs(n: int) -> list[subprocess.Popen]:
    """n busy processes at normal priority (they run until stopped)."""
    return [subprocess.Popen([sys.executable, '-c', HOG], stdin=subprocess.DEVNULL)
            for _ in range(n)]


def stop_hogs(hogs: list[subprocess.Popen]) -> None:
    for h in hogs:
        h.kill()
    for h in hogs:
        h.wait(5.0)


# --- the probe (this process) ----------------------------------------------------------------
class Probe:
    """The sample topics are polled (``take_message`` in a thread every 20 ms, raw, with the
    message info; no executor, nothing deserialised while measuring: a few % of a core at
    2 x 1 kHz instead of ~45 % with executor callbacks); /diagnostics and the flap command go
    through an executor."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from batwing_common.qos import COMMANDS, SAMPLES
        from batwing_msgs.msg import FlapCommand, MotorCurrents, WingState
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node('graph_timing_probe', context=self.ctx)
        self.poll_node = rclpy.create_node('graph_timing_poll', context=self.ctx)
        self.sim: list = []
        self.sim_first: list = []
        self.drv: list = []
        self.ticks: list = []
        self.skipped: list = []
        self.after_rig: list = []     # sim_node's own twin_after_rig_p99_ms per window
        self.realtime = ''
        self.diag: list = []
        self.commands = 0
        self.measuring = False
        self._subs = [
            (self.poll_node.create_subscription(WingState, full(SIM_WING_STATE),
                                                lambda m: None, SAMPLES, raw=True), self.sim),
            (self.poll_node.create_subscription(MotorCurrents, full(MOTOR_CURRENTS),
                                                lambda m: None, SAMPLES, raw=True), self.drv),
            (self.poll_node.create_subscription(JointState, full(SIM_JOINT_STATES),
                                                lambda m: None, SAMPLES, raw=True),
             self.sim_first)]
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.node.create_subscription(
            FlapCommand, full(FLAP_COMMAND),
            lambda m: setattr(self, 'commands', self.commands + 1), COMMANDS)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = threading.Event()
        self.threads = [threading.Thread(target=self.ex.spin, daemon=True),
                        threading.Thread(target=self._poll, daemon=True)]
        for t in self.threads:
            t.start()

    def _poll(self) -> None:
        # the instrument must not lose samples to the load: its poller at SCHED_FIFO 5 (the
        # nodes' threads are above it in real-time mode), its DDS threads one below
        self.realtime = enter_realtime(PROBE_PRIORITY, 'probe poller', 'bw_probe').message
        while not self._stop.wait(0.02):
            for sub, buf in self._subs:
                while True:
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, True)
                    if got is None:
                        break
                    info = got[1]
                    buf.append((got[0], info['source_timestamp'], info['received_timestamp']))

    def _on_diag(self, m) -> None:
        if self.measuring:
            for st in m.status:
                if st.name.startswith('sim_node'):
                    for kv in st.values:
                        if kv.key == 'publish_delay_p99_ms':
                            self.diag.append(float(kv.value))
                        if kv.key == 'max_tick_ms':
                            self.ticks.append(float(kv.value))
                        if kv.key == 'samples_skipped':
                            self.skipped.append(int(kv.value))
                        if kv.key == 'twin_after_rig_p99_ms':   # measured drive
                            self.after_rig.append(float(kv.value))

    def clear(self) -> None:
        for buf in (self.sim, self.sim_first, self.drv, self.diag, self.ticks, self.skipped,
                    self.after_rig):
            buf.clear()

    def close(self) -> None:
        import rclpy
        self._stop.set()
        self.threads[1].join(2.0)
        self.ex.shutdown(1.0)
        self.node.destroy_node()
        self.poll_node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _mono_to_real_ns() -> int:
    """CLOCK_REALTIME - CLOCK_MONOTONIC [ns] (the tightest of a few reads)."""
    best = None
    for _ in range(20):
        a = time.monotonic_ns()
        r = time.time_ns()
        b = time.monotonic_ns()
        if best is None or b - a < best[0]:
            best = (b - a, r - (a + b) // 2)
    return best[1]


# --- one graph run ---------------------------------------------------------------------------
#: --param NODE:NAME:=VALUE, for every run
EXTRA_PARAMS: list[str] = []
#: --rig-args ARGS, for every run (the hardware-free rig's own options, e.g. --lead-us 1000)
EXTRA_RIG_ARGS: list[str] = []
#: node of the graph -> its role in the rclpy floor (bench/_rclpy_floor.py)
FLOOR_ROLES = {'driver_node': 'driver', 'sim_node': 'sim', 'analysis_node': 'analysis',
               'recorder_node': 'recorder', 'flap_profile': 'profile', 'probe': 'probe'}


def rclpy_floor(rate: int, seconds: float, domain_id: int, warm_s: float = 3.0) -> dict:
    """The graph's topics at the graph's rates carried by bare rclpy processes, one per node
    (bench/_rclpy_floor.py), alone on the machine's share the graph had: CPU [% of one core] of
    each role over ``seconds`` after ``warm_s`` of discovery."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    script = str(Path(__file__).resolve().parent / '_rclpy_floor.py')
    roles = sorted(set(FLOOR_ROLES.values()))
    procs = {r: subprocess.Popen([sys.executable, script, '--role', r, '--rate', str(rate),
                                  '--seconds', str(seconds + warm_s + 30.0), '--domain',
                                  str(domain_id)], env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for r in roles}
    try:
        for r, p in procs.items():      # imports (numba's cache) done, endpoints created
            line = p.stdout.readline() if p.stdout else ''
            if not line.startswith('READY'):
                raise RuntimeError(f'rclpy floor {r}: {line!r} {p.stderr.read()[-500:]}')
        time.sleep(warm_s)              # discovery, matching
        c0 = {r: cpu_s(p.pid) for r, p in procs.items()}
        w0 = time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - w0
        c1 = {r: cpu_s(p.pid) for r, p in procs.items()}
    finally:
        for p in procs.values():
            p.terminate()
        for p in procs.values():
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
    out = {r: round(100.0 * (c1[r] - c0[r]) / wall, 2) for r in roles}
    out['graph_without_probe'] = round(sum(v for r, v in out.items() if r != 'probe'), 2)
    return out


def run_graph(rate: int, priority: int, seconds: float, warm_s: float, domain_id: int,
              variant: dict | None = None, keep: bool = False, hogs: int = 0,
              floor: bool = False) -> dict:
    from rclpy.serialization import deserialize_message

    from batwing_bringup.main_job import bag_summary, build_children, JobConfig, stop_children
    from batwing_driver.rig_process import RigControl
    from batwing_msgs.msg import MotorCurrents, WingState
    from sensor_msgs.msg import JointState
    variant = variant or {}
    cfg = JobConfig.load(None)
    from dataclasses import replace
    cfg = replace(cfg, nodes=tuple(n for n in cfg.nodes if n.name not in variant.get('skip', ())))
    run_dir = Path(tempfile.mkdtemp(prefix='bw-graph-'))
    info_file = run_dir / 'rig.json'
    children = build_children(cfg, run_dir, None, FLAP_HZ, None, realtime_priority=priority)
    extra = {'sim_node': [f'publish_rate_hz:={float(rate)}'],
             'driver_node': [f'sample_rate_hz:={rate}',
                             f'fake_rig_args:={RIG_ARGS} --info-file {info_file} '
                             f'{variant.get("rig_args", "")} {" ".join(EXTRA_RIG_ARGS)}'
                             .rstrip()],
             'analysis_node': [f'sample_rate_hz:={float(rate)}']}
    for name, ps in variant.get('params', {}).items():
        extra.setdefault(name, []).extend(ps)
    for spec in EXTRA_PARAMS:          # --param NODE:NAME:=VALUE
        name, _, p = spec.partition(':')
        extra.setdefault(name, []).append(p)
    # sim_node's per-sample trace (batwing_sim.timing_trace): #21's latency as the issue
    # defines it, from the rig sample's arrival at sim_node; a --param one is kept
    trace_path = next((p.partition(':=')[2] for p in extra.get('sim_node', [])
                       if p.startswith('timing_trace_path:=')), '')
    if not trace_path:
        trace_path = str(run_dir / 'twin_trace.npy')
        extra.setdefault('sim_node', []).append(f'timing_trace_path:={trace_path}')
    for c in children:
        for p in extra.get(c.spec.name, []):
            c.cmd += ['-p', p]
        if 'graph_fifo' in variant and c.nice:
            c.sched_fifo, c.nice = variant['graph_fifo'], 0
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0', **variant.get('env', {}))
    out: dict = {'reference_sample_us_before': reference_sample_us()}
    probe = Probe(domain_id)
    hog_procs = start_hogs(hogs)
    lifecycle_stop = threading.Event()
    try:
        for c in children:
            c.start(env)
        by_name = {c.spec.name: c for c in children}
        if 'driver_node' in by_name:     # a managed node: configure, activate (as batwing-run)
            from batwing_bringup.job_lifecycle import drive_driver
            drive_driver(probe.node, lifecycle_stop,
                         lambda line: print(line, file=sys.stderr, flush=True),
                         name=full('driver_node'))

        def ready() -> bool:
            dead = [c.spec.name for c in children if not c.alive()]
            if dead:
                raise RuntimeError(f'{dead} exited early: ' + ' | '.join(
                    by_name[d].tail(5) for d in dead))
            return bool(probe.commands and len(probe.drv) > rate and
                        ('sim_node' not in by_name or len(probe.sim) > rate))
        wait_until(ready, 180.0, interval_s=0.1, what='the graph flapping')
        time.sleep(warm_s)
        rig = RigControl(json.loads(info_file.read_text())['control'])
        t_boot = rig.state()['t_boot_monotonic']
        off_ns = _mono_to_real_ns()
        rig_pid = children_of(by_name['driver_node'].proc.pid)
        pids = {c.spec.name: c.proc.pid for c in children}
        if rig_pid:
            pids['rig'] = rig_pid[0]
            try:    # the rig stands for a board: above the nodes, below the compiled floor
                os.sched_setscheduler(rig_pid[0], os.SCHED_FIFO, os.sched_param(RIG_PRIORITY))
            except OSError:
                pass
        pids['probe'] = os.getpid()
        pids.update({f'hog{i}': h.pid for i, h in enumerate(hog_procs)})
        floors = {'normal': start_compiled_loop(rate, seconds, 0),
                  'fifo': start_compiled_loop(rate, seconds, FLOOR_PRIORITY),
                  'pty_fifo': start_compiled_loop(rate, seconds, FLOOR_PRIORITY, pty=True)}
        rig.command('write_log')     # cleared: the window's writes from here on
        probe.clear()
        probe.measuring = True
        c0 = {k: cpu_s(p) for k, p in pids.items()}
        th0 = {k: threads(pids[k]) for k in ('sim_node', 'driver_node') if k in pids}
        st0 = cpu_ticks()
        w0, r0 = time.monotonic(), time.time_ns()
        time.sleep(seconds)
        w1, r1 = time.monotonic(), time.time_ns()
        st1 = cpu_ticks()
        # time the hypervisor gave these CPUs to others: it stalls every thread, the floor too
        out['steal_percent'] = round(100.0 * (st1[0] - st0[0]) / max(1, st1[1] - st0[1]), 2)
        c1 = {k: cpu_s(p) for k, p in pids.items()}
        th1 = {k: threads(pids[k]) for k in th0}
        probe.measuring = False
        # the samples of the window: those stamped in it, once the poller has caught up
        bufs = [probe.drv] + ([probe.sim, probe.sim_first] if 'sim_node' in by_name else [])
        try:
            wait_until(lambda: all(b and b[-1][1] >= r1 + 50_000_000 for b in bufs), 10.0,
                       what='the probe catching up')
        except TimeoutError:
            pass
        sim, drv, diag = list(probe.sim), list(probe.drv), list(probe.diag)
        sim_first, ticks = list(probe.sim_first), list(probe.ticks)
        skipped = list(probe.skipped)
        after_rig = list(probe.after_rig)
        out['probe_realtime'] = probe.realtime
        written = dict(rig.command('write_log')['write_log'])   # seq -> monotonic ns
        boot_after = rig.state()['t_boot_monotonic']
        for k, proc in floors.items():
            out[f'floor_{k}'] = floor_stats(collect_compiled_loop(proc, seconds), rate)
    finally:
        lifecycle_stop.set()
        stop_hogs(hog_procs)
        stop_children(children, 15.0)
        probe.close()
        try:    # did the recorder keep up? (a normal-priority node under real-time threads)
            if (run_dir / 'bag' / 'metadata.yaml').exists():
                topics = bag_summary(run_dir / 'bag')['topics']
                out['bag_rate_hz'] = {t: topics[t]['rate_hz'] for t in (
                    full(MOTOR_CURRENTS), full(SIM_WING_STATE)) if t in topics}
        except Exception as exc:  # noqa: BLE001 - a report, not the measurement
            out['bag_rate_hz'] = f'unreadable: {exc}'
        trace = Path(trace_file(trace_path))
        trace_rows = np.load(trace) if trace.is_file() else None    # sim_node saved it at close
        if not keep:
            shutil.rmtree(run_dir, ignore_errors=True)
    wall = w1 - w0
    out['cpu_percent'] = {k: round(100.0 * (c1[k] - c0[k]) / wall, 1) for k in c0}
    if floor:     # the same topics at the same rates in bare rclpy processes (#23)
        fl = out['rclpy_floor_cpu_percent'] = rclpy_floor(rate, min(seconds, 15.0),
                                                          (domain_id + 1) % 102)
        out['over_rclpy_floor'] = {
            k: round(out['cpu_percent'][k] / fl[r], 2) for k, r in FLOOR_ROLES.items()
            if k in out['cpu_percent'] and fl.get(r)}
    out['reference_sample_us_after'] = reference_sample_us()
    ref = 0.5 * (out['reference_sample_us_before'] + out['reference_sample_us_after'])
    if 'sim_node' in c0:     # sim_node's CPU per sample, and in units of the machine's speed
        per_us = 1e6 * (c1['sim_node'] - c0['sim_node']) / max(1, rate * wall)
        out['sim_cpu_per_sample_us'] = round(per_us, 1)
        out['sim_cpu_in_reference_samples'] = round(per_us / ref, 2)
    out['threads_percent'] = {
        k: thread_groups(pids[k], th0[k], th1[k], wall,
                         'sim_publisher' if k == 'sim_node' else 'bw_reader') for k in th0}
    def in_window(records: list, msg_type: type) -> tuple[np.ndarray, ...]:
        # (header stamp, DDS source time, receive time) [ns] of the records stamped in [r0, r1)
        stamp = np.array([stamp_ns(m.header.stamp)
                          for m in (deserialize_message(r, msg_type) for r, _, _ in records)])
        keep_ = (stamp >= r0) & (stamp < r1)
        return (stamp[keep_], np.array([s for _, s, _ in records])[keep_],
                np.array([r for _, _, r in records])[keep_])

    if sim:
        stamp, src, rcv = in_window(sim, WingState)
        t = 1e-9 * (stamp - stamp.min())
        out['sim_delay'] = timing_stats(t, 1e-6 * (src - stamp))
        out['sim_delay_delivered'] = timing_stats(t, 1e-6 * (rcv - stamp))
        out['sim_samples'] = {'received': int(stamp.size), 'expected': int(round(rate * wall))}
        out['sim_node_reported'] = {
            'delay_p99_ms_median_window': float(np.median(diag)) if diag else None,
            'delay_p99_ms_worst_window': max(diag) if diag else None,
            'max_tick_ms_median_window': float(np.median(ticks)) if ticks else None,
            'max_tick_ms_worst_window': max(ticks) if ticks else None,
            'samples_skipped': skipped[-1] - skipped[0] if len(skipped) > 1 else None,
            'twin_after_rig_p99_ms_median_window': (float(np.median(after_rig)) if after_rig
                                                    else None),
            'twin_after_rig_p99_ms_worst_window': max(after_rig) if after_rig else None}
    if sim_first:   # joint_states goes out first: wake-up + physics + one publish
        stamp, src, _ = in_window(sim_first, JointState)
        out['sim_first_topic_delay'] = timing_stats(1e-9 * (stamp - stamp.min()),
                                                    1e-6 * (src - stamp))
    msgs = [deserialize_message(r, MotorCurrents) for r, _, _ in drv]
    if sim:
        # measured drive: the twin's sample k carries rig sample k's stamp; from the rig
        # sample's DDS write (its source time: it reaches sim_node a transit later) to the
        # twin sample's write
        rig_src = {stamp_ns(m.header.stamp): s
                   for m, (_, s, _) in zip(msgs, drv)}
        stamp, src, _ = in_window(sim, WingState)
        pairs = [(st, sv - rig_src[st]) for st, sv in zip(stamp.tolist(), src.tolist())
                 if st in rig_src]
        if pairs:
            pt = np.array(pairs, dtype=float)
            out['twin_after_rig'] = timing_stats(1e-9 * (pt[:, 0] - pt[0, 0]), 1e-6 * pt[:, 1])
            out['twin_after_rig']['paired_samples'] = len(pairs)
    if trace_rows is not None:
        # the same twin samples from the rig sample's arrival at sim_node (DDS receive time)
        # to its five messages out, from sim_node's own trace; the parts in the summary
        rows = trace_rows[(trace_rows[:, 0] >= r0) & (trace_rows[:, 0] < r1)]
        if len(rows):
            out['twin_after_arrival'] = timing_stats(1e-9 * (rows[:, 0] - rows[0, 0]),
                                                     1e-6 * (rows[:, 3] - rows[:, 0]))
            out['twin_after_arrival']['parts'] = summarize(rows, skip_s=0.0)
    dev_real_ns = np.array([round((t_boot + m.device_time_s) * 1e9) + off_ns for m in msgs])
    keep_ = (dev_real_ns >= r0) & (dev_real_ns < r1)
    msgs = [m for m, k in zip(msgs, keep_) if k]
    dev_real_ns = dev_real_ns[keep_]
    src = np.array([s for _, s, _ in drv])[keep_]
    rcv = np.array([r for _, _, r in drv])[keep_]
    t = 1e-9 * (dev_real_ns - dev_real_ns.min())
    out['driver_latency'] = timing_stats(t, 1e-6 * (src - dev_real_ns))
    out['driver_latency_delivered'] = timing_stats(t, 1e-6 * (rcv - dev_real_ns))
    # split at the rig's write(): its own lateness (wake-up, plant, encode) and the rest
    # (the pty's hand-off, the driver's reader and publish): the latter is what the C pty
    # floor (write -> read, a SCHED_FIFO reader) bounds
    w_real = np.array([written[m.seq] + off_ns if m.seq in written else -1
                       for m in msgs])
    has = w_real > 0
    out['rig_write_lateness'] = timing_stats(t[has], 1e-6 * (w_real - dev_real_ns)[has])
    out['driver_after_write'] = timing_stats(t[has], 1e-6 * (src - w_real)[has])
    seqs = [m.seq for m in msgs]
    out['driver_samples'] = {'received': len(msgs), 'expected': int(round(rate * wall)),
                             'seq_gaps': sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1),
                             'rig_reset_during_run': boot_after != t_boot}
    out['load_average_1min_after'] = round(os.getloadavg()[0], 2)
    return out


def worst_window(node: dict, floor: dict) -> dict:
    """The node's worst 1 s window beside the SCHED_FIFO floor's same window (both start with
    the measurement), and the largest excess of a window over the floor's same window: a window
    where the floor itself was late by milliseconds is the machine's (a hypervisor or kernel
    stall stops every thread, the floor's too), not the node's."""
    nw, fw = node.get('window_p99_ms') or [], floor.get('window_p99_ms') or []
    pairs = [(w, a, fw[w] if w < len(fw) else None) for w, a in enumerate(nw) if a is not None]
    if not pairs:
        return {}
    w, a, f = max(pairs, key=lambda x: x[1])
    excess = [a_ - f_ for _, a_, f_ in pairs if f_ is not None]
    return {'p99_ms': a, 'at_s': w, 'floor_p99_ms': f,
            'excess_over_floor_ms': round(max(excess), 3) if excess else None}


def headline(r: dict) -> dict:
    """The run's figures against its SCHED_FIFO floor and the targets of #13."""
    fl = r['floor_fifo']['p99_ms']
    s = r.get('sim_delay', {}).get('p99_ms')
    d = r['driver_latency'].get('p99_ms')
    worst = max(x for x in (r.get('sim_delay', {}).get('p99_ms_worst_window'),
                            r['driver_latency'].get('p99_ms_worst_window')) if x is not None)
    h = {'sim_delay_p99_ms': s, 'driver_latency_p99_ms': d, 'floor_p99_ms': fl,
         'floor_normal_p99_ms': r['floor_normal']['p99_ms'],
         'floor_pty_p99_ms': r['floor_pty_fifo']['p99_ms'], 'floor_above_1ms': fl > 1.0,
         'driver_after_write_p99_ms': r.get('driver_after_write', {}).get('p99_ms'),
         'twin_after_rig_p99_ms': r.get('twin_after_rig', {}).get('p99_ms'),
         'twin_after_arrival_p99_ms': r.get('twin_after_arrival', {}).get('p99_ms'),
         'rig_write_lateness_p99_ms': r.get('rig_write_lateness', {}).get('p99_ms'),
         'worst_window_p99_ms': worst, 'steal_percent': r.get('steal_percent'),
         'worst_window': {k: worst_window(r.get(k, {}), r['floor_fifo'])
                          for k in ('sim_delay', 'driver_latency')},
         'sim_cpu_percent': r['cpu_percent'].get('sim_node'),
         'sim_cpu_in_reference_samples': r.get('sim_cpu_in_reference_samples'),
         'reference_sample_us': [r.get('reference_sample_us_before'),
                                 r.get('reference_sample_us_after')],
         'driver_cpu_percent': r['cpu_percent'].get('driver_node'),
         'graph_cpu_percent': round(sum(v for k, v in r['cpu_percent'].items()
                                        if not k.startswith('hog')), 1),
         # #23: the five nodes and the hardware-free rig, without the bench's probe
         'graph_cpu_without_probe_percent': round(sum(
             v for k, v in r['cpu_percent'].items() if not k.startswith('hog')
             and k != 'probe'), 1),
         'cpu_percent': r['cpu_percent'],
         'rclpy_floor_cpu_percent': r.get('rclpy_floor_cpu_percent'),
         'over_rclpy_floor': r.get('over_rclpy_floor'),
         'bag_rate_hz': r.get('bag_rate_hz')}
    # the graph (probe and stand-in rig included) against the machine: near its capacity,
    # normal-priority tasks starve and the kernel's fair server then preempts real-time threads
    h['graph_share_of_machine_percent'] = round(h['graph_cpu_percent'] / (os.cpu_count() or 1),
                                                1)
    h['graph_near_capacity'] = h['graph_share_of_machine_percent'] > 80.0
    if fl > 1.0:
        h['ratio_to_floor'] = {'sim': round(s / fl, 2) if s else None,
                               'driver': round(d / fl, 2) if d else None}
    return h


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=30.0, help='measured seconds per run')
    ap.add_argument('--warm', type=float, default=3.0, help='seconds flapping before measuring')
    ap.add_argument('--rates', type=int, nargs='+', default=[500, 1000])
    ap.add_argument('--modes', nargs='+', default=['default', 'realtime'],
                    choices=['default', 'realtime'])
    ap.add_argument('--priority', type=int, default=None,
                    help='realtime_priority of the real-time mode (default: batwing-run '
                         '--realtime\'s)')
    ap.add_argument('--suspects', nargs='*', default=None, choices=sorted(SUSPECTS),
                    metavar='NAME', help='also one real-time run per suspect of the tail, '
                    f'taken away (no names: all of {", ".join(SUSPECTS)})')
    ap.add_argument('--suspect-rate', type=int, default=1000)
    ap.add_argument('--hogs', type=int, default=0,
                    help='busy processes at normal priority beside the graph in every run')
    ap.add_argument('--keep', action='store_true', help='keep the run folders (logs, bags)')
    ap.add_argument('--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                    help='an extra -p for one node in every run (e.g. the code before a change: '
                    'recorder_node:drain_period_s:=0.005)')
    ap.add_argument('--rig-args', default='', metavar='ARGS',
                    help='extra options of the hardware-free rig in every run (e.g. '
                    '"--lead-us 1000": it computes each sample 1 ms before it is due)')
    ap.add_argument('--no-rclpy-floor', action='store_true',
                    help='skip the rclpy floor after each run (bench/_rclpy_floor.py)')
    args = ap.parse_args()
    EXTRA_PARAMS.extend(args.param)
    EXTRA_RIG_ARGS.extend(args.rig_args.split())
    from batwing_bringup.main_job import REALTIME_PRIORITY
    prio = args.priority or REALTIME_PRIORITY
    domain = int(os.environ.get('BATWING_BENCH_DOMAIN') or os.environ.get('ROS_DOMAIN_ID')
                 or 39)
    from batwing_bringup.main_job import realtime_priority_of
    out: dict = {'bench': 'graph_timing', 'duration_s': args.duration, 'flap_hz': FLAP_HZ,
                 'realtime_priority': {n: realtime_priority_of(n, prio)
                                       for n in ('driver_node', 'sim_node')},
                 'rig_priority': RIG_PRIORITY, 'floor_priority': FLOOR_PRIORITY,
                 'ros_domain_id': domain, 'cpus': os.cpu_count(), 'hogs': args.hogs,
                 'load_average_1min_before': round(os.getloadavg()[0], 2)}
    runs: dict = {}
    heads: dict = {}         # headline(run), once per run
    for mode in args.modes:
        out[mode] = {}
        for rate in args.rates:
            r = run_graph(rate, prio if mode == 'realtime' else 0, args.duration, args.warm,
                          domain, keep=args.keep, hogs=args.hogs,
                          floor=not args.no_rclpy_floor)
            runs[(mode, rate)] = r
            h = heads[(mode, rate)] = headline(r)
            out[mode][f'{rate}hz'] = dict(h, detail=r)
            print(f'{mode} {rate} Hz: {json.dumps(h)}', file=sys.stderr, flush=True)
        hs = [heads[(mode, rate)] for rate in args.rates]
        for key in ('sim_delay_p99_ms', 'driver_latency_p99_ms', 'floor_p99_ms',
                    'floor_normal_p99_ms', 'floor_pty_p99_ms', 'worst_window_p99_ms',
                    'driver_after_write_p99_ms', 'rig_write_lateness_p99_ms',
                    'twin_after_rig_p99_ms', 'twin_after_arrival_p99_ms'):
            vals = [h[key] for h in hs if h[key] is not None]
            out[mode][key] = max(vals) if vals else None
        out[mode]['floor_above_1ms'] = any(h['floor_above_1ms'] for h in hs)
    # #23: the graph's CPU (without the probe) and default mode's tail at 1 kHz
    t23: dict = {}
    for (mode, rate), h in heads.items():
        key = f'{mode}_{rate}hz'
        cap = {500: 50.0, 1000: 90.0}.get(rate)
        if cap is not None:
            t23[f'{key}_graph_under_{cap:g}_percent'] = h['graph_cpu_without_probe_percent'] < cap
        if mode == 'default' and rate == 1000:
            r = runs[(mode, rate)]
            for node, k in (('sim', 'sim_delay'), ('driver', 'driver_latency')):
                st = r.get(k, {})
                if st.get('n'):
                    t23[f'{key}_{node}_p99_under_2ms'] = st['p99_ms'] < 2.0
                    t23[f'{key}_{node}_worst_window_under_5ms'] = st['p99_ms_worst_window'] < 5.0
    out['targets_issue23'] = t23
    if 'realtime' in args.modes:
        tg = {}
        for rate in args.rates:
            r = runs[('realtime', rate)]
            fl = r['floor_fifo']['p99_ms']
            t: dict = {}
            for node, key in (('sim', 'sim_delay'), ('driver', 'driver_latency')):
                st = r.get(key, {})
                if not st.get('n'):
                    continue
                t[f'{node}_within_1ms_of_floor'] = st['p99_ms'] <= fl + 1.0
                t[f'{node}_under_2ms'] = (st['p99_ms'] < 2.0 if fl < 1.0 else
                                          'n/a (floor >= 1 ms)')
                ww = worst_window(st, r['floor_fifo'])
                if st['p99_ms_worst_window'] < 5.0:
                    t[f'{node}_worst_window_under_5ms'] = True
                elif ww.get('floor_p99_ms') is not None and ww['floor_p99_ms'] > 1.0:
                    # the machine stalled in that window: the floor's own p99 there is the figure
                    t[f'{node}_worst_window_under_5ms'] = (
                        f'n/a (the floor\'s p99 was {ww["floor_p99_ms"]} ms in that window; '
                        f'excess over the floor, worst window: {ww["excess_over_floor_ms"]} ms)')
                else:
                    t[f'{node}_worst_window_under_5ms'] = False
                excess = ww.get('excess_over_floor_ms')
                t[f'{node}_worst_window_excess_under_5ms'] = excess is not None and excess < 5.0
            t['driver_within_1ms_of_pty_floor'] = (
                r['driver_latency'].get('p99_ms', 1e9) <= r['floor_pty_fifo']['p99_ms'] + 1.0)
            if rate == 500 and r['cpu_percent'].get('sim_node') is not None:
                t['sim_cpu_under_30_percent'] = r['cpu_percent']['sim_node'] < 30.0
            # beside the targets, not instead of them: a miss near capacity is a machine
            # slower than this graph needs at that hour (reference_sample_us says how slow)
            h = heads[('realtime', rate)]
            t['graph_share_of_machine_percent'] = h['graph_share_of_machine_percent']
            t['graph_near_capacity'] = h['graph_near_capacity']
            tg[f'{rate}hz'] = t
        out['targets_realtime'] = tg
    if args.suspects is not None:
        rate = args.suspect_rate
        base = runs.get(('realtime', rate)) or run_graph(rate, prio, args.duration, args.warm,
                                                         domain, keep=args.keep,
                                                         hogs=args.hogs)
        bh = headline(base)
        sus = {'rate_hz': rate, 'full_graph': {k: bh[k] for k in (
            'sim_delay_p99_ms', 'driver_latency_p99_ms', 'floor_p99_ms', 'worst_window_p99_ms')}}
        for name in args.suspects or SUSPECTS:
            variant = SUSPECTS[name]
            h = headline(run_graph(rate, prio, args.duration, args.warm, domain, variant,
                                   args.keep, args.hogs))
            sus[name] = {k: h[k] for k in ('sim_delay_p99_ms', 'driver_latency_p99_ms',
                                           'floor_p99_ms', 'floor_pty_p99_ms',
                                           'driver_after_write_p99_ms',
                                           'rig_write_lateness_p99_ms', 'worst_window_p99_ms',
                                           'sim_cpu_percent', 'driver_cpu_percent',
                                           'sim_cpu_in_reference_samples',
                                           'graph_cpu_percent', 'graph_near_capacity',
                                           'bag_rate_hz')}
            sus[name]['change_ms'] = {
                k: round(h[k] - bh[k], 3) if h[k] is not None and bh[k] is not None else None
                for k in ('sim_delay_p99_ms', 'driver_latency_p99_ms', 'floor_p99_ms')}
            print(f'suspect {name}: {json.dumps(sus[name])}', file=sys.stderr, flush=True)
        out['suspects'] = sus
    out['load_average_1min_after'] = round(os.getloadavg()[0], 2)
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
