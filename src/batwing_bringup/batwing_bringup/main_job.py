"""batwing-run: the whole graph for a set time, then the bag and its offline analysis report.

    batwing-run [--duration S] [--port DEV] [--out DIR] [--no-report] [--realtime [PRIO]]

starts, each as its own process (the installed executables, as ``ros2 run`` would, each with
``--ros-args --params-file <share>/config/<file>.yaml``): recorder_node, driver_node (the
hardware-free rig unless ``--port`` names a board), sim_node, analysis_node and flap_profile
(the flap-command profile of config/main_job.yaml). It prints a progress line every second
(time, commanded and measured frequency, rig samples, rig link state, messages recorded), stops
``--duration`` seconds after the graph is ready (the first flap command, sent once the driver's
link is up and the twin listens) or on Ctrl-C (SIGINT to every child, a wait, SIGKILL for
stragglers), and leaves ``<out>/<timestamp>/bag`` (rosbag2, MCAP) and
``<out>/<timestamp>/report`` (batwing-analyze figures and analysis.json, plus
summary.txt/summary.json; the summary is also printed).

Exit status: 0 on a complete run, 1 if a node failed or the bag is missing, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
from datetime import datetime
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Sequence

import yaml

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
LINK_NAMES = {0: 'DOWN', 1: 'CONNECTING', 2: 'UP', 3: 'TIMEOUT'}
#: Nodes whose sample-paced thread --realtime puts at SCHED_FIFO (batwing_common.realtime), and
#: their priority relative to --realtime's: the rig's link above the twin, so that a twin that
#: cannot keep up (it then takes a whole core) never delays the driver's reader
REALTIME_NODES = {'driver_node': 0, 'sim_node': -10}
REALTIME_PRIORITY = 40     # below the IRQ threads (50) of a PREEMPT_RT kernel
#: Under --realtime the graph's other nodes (recorder, analysis, profile) run, whole process, at
#: this SCHED_FIFO priority: below every paced thread, above the machine's normal load, so that
#: the recorder keeps up (at normal priority under real-time threads and load it lost half the
#: 1 kHz samples: bench/graph_timing.py, bag_rate_hz)
REALTIME_GRAPH_PRIORITY = 5


def realtime_priority_of(node: str, priority: int) -> int:
    """The realtime_priority parameter of ``node`` under ``--realtime priority`` (0: off)."""
    if priority <= 0 or node not in REALTIME_NODES:
        return 0
    return max(1, priority + REALTIME_NODES[node])


class JobError(RuntimeError):
    """The job cannot start or complete (names the missing executable, file or node)."""


# --- locating installed things (AMENT_PREFIX_PATH, as ros2 run does) -----------------------
def prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def find_executable(package: str, name: str) -> Path:
    """``<prefix>/lib/<package>/<name>`` for the first prefix that has it."""
    for prefix in prefixes():
        path = prefix / 'lib' / package / name
        if path.is_file() and os.access(path, os.X_OK):
            return path
    raise JobError(f'executable {package}/{name} not found under AMENT_PREFIX_PATH '
                   f'(build the workspace and source scripts/env.sh)')


def find_share(package: str) -> Path | None:
    for prefix in prefixes():
        path = prefix / 'share' / package
        if path.is_dir():
            return path
    return None


def find_params_file(package: str, node: str) -> Path | None:
    """The YAML file in ``share/<package>/config`` with a section for ``node``."""
    share = find_share(package)
    if share is None or not (share / 'config').is_dir():
        return None
    candidates = sorted((share / 'config').glob('*.yaml'))
    short = node.removesuffix('_node')
    candidates.sort(key=lambda p: (p.stem not in (node, short), p.name))
    for path in candidates:
        try:
            doc = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        if isinstance(doc, dict) and (node in doc or f'/{node}' in doc):
            section = doc.get(node, doc.get(f'/{node}'))
            if isinstance(section, dict) and 'ros__parameters' in section:
                return path
    return None


# --- configuration ----------------------------------------------------------------------
@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    name: str


@dataclass(frozen=True)
class JobConfig:
    duration_s: float = 15.0
    stop_timeout_s: float = 10.0
    progress_period_s: float = 1.0
    startup_timeout_s: float = 120.0
    nodes: tuple[NodeSpec, ...] = ()
    config_file: Path | None = None

    @classmethod
    def load(cls, path: Path | None) -> JobConfig:
        if path is None:
            share = find_share('batwing_bringup')
            path = share / 'config' / 'main_job.yaml' if share else None
        if path is None or not path.is_file():
            raise JobError(f'main job configuration {path} not found')
        doc = yaml.safe_load(path.read_text()) or {}
        job = (doc.get('batwing_run') or {}).get('ros__parameters') or {}
        nodes = []
        for entry in job.get('nodes', []):
            pkg, _, exe = str(entry).partition('/')
            if not pkg or not exe:
                raise JobError(f'{path}: batwing_run.nodes entry {entry!r} is not '
                               f'package/executable')
            nodes.append(NodeSpec(pkg, exe, exe))
        if not nodes:
            raise JobError(f'{path}: batwing_run.nodes is empty')
        return cls(float(job.get('duration_s', 15.0)), float(job.get('stop_timeout_s', 10.0)),
                   float(job.get('progress_period_s', 1.0)),
                   float(job.get('startup_timeout_s', 120.0)), tuple(nodes), path)


# --- child processes ------------------------------------------------------------------------
@dataclass
class Child:
    spec: NodeSpec
    cmd: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    params_file: Path | None = None
    returncode: int | None = None
    killed: bool = False
    sched_fifo: int = 0        # > 0: the whole process at this SCHED_FIFO priority (--realtime)
    _log: Any = field(default=None, repr=False)

    def start(self, env: dict[str, str]) -> None:
        self._log = self.log_path.open('wb')
        self.proc = subprocess.Popen(self.cmd, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        if self.sched_fifo:
            # set on the process just exec'd, before its interpreter has started a thread:
            # every thread it starts inherits it
            try:
                os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO,
                                      os.sched_param(self.sched_fifo))
            except OSError as exc:
                print(f'batwing-run: WARNING: {self.spec.name} not at SCHED_FIFO '
                      f'{self.sched_fifo} ({exc.strerror}); it runs at normal priority',
                      file=sys.stderr, flush=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        """SIGINT/SIGTERM to the node only (it stops what it started, e.g. the driver its
        hardware-free rig, as under ros2 launch); SIGKILL to its whole process group."""
        if not self.alive():
            return
        try:
            if sig == signal.SIGKILL:
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def finish(self) -> None:
        if self.proc is not None:
            self.returncode = self.proc.poll()
        if self._log is not None:
            self._log.close()

    def tail(self, n: int = 15) -> str:
        try:
            return '\n'.join(self.log_path.read_text(errors='replace').splitlines()[-n:])
        except OSError:
            return ''


def build_children(cfg: JobConfig, run_dir: Path, port: str | None,
                   frequency_hz: float | None = None,
                   record_exclude: str | None = None,
                   realtime_priority: int = 0) -> list[Child]:
    logs = run_dir / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    children = []
    for spec in cfg.nodes:
        exe = find_executable(spec.package, spec.executable)
        if spec.executable == 'flap_profile':
            params = cfg.config_file
        else:
            params = find_params_file(spec.package, spec.name)
        cmd = [str(exe), '--ros-args']
        if params is not None:
            cmd += ['--params-file', str(params)]
        if spec.executable == 'recorder_node':
            files = [str(c) for c in (find_params_file(s.package, s.name) for s in cfg.nodes)
                     if c is not None] + [str(cfg.config_file)]
            cmd += ['-p', f'output:={run_dir / "bag"}',
                    '-p', f'metadata_files:=[{",".join(files)}]']
            if record_exclude:
                cmd += ['-p', f'exclude_regex:={record_exclude}']
        if spec.executable == 'driver_node' and port:
            cmd += ['-p', f'port:={port}']
        prio = realtime_priority_of(spec.executable, realtime_priority)
        if prio:
            cmd += ['-p', f'realtime_priority:={prio}']
        if spec.executable == 'flap_profile':
            names = [s.name for s in cfg.nodes if s.name in ('driver_node', 'sim_node')]
            cmd += ['-p', f'wait_for_nodes:=[{",".join(names) or chr(39) * 2}]']
            if 'driver_node' not in names:
                cmd += ['-p', 'wait_for_rig_link:=false']
            if frequency_hz is not None:
                cmd += ['-p', 't_s:=[0.0]', '-p', f'frequency_hz:=[{frequency_hz!r}]',
                        '-p', 'ramp_s:=[1.0]', '-p', 'stop_after_s:=0.0']
        fifo = (REALTIME_GRAPH_PRIORITY if realtime_priority and spec.executable not in
                REALTIME_NODES else 0)
        children.append(Child(spec, cmd, logs / f'{spec.name}.log', params_file=params,
                              sched_fifo=fifo))
    return children


def stop_children(children: Sequence[Child], timeout_s: float,
                  first: Sequence[str] = ('flap_profile',)) -> None:
    """SIGINT every child (the command source first), wait, SIGKILL stragglers."""
    for c in children:
        if c.spec.name in first:
            c.signal(signal.SIGINT)
    for c in children:
        if c.spec.name not in first:
            c.signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for c in children:
        if c.proc is None:
            continue
        try:
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.signal(signal.SIGKILL)
            c.killed = True
            c.proc.wait(timeout=5)
        c.finish()


# --- progress (the job's own node) ---------------------------------------------------------
class Progress:
    """Subscribes to rig status, flap commands and diagnostics; formats one line."""

    def __init__(self, expected_nodes: Sequence[str] = ()) -> None:
        import rclpy
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from batwing_common.qos import COMMANDS, STATUS
        rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
        from batwing_msgs.msg import FlapCommand, RigStatus
        from diagnostic_msgs.msg import DiagnosticArray
        self.node = Node('batwing_run')
        self.expected = list(expected_nodes)
        self.rig: Any = None
        self.command: Any = None
        self.command_at: float | None = None
        self.recorder: dict[str, str] = {}
        self.node.create_subscription(RigStatus, '/batwing/rig_status',
                                      lambda m: setattr(self, 'rig', m), STATUS)
        self.node.create_subscription(FlapCommand, '/batwing/flap_command', self._on_command,
                                      COMMANDS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 (shutting down)
                break

    def _on_command(self, msg: Any) -> None:
        self.command = msg
        if self.command_at is None:
            self.command_at = time.monotonic()

    def nodes_seen(self) -> str:
        try:
            names = set(self.node.get_node_names())
        except Exception:  # noqa: BLE001
            return '?'
        return ', '.join(f'{n}{"" if n in names else " (not yet)"}' for n in self.expected)

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name == 'recorder_node':
                self.recorder = {kv.key: kv.value for kv in st.values}

    def line(self, t_s: float, duration_s: float) -> str:
        cmd = self.command
        f_cmd = (f'{cmd.frequency_hz:4.2f} Hz' if cmd is not None and cmd.enable else
                 ('stop' if cmd is not None else '-'))
        rig = self.rig
        if rig is not None:
            rig_txt = (f'f_meas {rig.measured_frequency_hz:4.2f} Hz  rig {rig.frames_received:7d}'
                       f' frames ({rig.sample_rate_hz:5.1f}/s)  link '
                       f'{LINK_NAMES.get(rig.link_state, rig.link_state)}'
                       + (' (hardware-free)' if rig.hardware_free else ''))
        else:
            rig_txt = 'rig: no status yet'
        rec = self.recorder
        rec_txt = (f'  recorded {rec.get("messages", "?")} msgs ({rec.get("rate_msg_per_s", "?")}'
                   f'/s)' if rec else '')
        return f't {t_s:5.1f}/{duration_s:.0f} s  f_cmd {f_cmd}  {rig_txt}{rec_txt}'

    def close(self) -> None:
        import rclpy
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown()


# --- the bag, the report, the summary ----------------------------------------------------------
def topic_rates(bag: Path) -> dict[str, tuple[int, float | None]]:
    """Per topic: message count and mean rate over its own span (first to last message)."""
    from rosbags.rosbag2 import Reader
    spans: dict[str, list[int]] = {}
    with Reader(bag) as reader:
        for conn, t_ns, _ in reader.messages():
            s = spans.setdefault(conn.topic, [t_ns, t_ns, 0])
            s[0], s[1], s[2] = min(s[0], t_ns), max(s[1], t_ns), s[2] + 1
    return {name: (n, (n - 1) / ((t1 - t0) / 1e9) if n > 1 and t1 > t0 else None)
            for name, (t0, t1, n) in spans.items()}


def bag_summary(bag: Path) -> dict[str, Any]:
    """Counts, rates (over each topic's span) and size of the bag."""
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    duration = meta['duration']['nanoseconds'] / 1e9
    rates = topic_rates(bag)
    topics = {}
    for t in meta['topics_with_message_count']:
        name = t['topic_metadata']['name']
        rate = rates.get(name, (0, None))[1]
        topics[name] = {'type': t['topic_metadata']['type'], 'count': t['message_count'],
                        'rate_hz': round(rate, 2) if rate else None}
    size = sum(f.stat().st_size for f in bag.iterdir() if f.is_file())
    return {'path': str(bag), 'duration_s': round(duration, 3),
            'message_count': meta['message_count'], 'size_bytes': size, 'topics': topics,
            'custom_data_keys': sorted((meta.get('custom_data') or {}).keys())}


def run_report(bag: Path, report: Path, env: dict[str, str]) -> tuple[int, str]:
    """batwing-analyze BAG --out REPORT; (exit status, output)."""
    try:
        exe = find_executable('batwing_analysis', 'batwing-analyze')
    except JobError as exc:
        return EXIT_FAILED, str(exc)
    params = find_params_file('batwing_analysis', 'analysis_node')
    cmd = [str(exe), str(bag), '--out', str(report)]
    if params is not None:
        cmd += ['--params', str(params)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    return out.returncode, (out.stdout + out.stderr).strip()


def format_summary(doc: dict[str, Any]) -> str:
    lines = [f"batwing-run {doc['status']}: {doc['run_dir']}",
             f"  ran {doc['ran_s']:.1f} s (asked {doc['duration_s']:.1f} s), stopped in "
             f"{doc['stop_s']:.2f} s; nodes: " + ', '.join(
                 f"{n['name']}={n['returncode']}" + (' (killed)' if n['killed'] else '')
                 for n in doc['nodes'])]
    bag = doc.get('bag')
    if bag:
        lines.append(f"  bag {bag['path']}: {bag['message_count']} messages, "
                     f"{bag['duration_s']:.1f} s, {bag['size_bytes'] / 1e6:.2f} MB")
        for name, t in sorted(bag['topics'].items()):
            lines.append(f"    {name:38s} {t['count']:7d}  {t['rate_hz'] or 0:8.2f} Hz  "
                         f"{t['type']}")
    if doc.get('report'):
        lines.append(f"  report {doc['report']} (batwing-analyze exit {doc['report_status']})")
        for ln in (doc.get('report_output') or '').splitlines()[-8:]:
            lines.append(f'    {ln}')
    for problem in doc.get('problems', []):
        lines.append(f'  PROBLEM: {problem}')
    return '\n'.join(lines)


# --- main ---------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='batwing-run', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=None,
                    help='run this long [s] (default: batwing_run.duration_s of the config)')
    ap.add_argument('--port', default=None,
                    help='serial device of a board (default: the hardware-free rig)')
    ap.add_argument('--out', type=Path, default=Path('runs'),
                    help='directory for the run folders (default: ./runs)')
    ap.add_argument('--config', type=Path, default=None,
                    help='main job YAML (default: the installed config/main_job.yaml)')
    ap.add_argument('--frequency', type=float, default=None, metavar='HZ',
                    help='flap at this one frequency instead of the configured profile')
    ap.add_argument('--record-exclude', default=None, metavar='REGEX',
                    help='topics the recorder leaves out (its exclude_regex)')
    ap.add_argument('--skip', nargs='+', default=[], metavar='NODE',
                    help='do not start these nodes (e.g. sim_node for a rig-only run)')
    ap.add_argument('--realtime', type=int, nargs='?', const=REALTIME_PRIORITY, default=0,
                    metavar='PRIO',
                    help='real-time mode: the driver\'s serial reader at SCHED_FIFO PRIO '
                         f'(default {REALTIME_PRIORITY}), the twin\'s publisher thread at PRIO '
                         f'{REALTIME_NODES["sim_node"]}, their executor and DDS threads one '
                         'below, memory locked, short GIL switch interval (needs CAP_SYS_NICE '
                         'or an rtprio limit; refused: a warning and normal scheduling)')
    ap.add_argument('--no-report', action='store_true', help='skip the offline analysis')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    args = ap.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        ap.error(f'--duration must be > 0, got {args.duration}')
    if not 0 <= args.realtime <= 99:
        ap.error(f'--realtime priority must be in 0..99 (0: off), got {args.realtime}')
    if args.frequency is not None and not 0 < args.frequency <= 50:
        ap.error(f'--frequency must be in (0, 50] Hz, got {args.frequency}')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        cfg = JobConfig.load(args.config)
        duration = args.duration if args.duration is not None else cfg.duration_s
        run_dir = (args.out / datetime.now().strftime('%Y%m%d-%H%M%S')).resolve()
        suffix = 1
        while run_dir.exists():
            run_dir = run_dir.with_name(run_dir.name.split('.')[0] + f'.{suffix}')
            suffix += 1
        unknown = set(args.skip) - {n.name for n in cfg.nodes}
        if unknown:
            raise JobError(f'--skip {sorted(unknown)}: not nodes of the job '
                           f'({[n.name for n in cfg.nodes]})')
        cfg = replace(cfg, nodes=tuple(n for n in cfg.nodes if n.name not in args.skip))
        children = build_children(cfg, run_dir, args.port, args.frequency,
                                  args.record_exclude, args.realtime)
    except JobError as exc:
        print(f'batwing-run: {exc}', file=sys.stderr)
        return EXIT_FAILED
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'

    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    problems: list[str] = []
    print(f'batwing-run: {run_dir} (ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}, '
          f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; rig: {args.port or "hardware-free"}; '
          f'{duration:.0f} s; Ctrl-C stops)', flush=True)
    progress = Progress([c.spec.name for c in children])
    t_start: float | None = None
    try:
        for c in children:
            c.start(env)
            print(f'  started {c.spec.name} (pid {c.proc.pid})'
                  + (f' with {c.params_file}' if c.params_file else ' (no params file)'),
                  flush=True)
        t_launch = time.monotonic()
        t_start = None  # the run's clock starts with the first flap command (graph ready)
        has_profile = any(c.spec.name == 'flap_profile' for c in children)
        next_line = t_launch + cfg.progress_period_s
        while not stop.is_set():
            now = time.monotonic()
            if t_start is None:
                ready = (progress.command_at is not None if has_profile
                         else now - t_launch >= 5.0)
                if ready:
                    t_start = now
                    print(f'batwing-run: graph ready after {now - t_launch:.1f} s; running '
                          f'{duration:.0f} s', flush=True)
                elif now - t_launch > cfg.startup_timeout_s:
                    problems.append(f'graph not ready (no flap command) after '
                                    f'{cfg.startup_timeout_s:.0f} s; nodes seen: '
                                    f'{progress.nodes_seen()}')
                    break
            elif now - t_start >= duration:
                break
            dead = [c for c in children if not c.alive()]
            if dead:
                for c in dead:
                    problems.append(f'{c.spec.name} exited early with {c.proc.returncode}:\n'
                                    f'{c.tail()}')
                break
            if now >= next_line:
                if not args.quiet:
                    if t_start is None:
                        print(f'starting {now - t_launch:5.1f} s: nodes up '
                              f'{progress.nodes_seen()}', flush=True)
                    else:
                        print(progress.line(now - t_start, duration), flush=True)
                next_line += cfg.progress_period_s
            stop.wait(min(0.1, max(0.0, next_line - now)))
    finally:
        ran = time.monotonic() - t_start if t_start is not None else 0.0
        t_stop = time.monotonic()
        print('batwing-run: stopping the graph', flush=True)
        stop_children(children, cfg.stop_timeout_s)
        stop_s = time.monotonic() - t_stop
        progress.close()
        for s, h in old.items():
            signal.signal(s, h)

    for c in children:
        if c.killed:
            problems.append(f'{c.spec.name} did not stop within {cfg.stop_timeout_s} s '
                            f'(killed)')
        elif c.returncode not in (0, None) and not any(c.spec.name in p for p in problems):
            problems.append(f'{c.spec.name} exited with {c.returncode}:\n{c.tail()}')
    doc: dict[str, Any] = {
        'run_dir': str(run_dir), 'duration_s': duration, 'ran_s': round(ran, 2),
        'stop_s': round(stop_s, 2), 'port': args.port or '',
        'nodes': [{'name': c.spec.name, 'returncode': c.returncode, 'killed': c.killed,
                   'log': str(c.log_path)} for c in children]}
    bag = run_dir / 'bag'
    if bag.is_dir() and not (bag / 'metadata.yaml').exists():
        from batwing_bringup.recover import recover_bag
        try:
            recover_bag(bag)
            problems.append('the recorder did not close the bag; recovered it')
        except Exception as exc:  # noqa: BLE001
            problems.append(f'bag not recoverable: {exc}')
    if (bag / 'metadata.yaml').exists():
        doc['bag'] = bag_summary(bag)
        if not args.no_report:
            report = run_dir / 'report'
            status, output = run_report(bag, report, env)
            doc.update(report=str(report), report_status=status, report_output=output)
            if status != 0:
                problems.append(f'batwing-analyze failed ({status})')
    else:
        problems.append(f'no bag at {bag}')
    doc['problems'] = problems
    doc['status'] = 'complete' if not problems else 'with problems'
    text = format_summary(doc)
    report_dir = run_dir / 'report'
    report_dir.mkdir(parents=True, exist_ok=True)
    (report_dir / 'summary.txt').write_text(text + '\n')
    (report_dir / 'summary.json').write_text(json.dumps(doc, indent=1))
    print(text, flush=True)
    return EXIT_OK if not problems else EXIT_FAILED


if __name__ == '__main__':
    sys.exit(main())
