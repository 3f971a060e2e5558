"""batwing-run's supervision on a fake clock: ready, duration, every fault, the final verdict."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from batwing_bringup.graph import JobConfig, NodeSpec
from batwing_bringup.job_supervise import LINK_GRACE_S, NO_PROFILE_READY_S, Run, supervise, verdict
from batwing_common.link_state import LinkState


class Clock:
    """A fake monotonic clock; the stop event's wait advances it."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.hooks: list[tuple[float, Any]] = []     # (at time, action) run once

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += max(dt, 1e-3)
        for at, action in list(self.hooks):
            if self.t >= at:
                self.hooks.remove((at, action))
                action()


@dataclass
class Stop:
    clock: Clock
    flag: bool = False

    def is_set(self) -> bool:
        return self.flag

    def wait(self, timeout: float | None = None) -> bool:
        self.clock.advance(timeout or 0.0)
        return self.flag


@dataclass
class Heard:
    command_at: float | None = None
    link_up_seen: bool = False
    rig: Any = None
    recorder_level: int | None = None
    recorder_message: str = ''
    lines: list[float] = field(default_factory=list)
    started_at: float | None = None

    def started(self, t: float) -> None:
        self.started_at = t

    def nodes_seen(self) -> str:
        return 'driver_node, sim_node (not yet)'

    def line(self, t_s: float, duration_s: float) -> str:
        self.lines.append(t_s)
        return f'line {t_s:.1f}'


class FakeChild:
    def __init__(self, name: str, returncode: int | None = None, killed: bool = False) -> None:
        self.spec = NodeSpec('pkg', name, name)
        self.proc = SimpleNamespace(returncode=returncode)
        self.returncode = returncode
        self.killed = killed
        self.dead = False

    def alive(self) -> bool:
        return not self.dead

    def tail(self) -> str:
        return f'{self.spec.name} log tail'


CFG = JobConfig(progress_period_s=1.0, startup_timeout_s=20.0, link_timeout_s=10.0)


def _graph(*names: str) -> list[FakeChild]:
    return [FakeChild(n) for n in names or ('driver_node', 'sim_node', 'flap_profile')]


def _run(children, heard, *, duration_s=5.0, has_driver=True, hooks=()):
    clock = Clock()
    for dt, action in hooks:
        clock.hooks.append((clock.t + dt, action))
    run = Run(duration_s, 'hardware-free', has_driver)
    said: list[str] = []
    t0 = clock.t
    t_start = supervise(children, heard, CFG, run, Stop(clock), said.append, clock=clock)
    return run, said, (None if t_start is None else t_start - t0), clock.t - t0


def test_a_complete_run_starts_at_the_first_command_and_lasts_its_duration():
    heard = Heard()

    def command() -> None:
        heard.command_at, heard.link_up_seen = 0.0, True
    run, said, t_start, ended = _run(_graph(), heard, hooks=[(2.5, command)])
    assert run.problems == []
    assert 2.5 <= t_start <= 2.7 and t_start + 5.0 <= ended <= t_start + 5.2
    assert said[0].startswith('starting') and 'graph ready after 2.' in said[2]
    assert heard.lines and all(0 < t <= 5.0 for t in heard.lines)
    assert heard.started_at is not None      # the rig events count from the run's start


def test_without_a_profile_the_graph_counts_as_ready_after_a_fixed_wait():
    run, said, t_start, _ = _run(_graph('sim_node'), Heard(), has_driver=False,
                                 duration_s=1.0)
    assert run.problems == [] and abs(t_start - NO_PROFILE_READY_S) < 0.2


def test_no_flap_command_within_the_startup_timeout_is_a_problem_naming_the_nodes():
    run, _, t_start, ended = _run(_graph(), Heard(link_up_seen=True))
    assert t_start is None and CFG.startup_timeout_s < ended < CFG.startup_timeout_s + 0.3
    assert run.problems == ['graph not ready (no flap command) after 20 s; nodes seen: '
                            'driver_node, sim_node (not yet)']


def test_the_link_gets_a_grace_after_the_first_command_then_is_a_problem():
    heard = Heard(command_at=0.0, rig=SimpleNamespace(link_state=LinkState.CONNECTING,
                                                      last_error='no reply'))
    run, _, t_start, ended = _run(_graph(), heard, duration_s=30.0)
    assert t_start is not None and LINK_GRACE_S < ended - t_start < LINK_GRACE_S + 0.3
    assert run.problems == ['the rig link never came up on the hardware-free rig (link '
                            'CONNECTING: no reply); no rig data recorded']


def test_the_link_timeout_holds_before_the_graph_is_ready_and_not_without_a_driver():
    run, _, t_start, ended = _run(_graph(), Heard())
    assert t_start is None and CFG.link_timeout_s < ended < CFG.link_timeout_s + 0.3
    assert 'rig link never came up' in run.problems[0]
    run, _, _, _ = _run(_graph('sim_node', 'flap_profile'), Heard(command_at=0.0),
                        has_driver=False, duration_s=30.0)
    assert run.problems == []


def test_a_recorder_error_or_a_dead_child_stops_the_run_with_its_line():
    heard = Heard(command_at=0.0, link_up_seen=True)

    def error() -> None:
        heard.recorder_level, heard.recorder_message = 2, 'write failed: disk full'
    run, _, _, ended = _run(_graph(), heard, duration_s=30.0, hooks=[(3.0, error)])
    assert run.problems == ['recorder_node reports ERROR: write failed: disk full']
    assert 3.0 <= ended < 3.3
    children = _graph()

    def die() -> None:
        children[1].dead, children[1].proc.returncode = True, -11
    run, _, _, _ = _run(children, Heard(command_at=0.0, link_up_seen=True), duration_s=30.0,
                        hooks=[(2.0, die)])
    assert run.problems == ['sim_node exited early with -11:\nsim_node log tail']


def test_a_stop_signal_ends_the_run_without_a_problem():
    clock = Clock()
    stop = Stop(clock)
    clock.hooks.append((clock.t + 1.5, lambda: setattr(stop, 'flag', True)))
    run = Run(30.0, 'hardware-free', True, quiet=True)
    said: list[str] = []
    supervise(_graph(), Heard(command_at=0.0, link_up_seen=True), CFG, run, stop, said.append,
              clock=clock)
    assert run.problems == [] and len(said) == 1        # quiet: only the 'graph ready' line


def _verdict(children, *, link_up=True, recorder=None, samples=0, by_hand=False, problems=()):
    run = Run(5.0, '/dev/ttyACM0', True, problems=list(problems))
    asked: list[int] = []

    def rig_samples() -> int:
        asked.append(samples)
        return samples
    up, notes = verdict(children, run, link_up=link_up, recorder=recorder,
                        rig_samples=rig_samples, stopped_by_hand_before_start=by_hand,
                        stop_timeout_s=10.0)
    return up, notes, run.problems, asked


def test_the_verdict_trusts_the_bag_when_the_job_never_heard_the_link():
    up, notes, problems, asked = _verdict(_graph(), link_up=False, samples=1226)
    assert up and notes == [] and problems == []
    up, notes, problems, _ = _verdict(_graph(), link_up=False, samples=0)
    assert not up and problems == ['the rig link never came up on /dev/ttyACM0 (no RigStatus '
                                   'from driver_node); no rig data recorded']
    up, notes, problems, _ = _verdict(_graph(), link_up=False, by_hand=True)
    assert problems == [] and 'never came up' in notes[0]
    assert _verdict(_graph(), link_up=True)[3] == []     # the bag read only when needed


def test_the_verdict_names_killed_and_failed_children_once_and_the_recorder():
    children = [FakeChild('recorder_node', killed=True), FakeChild('sim_node', returncode=3),
                FakeChild('driver_node', returncode=1), FakeChild('flap_profile', returncode=0)]
    _, _, problems, _ = _verdict(children, recorder='recorder_node reports ERROR: x',
                                 problems=['driver_node exited early with 1:\n...'])
    assert problems == ['driver_node exited early with 1:\n...',
                        'recorder_node reports ERROR: x',
                        'recorder_node did not stop within 10.0 s (killed)',
                        'sim_node exited with 3:\nsim_node log tail']


def test_a_fake_child_has_what_supervise_reads_of_a_child():
    from batwing_bringup.graph import Child
    real = Child(NodeSpec('p', 'e', 'n'), ['true'], Path('/dev/null'))
    for name in ('spec', 'proc', 'returncode', 'killed', 'alive', 'tail'):
        assert hasattr(real, name) and hasattr(FakeChild('n'), name)


def test_the_graph_stops_source_first_and_the_recorder_last():
    """graph.STOP_ORDER: the profile, the driver, every other node (those no stage names,
    in the job's order), the recorder; a stage without its node is left out."""
    from types import SimpleNamespace
    from batwing_bringup.graph import stop_stages
    names = ['recorder_node', 'driver_node', 'sim_node', 'analysis_node', 'flap_profile',
             'foxglove_node']
    kids = [SimpleNamespace(spec=SimpleNamespace(name=n)) for n in names]
    stages = [[c.spec.name for c in g] for g in stop_stages(kids)]
    assert stages == [['flap_profile'], ['driver_node'],
                      ['sim_node', 'analysis_node', 'foxglove_node'], ['recorder_node']]
    remote = [c for c in kids if c.spec.name != 'driver_node']     # --remote-driver
    assert [[c.spec.name for c in g] for g in stop_stages(remote)] == [
        ['flap_profile'], ['sim_node', 'analysis_node', 'foxglove_node'], ['recorder_node']]
