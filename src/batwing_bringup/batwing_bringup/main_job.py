"""batwing-run: the whole graph for a set time, then the bag and its offline analysis report.

    batwing-run [--duration S] [--port DEV] [--out DIR] [--domain N] [--no-report]
                [--realtime [PRIO]] [--viewer] [--profile NAME] [--plant-set KEY=VALUE]

starts, each as its own process (the installed executables, as ``ros2 run`` would, each with
``--ros-args --params-file <share>/config/<file>.yaml``): recorder_node, driver_node (the
hardware-free rig unless ``--port`` names a board), sim_node, analysis_node and flap_profile
(the flap-command profile of config/main_job.yaml). Before starting anything it listens on its
ROS domain for ``domain_probe_s`` and refuses (one line) if another batwing graph is there
(with discovery on this host only and no other process holding one of the domain's RTPS ports,
:func:`batwing_bringup.graph.domain_alone`, there is nobody to hear and it starts at once). A
participant that missed the first announcements is discovered at its next periodic one (Fast
DDS: every 3 s), later than that window; so before the driver's first transition the job
watches on until its own nodes are all seen and :data:`DOMAIN_WATCH_S` have passed since the
probe began (its nodes' own start-up, 1.5-3 s, mostly covers it), and looks again before the
activate. Another graph seen then stops this job with the same line, its driver never
configured or activated (its lifecycle requests would reach the other graph's driver, which has
the same name, too). It prints a progress line every second (time, commanded and measured
frequency, rig samples, rig link state, messages recorded), stops ``--duration`` seconds after
the graph is ready (the first flap command, sent once the driver's link is up and the twin
listens), on Ctrl-C, SIGTERM or SIGHUP (SIGINT stage by stage: flap_profile, the driver, the
other nodes, the recorder last, each waited for, SIGKILL for stragglers: graph.STOP_ORDER), or
at a fault: a node exits, the rig link never comes up, the recorder reports ERROR. It leaves
``<out>/<timestamp>/bag`` (rosbag2, MCAP) and ``<out>/<timestamp>/report`` (batwing-analyze
figures and analysis.json, plus summary.txt/summary.json and index.html, the page of it all;
the summary is also printed). Every node is tied to batwing-run
(:mod:`batwing_common.lifeline`): killed by SIGKILL, it takes them with it (SIGTERM each: the
driver stops the motors, the recorder closes the bag).

Exit status: 0 on a complete run, 1 on a problem (a PROBLEM line each) or a refused start,
2 on bad arguments (``--out`` unusable included).
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Any, Sequence

from batwing_bringup.graph import (  # noqa: F401 (re-exported: launch file, tests, tools)
    DOMAIN_WATCH_S, domain_alone,
    EXIT_FAILED, EXIT_OK, EXIT_USAGE, LINK_NAMES, LINK_UP, NAMESPACE, NAMESPACE_ARGS,
    REALTIME_GRAPH_NICE, REALTIME_GRAPH_PRIORITY,
    REALTIME_NODES, REALTIME_PRIORITY, Child, JobConfig, JobError, NodeSpec, realtime_priority_of,
    bag_summary, dds_profile_default, default_domain_id, find_executable, find_params_file,
    find_share,
    format_summary, link_problem, make_run_dir, other_graph, parse_domain_id, recorder_problem,
    refusal, rig_samples_recorded, stop_children, summary_files, viewer_url, write_files)
from batwing_bringup.job_plan import (  # noqa: F401 (re-exported: tests, tools)
    UsageError, build_children, has_driver, job_options, parse_args, plan, rig_name)
from batwing_bringup.job_lifecycle import drive_driver, recorded_first, wait_recorded
from batwing_bringup.job_progress import Progress
from batwing_bringup.job_report import bag_and_report, report_page, rig_events, run_doc, \
    run_report  # noqa: F401
from batwing_bringup.job_supervise import LINK_GRACE_S, Run, supervise, verdict  # noqa: F401

_plan = plan      # the name tests/test_bringup_launch.py knew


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


def _remove_empty_run_dir(run_dir: Path) -> None:
    for d in (run_dir / 'logs', run_dir):
        try:
            d.rmdir()
        except OSError:
            pass


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    console = Console()
    try:
        cfg, children, run_dir = plan(args)
    except UsageError as exc:
        console.say(f'batwing-run: {exc}', err=True)
        return EXIT_USAGE
    except JobError as exc:
        console.say(f'batwing-run: {exc}', err=True)
        return EXIT_FAILED
    duration = args.duration if args.duration is not None else cfg.duration_s
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)      # this job's node and its children
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    dds_profile_default(os.environ)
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
    run = Run(duration, rig_name(args), has_driver(args, children), quiet=args.quiet)
    problems = run.problems
    console.say(f'batwing-run: {run_dir} (ROS_DOMAIN_ID={args.domain}, '
                f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; rig: {run.rig_name}; '
                f'{duration:.0f} s; Ctrl-C stops)')
    if any(c.spec.name == 'foxglove_node' for c in children):
        console.say(f'batwing-run: viewer at {viewer_url()} (Foxglove or Lichtblick: Open '
                    'connection -> Foxglove WebSocket; layouts in share/batwing_bringup/layouts)')
    progress = Progress([c.spec.name for c in children])
    allowed = frozenset({'driver_node'}) if args.remote_driver else frozenset()
    t_probe = time.monotonic()
    # no other process of this host on the domain's ports (LOCALHOST): nobody to listen for
    alone = domain_alone(args.domain, env)
    watch_until = t_probe if alone else t_probe + DOMAIN_WATCH_S
    others = [] if alone else progress.other_graph(cfg.domain_probe_s, stop, allowed)
    refused: list[str] = []     # another graph seen during the start (before a transition)
    if others or stop.is_set():
        progress.close()
        for s, h in old.items():
            signal.signal(s, h)
        _remove_empty_run_dir(run_dir)
        console.say(f'batwing-run: {refusal(args.domain, others)}' if others else
                    f'batwing-run: stopped by {stopped_by[0]} before starting', err=True)
        return EXIT_FAILED
    t_start: float | None = None
    t_launch = time.monotonic()
    try:
        for c in children:
            try:
                c.start(env)
            except OSError as exc:       # its log file on a full disk, an unusable executable
                problems.append(f'cannot start {c.spec.name}: {exc}')
                break
            console.say(f'  started {c.spec.name} (pid {c.proc.pid})'
                        + (f' with {c.params_file}' if c.params_file else ' (no params file)'))
        if not problems and any(c.spec.name == 'driver_node' for c in children):
            # configure, then (the recorder recording the rig's and the twin's samples) activate
            names = {c.spec.name for c in children}
            topics = recorded_first(names) if 'recorder_node' in names else []

            def no_other_graph() -> bool:
                """Before a transition: True once this job's nodes are all seen (and, unless
                the domain was empty, DOMAIN_WATCH_S since the probe began); another graph
                seen first stops the job, its refusal kept."""
                found = progress.watch_start(
                    frozenset(names), allowed, watch_until,
                    lambda: {c.spec.name for c in children if c.alive()}, stop)
                if found:
                    if not refused:
                        refused.append(refusal(args.domain, found))
                    stop.set()
                return found == []

            drive_driver(progress.node, stop, console.say, before_activate=lambda: wait_recorded(
                progress.node, topics, stop, console.say, namespace=NAMESPACE),
                may_go_on=no_other_graph)
        if not problems:
            t_start = supervise(children, progress, cfg, run, stop, console.say)
    finally:
        ran = time.monotonic() - t_start if t_start is not None else 0.0
        t_stop = time.monotonic()
        progress.events.finish(t_stop)      # the graph's own stop is no stretch of the run
        console.say('batwing-run: stopping the graph')
        stop_children(children, cfg.stop_timeout_s)
        stop_s = time.monotonic() - t_stop
        link_up = progress.link_up_seen or not run.has_driver
        if refused:
            console.say(f'batwing-run: {refused[0]}', err=True)
            problems.append(refused[0])
        rec = recorder_problem(progress.recorder_level, progress.recorder_message)
        progress.close()
        for s, h in old.items():
            signal.signal(s, h)

    link_up, notes = verdict(
        children, run, link_up=link_up, recorder=rec,
        rig_samples=lambda: rig_samples_recorded(run_dir / 'bag'),
        stopped_by_hand_before_start=bool(stopped_by) and t_start is None,
        stop_timeout_s=cfg.stop_timeout_s)
    rig_events(progress.events, t_start if t_start is not None else t_launch, problems, notes)
    doc = run_doc(run_dir, args, children, duration_s=duration, ran_s=ran, stop_s=stop_s,
                  stopped_by=stopped_by[0] if stopped_by else '', notes=notes)
    doc['rig_events'] = progress.events.as_dict(t_start if t_start is not None else t_launch)
    bag_and_report(run_dir, args, env, doc, problems, link_up)
    doc['problems'] = problems
    doc['status'] = 'complete' if not problems else 'with problems'
    text = format_summary(doc)
    unsaved = write_files(run_dir / 'report', summary_files(doc, text))
    unsaved += report_page(run_dir / 'report', doc)
    for line in unsaved:
        text += f'\n  PROBLEM: {line}'
    console.say(text)
    return EXIT_OK if not problems and not unsaved else EXIT_FAILED


if __name__ == '__main__':
    sys.exit(main())
