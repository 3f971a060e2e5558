"""batwing-run's command line and plan, without ROS: the options (:func:`parse_args`,
:func:`job_options`), the child processes' command lines (:func:`build_children`) and the whole
plan of a run (:func:`plan`: configuration, run folder, children not started).

Tests: src/batwing_bringup/test/test_job_options.py, test_job_plan.py.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from datetime import datetime
import os
from pathlib import Path
from typing import Sequence

from batwing_bringup.graph import (
    NAMESPACE_ARGS, REALTIME_GRAPH_NICE, REALTIME_GRAPH_PRIORITY, REALTIME_NODES,
    REALTIME_PRIORITY, Child, JobConfig, JobError, default_domain_id, find_executable,
    find_params_file, find_share, graph_scheduling, make_run_dir, parse_domain_id,
    realtime_priority_of)


#: batwing-run --help's first line
DESCRIPTION = 'batwing-run: the whole graph for a set time, then the bag and its offline ' \
    'analysis report.'


class UsageError(JobError):
    """A bad argument found while planning (exit status 2)."""


def build_children(cfg: JobConfig, run_dir: Path, port: str | None,
                   frequency_hz: float | None = None,
                   record_exclude: str | None = None, *,
                   remote_driver: bool = False, profile_file: Path | None = None,
                   twin_params: Path | None = None, realtime_priority: int = 0) -> list[Child]:
    """One :class:`Child` (not started) per node of ``cfg``: its executable, its params file
    and the run's own parameters (bag folder, port, profile, twin file, real-time priority)."""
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
        if spec.executable == 'driver_node':
            # a managed node: batwing-run configures and activates it (job_lifecycle)
            cmd += ['-p', 'autostart:=false']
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
            if any(s.name == 'recorder_node' for s in cfg.nodes):
                cmd += ['-p', 'wait_for_recorder:=recorder_node']   # the bag has the flap
            if frequency_hz is not None:
                cmd += ['-p', 't_s:=[0.0]', '-p', f'frequency_hz:=[{frequency_hz!r}]',
                        '-p', 'ramp_s:=[1.0]', '-p', 'stop_after_s:=0.0']
        fifo, nice = graph_scheduling(spec.executable, realtime_priority)
        children.append(Child(spec, cmd, logs / f'{spec.name}.log', params_file=params,
                              sched_fifo=fifo, nice=nice))
    return children


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='batwing-run', description=DESCRIPTION)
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
    ap.add_argument('--plant-preset', default='', metavar='NAME',
                    help='hardware-free rig: a named set of plant values before --plant-set '
                    '(PLANT.md; built-wing: the link lengths of the wing the paper built)')
    ap.add_argument('--twin-params', type=Path, default=None, metavar='FILE',
                    help='wing parameter file for sim_node (e.g. batwing-fit\'s params.yaml)')
    ap.add_argument('--realtime', type=int, nargs='?', const=REALTIME_PRIORITY, default=0,
                    metavar='PRIO',
                    help='real-time mode: the driver\'s serial reader at SCHED_FIFO PRIO '
                         f'(default {REALTIME_PRIORITY}), the twin\'s publisher thread at PRIO '
                         f'{REALTIME_NODES["sim_node"]}, their executor and DDS threads one '
                         'below, memory locked, short GIL switch interval, the kernel\'s tty '
                         'workers at PRIO + 5 (driver_node kworker_priority), the recorder at '
                         f'SCHED_FIFO {REALTIME_GRAPH_PRIORITY}, the other nodes at nice '
                         f'{REALTIME_GRAPH_NICE} (needs CAP_SYS_NICE or an rtprio limit; '
                         'refused: a warning and normal scheduling)')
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
    sets = ([f'preset={args.plant_preset}'] if getattr(args, 'plant_preset', '') else []) + \
        list(args.plant_set)
    if not sets:
        return path, ''
    if args.port:
        raise JobError('--plant-set and --plant-preset are for the hardware-free rig, not '
                       '--port')
    from batwing_rig import truth
    try:
        truth.load_plant(sets=sets)
    except truth.PlantSetError as exc:
        raise JobError(str(exc)) from None
    return path, ';'.join(sets)


def rig_name(args: argparse.Namespace) -> str:
    """The rig as the job's lines name it: a device, 'hardware-free' or a remote driver."""
    if args.remote_driver:
        return 'driver_node on another host'
    return args.port or 'hardware-free'


def has_driver(args: argparse.Namespace, children: Sequence[Child]) -> bool:
    """Whether the run has a rig link to wait for (its own driver_node or a remote one)."""
    return args.remote_driver or any(c.spec.name == 'driver_node' for c in children)


def plan(args: argparse.Namespace) -> tuple[JobConfig, list[Child], Path]:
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
        raise UsageError(str(exc)) from None
    if profile_path is not None and args.duration is None:
        from batwing_bringup.profile import profile_file_length_s
        args.duration = profile_file_length_s(profile_path) + 2.0
    try:
        run_dir = make_run_dir(args.out, datetime.now().strftime('%Y%m%d-%H%M%S'))
    except JobError as exc:
        raise UsageError(str(exc)) from None
    children = build_children(cfg, run_dir, args.port, args.frequency, args.record_exclude,
                              remote_driver=args.remote_driver, profile_file=profile_path,
                              twin_params=args.twin_params, realtime_priority=args.realtime)
    return cfg, children, run_dir
