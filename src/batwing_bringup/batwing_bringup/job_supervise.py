"""batwing-run's supervision of its children, without ROS: the run until its duration, a stop
or a fault (:func:`supervise`), and the verdict once the graph has stopped (:func:`verdict`).

What the job's node heard comes in through a :class:`Heard` (the Progress node, or a plain object
in the tests), time through ``clock`` and the stop event's ``wait``, so that every fault is
tested on a fake clock (src/batwing_bringup/test/test_job_supervise.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Any, Callable, Protocol, Sequence

from batwing_bringup.graph import Child, JobConfig, link_problem, recorder_problem

LINK_GRACE_S = 3.0    # [s] after the first flap command for a RigStatus with the link UP
NO_PROFILE_READY_S = 5.0    # [s] without a flap profile: the graph counts as ready after this


class Heard(Protocol):
    """What the job's own node heard of the graph (batwing_bringup.job_progress.Progress)."""

    command_at: float | None      # monotonic time of the first FlapCommand
    link_up_seen: bool
    rig: Any                      # the last RigStatus, or None
    recorder_level: int | None
    recorder_message: str

    def nodes_seen(self) -> str: ...

    def line(self, t_s: float, duration_s: float) -> str: ...

    def started(self, t: float) -> None: ...     # the run starts (graph ready) at t


class Waiter(Protocol):
    def is_set(self) -> bool: ...

    def wait(self, timeout: float | None = None) -> bool: ...


@dataclass
class Run:
    """What the supervised run is: its options as the supervision needs them."""

    duration_s: float
    rig_name: str            # as the problem lines name it (job_plan.rig_name)
    has_driver: bool         # a rig link to wait for
    quiet: bool = False
    problems: list[str] = field(default_factory=list)


def supervise(children: Sequence[Child], heard: Heard, cfg: JobConfig, run: Run,
              stop: Waiter, say: Callable[[str], None],
              clock: Callable[[], float] = time.monotonic) -> float | None:
    """Run the graph until the duration, a stop signal or a fault (appended to
    ``run.problems``); the run's start time (the first flap command), None if never ready."""
    t_launch = clock()
    t_start = None  # the run's clock starts with the first flap command (graph ready)
    has_profile = any(c.spec.name == 'flap_profile' for c in children)
    problems = run.problems
    next_line = t_launch + cfg.progress_period_s
    while not stop.is_set():
        now = clock()
        if t_start is None:
            ready = (heard.command_at is not None if has_profile
                     else now - t_launch >= NO_PROFILE_READY_S)
            if ready:
                t_start = now
                heard.started(now)
                say(f'batwing-run: graph ready after {now - t_launch:.1f} s; running '
                    f'{run.duration_s:.0f} s')
            elif now - t_launch > cfg.startup_timeout_s:
                problems.append(f'graph not ready (no flap command) after '
                                f'{cfg.startup_timeout_s:.0f} s; nodes seen: '
                                f'{heard.nodes_seen()}')
                break
        elif now - t_start >= run.duration_s:
            break
        if run.has_driver and not heard.link_up_seen and (
                (t_start is not None and now - t_start > LINK_GRACE_S)
                or now - t_launch > cfg.link_timeout_s):
            # flap_profile starts once the link is up (or after its wait_timeout_s); the
            # RigStatus that showed it the link UP may reach this node a little later
            problems.append(link_problem(run.rig_name, False, heard.rig))
            break
        rec = recorder_problem(heard.recorder_level, heard.recorder_message)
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
            if not run.quiet:
                if t_start is None:
                    say(f'starting {now - t_launch:5.1f} s: nodes up {heard.nodes_seen()}')
                else:
                    say(heard.line(now - t_start, run.duration_s))
            next_line += cfg.progress_period_s
        stop.wait(min(0.1, max(0.0, next_line - now)))
    return t_start


def verdict(children: Sequence[Child], run: Run, *, link_up: bool, recorder: str | None,
            rig_samples: Callable[[], int], stopped_by_hand_before_start: bool,
            stop_timeout_s: float) -> tuple[bool, list[str]]:
    """Once the graph has stopped: the link judged again (``rig_samples()``, the rig samples in
    the bag, asked only when the job's node never saw it up), the recorder's last word, every
    child's exit, appended to ``run.problems``; (link up, notes)."""
    problems = run.problems
    notes: list[str] = []
    if not link_up and rig_samples() > 0:
        # the rig's samples are in the bag: the link was up, the job's own RigStatus
        # subscription had not heard it yet (a short run on a slow discovery)
        link_up = True
    if recorder and recorder not in problems:
        problems.append(recorder)
    if not link_up and not any('rig link never came up' in p for p in problems):
        # stopped by hand during the start-up: said, but no fault of the rig
        (notes if stopped_by_hand_before_start else problems).append(
            link_problem(run.rig_name, False, None))
    for c in children:
        if c.killed:
            problems.append(f'{c.spec.name} did not stop within {stop_timeout_s} s (killed)')
        elif c.returncode not in (0, None) and not any(c.spec.name in p for p in problems):
            problems.append(f'{c.spec.name} exited with {c.returncode}:\n{c.tail()}')
    return link_up, notes
