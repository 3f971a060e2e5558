"""batwing-run: the whole graph for a set time, then the bag and its offline analysis report.

    batwing-run [--duration S] [--port DEV] [--out DIR] [--domain N] [--no-report]
                [--realtime [PRIO]] [--viewer] [--profile NAME] [--plant-set KEY=VALUE]

starts, each as its own process (the installed executables, as ``ros2 run`` would, each with
``--ros-args --params-file <share>/config/<file>.yaml``): recorder_node, driver_node (the
hardware-free rig unless ``--port`` names a board), sim_node, analysis_node and flap_profile
(the flap-command profile of config/main_job.yaml). Before starting anything it listens on its
ROS domain for ``domain_probe_s`` and refuses (one line) if another batwing graph is there. It
prints a progress line every second (time, commanded and measured frequency, rig samples, rig
link state, messages recorded), stops ``--duration`` seconds after the graph is ready (the
first flap command, sent once the driver's link is up and the twin listens), on Ctrl-C, SIGTERM
or SIGHUP (SIGINT to every child, a wait, SIGKILL for stragglers), or at a fault: a node exits,
the rig link never comes up, the recorder reports ERROR. It leaves ``<out>/<timestamp>/bag``
(rosbag2, MCAP) and ``<out>/<timestamp>/report`` (batwing-analyze figures and analysis.json,
plus summary.txt/summary.json; the summary is also printed). Every node is tied to batwing-run
(:mod:`batwing_common.lifeline`): killed by SIGKILL, it takes them with it (SIGTERM each: the
driver stops the motors, the recorder closes the bag).

Exit status: 0 on a complete run, 1 on a problem (a PROBLEM line each) or a refused start,
2 on bad arguments (``--out`` unusable included).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from datetime import datetime
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Sequence

from batwing_bringup.graph import (  # noqa: F401 (re-exported: launch file, tests, tools)
    EXIT_FAILED, EXIT_OK, EXIT_USAGE, LINK_NAMES, LINK_UP, NAMESPACE, NAMESPACE_ARGS,
    REALTIME_GRAPH_PRIORITY,
    REALTIME_NODES, REALTIME_PRIORITY, Child, JobConfig, JobError, NodeSpec, realtime_priority_of,
    bag_summary, default_domain_id, find_executable, find_params_file, find_share,
    format_summary, link_problem, make_run_dir, other_graph, parse_domain_id, recorder_problem,
    refusal, rig_samples_recorded, stop_children, summary_files, viewer_url, write_files)


LINK_GRACE_S = 3.0    # [s] after the first flap command for a RigStatus with the link UP


def build_children(cfg: JobConfig, run_dir: Path, port: str | None,
                   frequency_hz: float | None = None,
                   record_exclude: str | None = None, *,
                   remote_driver: bool = False, profile_file: Path | None = None,
                   twin_params: Path | None = None, realtime_priority: int = 0) -> list[Child]:
    logs = run_dir / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    children = []
    for spec in cfg.nodes:
        exe = find_executable(spec.package, spec.executable)
        if spec.executable == 'flap_profile':
            params = cfg.config_file
        else:
            params = find_params_file(spec.package, spec.name)
        cmd = [str(exe), '--ros-args', *NAMESPACE_ARGS]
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
        if spec.executable == 'flap_profile' and profile_file is not None:
            cmd += ['--params-file', str(profile_file)]     # batwing-run --profile NAME
        if spec.executable == 'sim_node' and twin_params is not None:
            cmd += ['-p', f'params_file:={twin_params}', '-p', 'joint_damping_n_m_s:=-1.0']
        if spec.executable == 'flap_profile':
            names = [s.name for s in cfg.nodes if s.name in ('driver_node', 'sim_node')]
            if remote_driver:
                names.insert(0, 'driver_node')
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
        self.node = Node('batwing_run', namespace=NAMESPACE)
        self.expected = list(expected_nodes)
        self.rig: Any = None
        self.link_up_seen = False
        self.command: Any = None
        self.command_at: float | None = None
        self.recorder: dict[str, str] = {}
        self.recorder_level: int | None = None
        self.recorder_message = ''
        self.node.create_subscription(RigStatus, 'rig_status', self._on_status, STATUS)
        self.node.create_subscription(FlapCommand, 'flap_command', self._on_command,
                                      COMMANDS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.spin_error: str | None = None
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception as exc:  # noqa: BLE001
                if self._stop.is_set() or not self.node.context.ok():
                    break                      # shutting down
                if self.spin_error is None:    # a callback's bug: say it once, go on
                    self.spin_error = repr(exc)
                    print(f'batwing-run: progress callback failed: {exc!r}', file=sys.stderr,
                          flush=True)

    def _on_status(self, msg: Any) -> None:
        self.rig = msg
        if msg.link_state == LINK_UP:
            self.link_up_seen = True

    def _on_command(self, msg: Any) -> None:
        self.command = msg
        if self.command_at is None:
            self.command_at = time.monotonic()

    def node_names(self) -> list[str]:
        """Every node name on the domain (this job's own batwing_run included)."""
        return list(self.node.get_node_names())

    def other_graph(self, window_s: float, stop: threading.Event,
                    allowed: frozenset[str] = frozenset()) -> list[str]:
        """Listen ``window_s`` for discovery; the batwing nodes of another graph (as soon as
        one is seen; ``allowed`` ones expected on another host excepted), or an empty list."""
        deadline = time.monotonic() + window_s
        while True:
            others = other_graph(self.node_names(), allowed=allowed)
            if others or time.monotonic() >= deadline or stop.wait(0.1):
                return others

    def nodes_seen(self) -> str:
        try:
            names = set(self.node_names())
        except Exception:  # noqa: BLE001
            return '?'
        return ', '.join(f'{n}{"" if n in names else " (not yet)"}' for n in self.expected)

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name == 'recorder_node':
                self.recorder = {kv.key: kv.value for kv in st.values}
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                if self.recorder_level is None or level >= self.recorder_level:
                    self.recorder_level, self.recorder_message = level, st.message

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
    try:
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return EXIT_FAILED, str(exc)
    return out.returncode, (out.stdout + out.stderr).strip()


class Console:
    """stdout/stderr that outlive their terminal: after a hang-up (SIGHUP, EIO on write) or a
    closed pipe the job goes on silently and its summary still lands in the report folder."""

    def __init__(self) -> None:
        self.gone = False

    def say(self, text: str, err: bool = False) -> None:
        if self.gone:
            return
        try:
            print(text, file=sys.stderr if err else sys.stdout, flush=True)
        except OSError:
            self.gone = True


# --- main ---------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='batwing-run', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=None,
                    help='run this long [s] (default: batwing_run.duration_s of the config)')
    ap.add_argument('--port', default=None,
                    help='serial device of a board (default: the hardware-free rig)')
    ap.add_argument('--out', type=Path, default=Path('runs'),
                    help='directory for the run folders (default: ./runs)')
    ap.add_argument('--domain', default=None, metavar='N',
                    help='ROS_DOMAIN_ID for the job and its nodes (default: $ROS_DOMAIN_ID, '
                    'else (42 + uid) %% 102, one per user of the machine)')
    ap.add_argument('--config', type=Path, default=None,
                    help='main job YAML (default: the installed config/main_job.yaml)')
    ap.add_argument('--frequency', type=float, default=None, metavar='HZ',
                    help='flap at this one frequency instead of the configured profile')
    ap.add_argument('--record-exclude', default=None, metavar='REGEX',
                    help='topics the recorder leaves out (its exclude_regex)')
    ap.add_argument('--skip', nargs='+', default=[], metavar='NODE',
                    help='do not start these nodes (e.g. sim_node for a rig-only run)')
    ap.add_argument('--viewer', action='store_true',
                    help='also start foxglove_node and wing_tf_node: watch it live in Foxglove '
                    'or Lichtblick at the ws:// address printed')
    ap.add_argument('--remote-driver', action='store_true',
                    help='driver_node runs on another host (the rig PC, same ROS_DOMAIN_ID and '
                    'SUBNET discovery): not started here, expected on the domain')
    ap.add_argument('--profile', default='default', metavar='NAME',
                    help='flap profile: default (config/main_job.yaml) or an installed '
                    'config/profiles/NAME.yaml, e.g. identification (sets the default '
                    '--duration to its length + 2 s)')
    ap.add_argument('--plant-set', action='append', default=[], metavar='KEY=VALUE',
                    help='hardware-free rig: override one value of its plant (PLANT.md; '
                    'repeatable); handed over in $BATWING_PLANT_SET, not recorded')
    ap.add_argument('--twin-params', type=Path, default=None, metavar='FILE',
                    help='wing parameter file for sim_node (e.g. batwing-fit\'s params.yaml)')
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
    try:
        if args.domain is not None:
            args.domain = parse_domain_id(args.domain, '--domain')
        elif os.environ.get('ROS_DOMAIN_ID', '').strip():
            args.domain = parse_domain_id(os.environ['ROS_DOMAIN_ID'].strip(), 'ROS_DOMAIN_ID')
        else:
            args.domain = default_domain_id()
    except JobError as exc:
        ap.error(str(exc))
    return args


def job_options(args: argparse.Namespace) -> tuple[Path | None, str]:
    """--profile's file and --plant-set's checked entries (JobError: one line)."""
    from batwing_bringup.profile import ProfileError, profile_file
    try:
        path = profile_file(args.profile, find_share('batwing_bringup'))
    except ProfileError as exc:
        raise JobError(f'--profile: {exc}') from None
    if args.twin_params is not None and not args.twin_params.is_file():
        raise JobError(f'--twin-params {args.twin_params}: no such file')
    if not args.plant_set:
        return path, ''
    if args.port:
        raise JobError('--plant-set is for the hardware-free rig, not --port')
    from batwing_driver.rig import truth
    try:
        truth.load_plant(sets=args.plant_set)
    except truth.PlantSetError as exc:
        raise JobError(str(exc)) from None
    return path, ';'.join(args.plant_set)


def _rig_name(args: argparse.Namespace) -> str:
    if args.remote_driver:
        return 'driver_node on another host'
    return args.port or 'hardware-free'


def _plan(args: argparse.Namespace) -> tuple[JobConfig, list[Child], Path]:
    """The configuration, the run folder (created) and the children (not started)."""
    cfg = JobConfig.load(args.config)
    if args.viewer:
        cfg = cfg.with_viewer()
    unknown = set(args.skip) - {n.name for n in cfg.nodes}
    if unknown:
        raise JobError(f'--skip {sorted(unknown)}: not nodes of the job '
                       f'({[n.name for n in cfg.nodes]})')
    skip = set(args.skip) | ({'driver_node'} if args.remote_driver else set())
    cfg = replace(cfg, nodes=tuple(n for n in cfg.nodes if n.name not in skip))
    for spec in cfg.nodes:                       # a missing executable before any folder
        find_executable(spec.package, spec.executable)
    try:
        profile_path, args.plant_env = job_options(args)
    except JobError as exc:                      # a bad option value: usage error
        raise _UsageError(str(exc)) from None
    if profile_path is not None and args.duration is None:
        from batwing_bringup.profile import profile_file_length_s
        args.duration = profile_file_length_s(profile_path) + 2.0
    try:
        run_dir = make_run_dir(args.out, datetime.now().strftime('%Y%m%d-%H%M%S'))
    except JobError as exc:
        raise _UsageError(str(exc)) from None
    children = build_children(cfg, run_dir, args.port, args.frequency, args.record_exclude,
                              remote_driver=args.remote_driver, profile_file=profile_path,
                              twin_params=args.twin_params, realtime_priority=args.realtime)
    return cfg, children, run_dir


class _UsageError(JobError):
    """A bad argument found while planning (exit status 2)."""


def _remove_empty_run_dir(run_dir: Path) -> None:
    for d in (run_dir / 'logs', run_dir):
        try:
            d.rmdir()
        except OSError:
            pass


def _supervise(children: Sequence[Child], progress: Progress, cfg: JobConfig,
               args: argparse.Namespace, duration: float, stop: threading.Event,
               console: Console, problems: list[str]) -> float | None:
    """Run the graph until the duration, a stop signal or a fault; the run's start time."""
    t_launch = time.monotonic()
    t_start = None  # the run's clock starts with the first flap command (graph ready)
    has_profile = any(c.spec.name == 'flap_profile' for c in children)
    has_driver = args.remote_driver or any(c.spec.name == 'driver_node' for c in children)
    next_line = t_launch + cfg.progress_period_s
    while not stop.is_set():
        now = time.monotonic()
        if t_start is None:
            ready = (progress.command_at is not None if has_profile
                     else now - t_launch >= 5.0)
            if ready:
                t_start = now
                console.say(f'batwing-run: graph ready after {now - t_launch:.1f} s; running '
                            f'{duration:.0f} s')
            elif now - t_launch > cfg.startup_timeout_s:
                problems.append(f'graph not ready (no flap command) after '
                                f'{cfg.startup_timeout_s:.0f} s; nodes seen: '
                                f'{progress.nodes_seen()}')
                break
        elif now - t_start >= duration:
            break
        if has_driver and not progress.link_up_seen and (
                (t_start is not None and now - t_start > LINK_GRACE_S)
                or now - t_launch > cfg.link_timeout_s):
            # flap_profile starts once the link is up (or after its wait_timeout_s); the
            # RigStatus that showed it the link UP may reach this node a little later
            problems.append(link_problem(_rig_name(args), False, progress.rig))
            break
        rec = recorder_problem(progress.recorder_level, progress.recorder_message)
        if rec:
            problems.append(rec)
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
                    console.say(f'starting {now - t_launch:5.1f} s: nodes up '
                                f'{progress.nodes_seen()}')
                else:
                    console.say(progress.line(now - t_start, duration))
            next_line += cfg.progress_period_s
        stop.wait(min(0.1, max(0.0, next_line - now)))
    return t_start


def _bag_and_report(run_dir: Path, args: argparse.Namespace, env: dict[str, str],
                    doc: dict[str, Any], problems: list[str], link_up: bool) -> None:
    bag = run_dir / 'bag'
    if bag.is_dir() and not (bag / 'metadata.yaml').exists():
        from batwing_bringup.recover import recover_bag
        try:
            recover_bag(bag)
            problems.append('the recorder did not close the bag; recovered it')
        except Exception as exc:  # noqa: BLE001
            problems.append(f'bag not recoverable: {exc}')
    if not (bag / 'metadata.yaml').exists():
        problems.append(f'no bag at {bag}')
        return
    try:
        doc['bag'] = bag_summary(bag)
    except Exception as exc:  # noqa: BLE001 (a bag cut short by a full disk)
        problems.append(f'bag {bag} not readable: {exc}')
        return
    if args.no_report:
        return
    if not link_up:
        doc['notes'].append('no offline report: no rig data')
        return
    report = run_dir / 'report'
    status, output = run_report(bag, report, env)
    doc.update(report=str(report), report_status=status, report_output=output)
    if status != 0:
        problems.append(f'batwing-analyze failed ({status})')
    if args.twin_params is not None:
        _twin_residuals(bag, args.twin_params, doc)


def _twin_residuals(bag: Path, params: Path, doc: dict[str, Any]) -> None:
    """--twin-params: the rig's currents against the nominal twin and the twin on the file."""
    from batwing_fit.fit import compare_twins
    from batwing_fit.record import FitInputError, read_rig_bag
    try:
        nominal, on_file = compare_twins(read_rig_bag(bag), str(params))
    except (FitInputError, ValueError) as exc:
        doc['notes'].append(f'rig-vs-twin residuals not computed: {exc}')
        return
    doc['twin_residual_rms_a'] = {'nominal': nominal, 'twin_params': on_file}
    doc['notes'].append(f'rig vs twin current residual RMS (batwing_fit, steady dwells): '
                        f'nominal twin {nominal * 1e3:.1f} mA, twin on {params.name} '
                        f'{on_file * 1e3:.1f} mA')


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    console = Console()
    try:
        cfg, children, run_dir = _plan(args)
    except _UsageError as exc:
        console.say(f'batwing-run: {exc}', err=True)
        return EXIT_USAGE
    except JobError as exc:
        console.say(f'batwing-run: {exc}', err=True)
        return EXIT_FAILED
    duration = args.duration if args.duration is not None else cfg.duration_s
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)      # this job's node and its children
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = dict(os.environ)
    if args.plant_env:                  # the hardware-free rig's plant overrides (--plant-set)
        env['BATWING_PLANT_SET'] = args.plant_env
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'

    stop = threading.Event()
    stopped_by: list[str] = []

    def on_signal(signum: int, _frame: Any) -> None:
        if not stopped_by:
            stopped_by.append(signal.Signals(signum).name)
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM,
                                                     signal.SIGHUP)}
    problems: list[str] = []
    console.say(f'batwing-run: {run_dir} (ROS_DOMAIN_ID={args.domain}, '
                f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; rig: {_rig_name(args)}; '
                f'{duration:.0f} s; Ctrl-C stops)')
    if any(c.spec.name == 'foxglove_node' for c in children):
        console.say(f'batwing-run: viewer at {viewer_url()} (Foxglove or Lichtblick: Open '
                    'connection -> Foxglove WebSocket; layouts in share/batwing_bringup/layouts)')
    progress = Progress([c.spec.name for c in children])
    others = progress.other_graph(
        cfg.domain_probe_s, stop,
        frozenset({'driver_node'}) if args.remote_driver else frozenset())
    if others or stop.is_set():
        progress.close()
        for s, h in old.items():
            signal.signal(s, h)
        _remove_empty_run_dir(run_dir)
        console.say(f'batwing-run: {refusal(args.domain, others)}' if others else
                    f'batwing-run: stopped by {stopped_by[0]} before starting', err=True)
        return EXIT_FAILED
    t_start: float | None = None
    try:
        for c in children:
            try:
                c.start(env)
            except OSError as exc:       # its log file on a full disk, an unusable executable
                problems.append(f'cannot start {c.spec.name}: {exc}')
                break
            console.say(f'  started {c.spec.name} (pid {c.proc.pid})'
                        + (f' with {c.params_file}' if c.params_file else ' (no params file)'))
        if not problems:
            t_start = _supervise(children, progress, cfg, args, duration, stop, console,
                                 problems)
    finally:
        ran = time.monotonic() - t_start if t_start is not None else 0.0
        t_stop = time.monotonic()
        console.say('batwing-run: stopping the graph')
        stop_children(children, cfg.stop_timeout_s)
        stop_s = time.monotonic() - t_stop
        link_up = progress.link_up_seen or not (args.remote_driver or any(
            c.spec.name == 'driver_node' for c in children))
        rec = recorder_problem(progress.recorder_level, progress.recorder_message)
        progress.close()
        for s, h in old.items():
            signal.signal(s, h)

    notes: list[str] = []
    if not link_up and rig_samples_recorded(run_dir / 'bag') > 0:
        # the rig's samples are in the bag: the link was up, the job's own RigStatus
        # subscription had not heard it yet (a short run on a slow discovery)
        link_up = True
    if rec and rec not in problems:
        problems.append(rec)
    if not link_up and not any('rig link never came up' in p for p in problems):
        # stopped by hand during the start-up: said, but no fault of the rig
        (notes if stopped_by and t_start is None else problems).append(
            link_problem(_rig_name(args), False, None))
    for c in children:
        if c.killed:
            problems.append(f'{c.spec.name} did not stop within {cfg.stop_timeout_s} s '
                            f'(killed)')
        elif c.returncode not in (0, None) and not any(c.spec.name in p for p in problems):
            problems.append(f'{c.spec.name} exited with {c.returncode}:\n{c.tail()}')
    doc: dict[str, Any] = {
        'run_dir': str(run_dir), 'duration_s': duration, 'ran_s': round(ran, 2),
        'stop_s': round(stop_s, 2), 'port': args.port or '', 'domain_id': args.domain,
        'stopped_by': stopped_by[0] if stopped_by else '', 'notes': notes,
        'nodes': [{'name': c.spec.name, 'returncode': c.returncode, 'killed': c.killed,
                   'log': str(c.log_path)} for c in children]}
    _bag_and_report(run_dir, args, env, doc, problems, link_up)
    doc['problems'] = problems
    doc['status'] = 'complete' if not problems else 'with problems'
    text = format_summary(doc)
    unsaved = write_files(run_dir / 'report', summary_files(doc, text))
    for line in unsaved:
        text += f'\n  PROBLEM: {line}'
    console.say(text)
    return EXIT_OK if not problems and not unsaved else EXIT_FAILED


if __name__ == '__main__':
    sys.exit(main())
