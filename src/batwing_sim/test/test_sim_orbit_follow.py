"""The measured twin follows the rig's orbit (batwing_sim.orbit_follow, issue #22 §2).

The virtual rig's truth here is the model itself (CrankWing at a constant crank rate) started
on the orbit a start from rest does NOT reach, found independently by orbits.orbits (two
orbits at 3.5 Hz at the default c_v, and at 2.5 Hz at c_v 1e-3); its currents go through the
motor model with a gain, an offset, a sensor delay and noise, its crank angle through the
wire's 16-bit quantum. The twin starts from rest (MeasuredTwin's start), so without the
follower it lands on the other orbit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from batwing_testing import wait_until

from batwing_sim import motor, orbits
from batwing_sim.crank import CrankWing, MeasuredTwin, RigSample, measured_twin
from batwing_sim.orbit_follow import FollowConfig, OrbitFollower, orbit_table, residual
from batwing_sim.params import load_params

TWO_PI = 2.0 * math.pi
RATE_HZ = 500
#: the twin from rest is on the rig's orbit within this many cycles of the rig's start: 3
#: cycles to call the rate steady, the search's result taken ready_s (3 s) later, then 3
#: cycles of evidence from the shadows (measured: 17 at 3.5 Hz, 14 at 2.5 Hz; MODEL.md,
#: Following the rig's orbit)
K_CYCLES = 19


def _params(c_v: float | None):
    p = load_params(None)
    return p if c_v is None else p.with_(c_v_n_m_s=c_v)


def rig_truth(p, f_hz: float, u0: float, ud0: float, seconds: float, noise_a: float = 0.0,
              seed: int = 0, gain: float = 1.0, offset_a: float = 0.0, delay: int = 0
              ) -> list[RigSample]:
    """Rig samples of the model wing on the orbit through (u0, ud0) at crank phase 0."""
    rng = np.random.default_rng(seed)
    w = TWO_PI * f_hz
    wing = CrankWing(p)
    wing.u, wing.ud = u0, ud0
    n = int(seconds * RATE_HZ)
    dt = 1.0 / RATE_HZ
    cur = np.empty((n, 2))
    phases = np.empty(n)
    for k in range(n):
        th = w * k * dt
        sol = wing.solution(th, w, 0.0)
        c = motor.currents(p.motor, float(sol[3][0]), p.amplitude_rad * math.sin(th), w,
                           float(sol[1][0]))
        cur[k] = c.upstroke_a, c.downstroke_a
        phases[k] = (round((th % TWO_PI) / TWO_PI * 65536) % 65536) * (TWO_PI / 65536)
        wing.advance(th, w, 0.0, dt)
    cur = np.roll(cur, delay, axis=0) * gain + offset_a + noise_a * rng.standard_normal((n, 2))
    return [RigSample(int(round(k * dt * 1e9)), k, float(phases[k]), k * dt,
                      float(cur[k, 0]), float(cur[k, 1])) for k in range(n)]


def _two_orbits(p, f_hz: float):
    found = orbits.orbits(p, f_hz, n_u=10, n_ud=10)
    assert len(found['orbits']) == 2, orbits.describe(found)
    rest = found['rest']
    assert rest is not None
    return found, found['orbits'][rest], found['orbits'][1 - rest]


def _run(twin: MeasuredTwin, samples: list[RigSample]):
    moves_at, out = [], []
    for rs in samples:
        before = twin.follower.state.moves
        s = twin.step(rs)
        if twin.follower.state.moves != before:
            moves_at.append(rs.device_time_s)
        out.append(s)
    return moves_at, out


CASES = [pytest.param(3.5, None, id='3.5Hz-default'), pytest.param(2.5, 1e-3, id='2.5Hz-cv1e-3')]


@pytest.mark.slow
@pytest.mark.parametrize('f_hz, c_v', CASES)
def test_twin_from_rest_moves_to_the_rigs_orbit(f_hz, c_v):
    p = _params(c_v)
    found, rest, other = _two_orbits(p, f_hz)
    rig = rig_truth(p, f_hz, other['u0_rad'], other['ud0_rad_s'], 12.0, noise_a=0.05,
                    gain=1.12, offset_a=0.03, delay=2)
    twin = MeasuredTwin(p, follow=FollowConfig())
    moves_at, out = _run(twin, rig)
    st = twin.follower.state
    assert st.orbits == 2
    assert len(moves_at) == 1, twin.last_event
    assert moves_at[0] * f_hz <= K_CYCLES
    # the twin's state is the rig's orbit's: at the end it sits on it
    k, d = st.twin_orbit, st.twin_distance_rad
    tab = twin.follower.table
    u_o, _ = tab.state(k, twin.crank.theta % TWO_PI)
    other_k = int(np.argmin([abs(o['u0_rad'] - other['u0_rad']) for o in tab.found['orbits']]))
    assert k == other_k and d < 1e-3
    assert twin.wing.u == pytest.approx(u_o, abs=1e-3)
    # and the rig's currents match it by the margin
    assert st.residuals_a[k] < (1 - FollowConfig().margin) * st.residuals_a[1 - k]


def test_without_the_follower_the_twin_stays_on_the_other_orbit():
    """The case above is a real one: the twin from rest does not find the rig's orbit."""
    p = _params(None)
    found, rest, other = _two_orbits(p, 3.5)
    rig = rig_truth(p, 3.5, other['u0_rad'], other['ud0_rad_s'], 6.0)
    twin = MeasuredTwin(p)
    for rs in rig:
        twin.step(rs)
    tab = orbit_table(p, 3.5, found=found)
    k, d = tab.nearest(twin.wing.u, twin.wing.ud, twin.crank.theta % TWO_PI)
    assert k == found['rest'] and d < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize('noise_a', [0.0, 0.1])
def test_a_twin_on_the_rigs_orbit_never_moves(noise_a):
    """The rig on the orbit from rest: the twin reaches it itself and never moves, over a
    long run, also with sensor noise (0.1 A per sample: 3x the virtual rig's 1.2 ADC counts,
    ~5 % of the current's swing)."""
    p = _params(None)
    found, rest, _ = _two_orbits(p, 3.5)
    rig = rig_truth(p, 3.5, rest['u0_rad'], rest['ud0_rad_s'], 25.0, noise_a=noise_a,
                    gain=0.9, offset_a=-0.05, delay=2, seed=3)
    twin = MeasuredTwin(p, follow=FollowConfig())
    moves_at, _ = _run(twin, rig)
    st = twin.follower.state
    assert st.orbits == 2 and st.cycles > 80
    assert moves_at == []
    assert st.best_orbit == st.twin_orbit


@pytest.mark.slow
def test_after_its_move_the_twin_stays():
    """Moved onto the rig's orbit, the twin does not move again over a long run with noise."""
    p = _params(None)
    _, _, other = _two_orbits(p, 3.5)
    rig = rig_truth(p, 3.5, other['u0_rad'], other['ud0_rad_s'], 25.0, noise_a=0.1, seed=7)
    twin = MeasuredTwin(p, follow=FollowConfig())
    moves_at, _ = _run(twin, rig)
    assert len(moves_at) == 1


@pytest.mark.slow
def test_the_output_is_a_function_of_the_rig_samples():
    """The search in a background thread or in line: the same twin samples, bit for bit (so
    batwing-twin-replay recomputes a live twin's moves)."""
    p = _params(None)
    _, _, other = _two_orbits(p, 3.5)
    rig = rig_truth(p, 3.5, other['u0_rad'], other['ud0_rad_s'], 5.0, noise_a=0.05)
    a = MeasuredTwin(p, follow=FollowConfig())
    b = MeasuredTwin(p, follow=FollowConfig())
    b.follower = OrbitFollower(p, FollowConfig(), background=False)
    for rs in rig:
        sa, sb = a.step(rs), b.step(rs)
        assert (sa is None) == (sb is None)
        if sa is not None:
            assert (sa.q == sb.q).all() and sa.upstroke_current_a == sb.upstroke_current_a
    assert a.follower.state.moves == b.follower.state.moves == 1


def _hold_searches(fol, which=lambda f_hz: True):
    """The follower's background searches (those ``which`` picks by frequency) held until the
    returned event is set: the test decides when a search is done."""
    import threading
    release = threading.Event()
    search = fol._search

    def held(f_hz, params):
        if which(f_hz):
            release.wait(30.0)
        return search(f_hz, params)
    fol._search = held
    return release


@pytest.mark.slow
def test_a_late_search_never_delays_a_sample_when_not_blocking():
    """sim_node's follower (block False): a search not done when due is counted late and
    taken at the first cycle end after it is done; no sample waited for it."""
    p = _params(None)
    _, _, other = _two_orbits(p, 3.5)
    rig = rig_truth(p, 3.5, other['u0_rad'], other['ud0_rad_s'], 8.0, noise_a=0.05)
    twin = MeasuredTwin(p, follow=FollowConfig())
    fol = twin.follower
    fol.block = False
    release = _hold_searches(fol)
    due = None
    for rs in rig:
        twin.step(rs)
        if fol._pending is not None and due is None:
            due = fol._pending[2]
        if due is not None and fol.state.cycles == due + 2 and not release.is_set():
            assert fol.state.late == 1 and fol.table is None
            release.set()
            job = fol._pending[1]
            wait_until(job.done, 60.0, what='the released orbit search done')
    assert release.is_set() and fol.state.waits == 0 and fol.state.late == 1
    assert fol.state.orbits == 2 and fol.state.moves == 1


def _live_with_a_late_search(rig, p, late_cycles: int = 3):
    """sim_node's twin (block False) whose search is held until ``late_cycles`` cycles after
    it was due: its samples and its follower."""
    twin = MeasuredTwin(p, follow=FollowConfig())
    fol = twin.follower
    fol.block = False
    release = _hold_searches(fol)
    out, due = [], None
    for rs in rig:
        out.append(twin.step(rs))
        if fol._pending is not None and due is None:
            due = fol._pending[2]
        if due is not None and fol.state.cycles == due + late_cycles and not release.is_set():
            release.set()
            wait_until(fol._pending[1].done, 60.0, what='the released orbit search done')
    twin.close()
    return out, fol


def _same(a, b) -> bool:
    return all((x is None) == (y is None) and (x is None or (
        (x.q == y.q).all() and (x.qd == y.qd).all()
        and x.upstroke_current_a == y.upstroke_current_a)) for x, y in zip(a, b))


@pytest.mark.slow
def test_a_replay_given_the_live_record_moves_where_the_late_live_twin_moved():
    """The live twin took its search 3 cycles late (kept in taken_late, which sim_node
    publishes: batwing_sim.live_record); a replay (block True) given that record as take_at
    gives its samples bit for bit; one without it takes the search when due and differs."""
    p = _params(None)
    _, _, other = _two_orbits(p, 3.5)
    rig = rig_truth(p, 3.5, other['u0_rad'], other['ud0_rad_s'], 9.0, noise_a=0.05, seed=11)
    live, fol = _live_with_a_late_search(rig, p)
    assert fol.state.late == 1 and fol.state.moves == 1
    (k, cycle), = fol.taken_late.items()
    assert k == 1 and cycle >= 3

    def replay(take_at):
        twin = MeasuredTwin(p, follow=FollowConfig())
        twin.follower.take_at = dict(take_at)
        out = [twin.step(rs) for rs in rig]
        twin.close()
        return out, twin.follower

    same, fs = replay(fol.taken_late)
    assert fs.state.moves == 1 and fs.taken_late == {} and fs.state.late == 0
    assert _same(live, same)
    plain, fp = replay({})
    assert fp.state.moves == 1 and not _same(live, plain)


def test_a_late_search_replaced_before_it_is_done_is_recorded_as_never_taken():
    """A new search (the rig moved to another frequency) while the late one still runs: the
    record says -1 (never), and the queued one's place goes to the new search."""
    p = _params(None)
    rig = rig_truth(p, 3.5, 0.0, 0.0, 6.0) + [
        RigSample(r.stamp_ns + 6 * 10**9, r.seq + 3000, r.phase_rad, r.device_time_s + 6.0,
                  r.upstroke_a, r.downstroke_a) for r in rig_truth(p, 4.0, 0.0, 0.0, 6.0)]
    twin = MeasuredTwin(p, follow=FollowConfig())
    fol = twin.follower
    fol.block = False
    release = _hold_searches(fol, lambda f_hz: f_hz < 3.75)    # 3.5 Hz: running at the switch
    for rs in rig:
        twin.step(rs)
    release.set()
    twin.close()
    assert fol.state.late >= 1 and fol.taken_late.get(1) == -1
    assert fol.state.searches >= 2


def test_the_builder_follows_only_when_asked():
    p = _params(None)
    base = {'dt_s': 0.0025, 'bridge_max_s': 0.1, 'crank_window': 8, 'crank_window_s': 0.02}
    assert measured_twin(p, base).follower is None
    assert measured_twin(p, {**base, 'orbit_follow': True}).follower is not None


@pytest.mark.slow
def test_one_orbit_nothing_to_choose():
    """2.5 Hz at the default c_v has one orbit: the follower names it and never moves."""
    p = _params(None)
    found = orbits.orbits(p, 2.5, n_u=10, n_ud=10)
    assert len(found['orbits']) == 1
    o = found['orbits'][0]
    rig = rig_truth(p, 2.5, o['u0_rad'], o['ud0_rad_s'], 6.0, noise_a=0.1)
    twin = MeasuredTwin(p, follow=FollowConfig())
    moves_at, _ = _run(twin, rig)
    assert moves_at == [] and twin.follower.state.orbits == 1


def test_residual_removes_gain_offset_and_lag_but_not_the_orbit():
    p = _params(None)
    tab = orbit_table(p, 3.5, FollowConfig())
    z = len(tab.lags_s) // 2
    for shift in (0, 3, -5):
        up = 1.2 * tab.curves[1, z + shift, 0] + 0.1
        down = 0.8 * tab.curves[1, z + shift, 1] - 0.05
        own, j = residual(up, down, tab.curves[1])
        assert own < 1e-6 and j == z + shift
        assert residual(up, down, tab.curves[0])[0] > 0.05
    nan = np.full_like(up, np.nan)
    assert math.isnan(residual(nan, nan, tab.curves[0])[0])


@pytest.mark.parametrize('bad', [{'bins': 2}, {'margin': 1.0}, {'margin': -0.1},
                                 {'rate_tol': 0.0}, {'ready_s': math.nan},
                                 {'evidence_cycles': 0}])
def test_bad_config_is_refused(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        FollowConfig(**bad)


def _command_run(p, f_hz: float, seconds: float, u0=None, ud0=0.0, ramp_s: float = 0.0,
                 watch=None):
    """The command-schedule twin (batwing_sim.twin.Twin, sim_node's) at f_hz from t = 0 (a
    ramp of ramp_s), watched by a CommandWatch (searches in line); the watch, the twin and
    its state at the last crank phase 0 (u, u_dot) after ``seconds``."""
    from batwing_sim.orbit_follow import CommandWatch
    from batwing_sim.twin import Twin
    tw = Twin(p, dt_s=0.0025, t0_s=0.0, u0=u0, ud0=ud0)
    watch = watch or CommandWatch(p, 0.0025, background=False)
    tw.command(True, f_hz, ramp_s, 0.0)
    for k in range(1, int(seconds * RATE_HZ) + 1):
        watch.observe(tw, k / RATE_HZ, tw.advance_to(k / RATE_HZ))
    t0 = orbits.phase_zero_after_ramp(ramp_s, f_hz, tw.time_s)      # the schedule says so:
    last = tw.advance_to(t0)
    assert abs(tw.schedule.phase(t0) % TWO_PI) < 1e-6 or \
        abs(tw.schedule.phase(t0) % TWO_PI - TWO_PI) < 1e-6
    return watch, tw, (float(last.q[1]), float(last.qd[1]))


@pytest.mark.slow
@pytest.mark.parametrize('f_hz, c_v, ramp_s', [(3.5, None, 0.0), (2.5, 1e-3, 0.0),
                                               (3.5, None, 0.6), (6.0, None, 1.0)])
def test_the_command_watch_names_the_orbit_the_twin_is_on(f_hz, c_v, ramp_s):
    """Two orbits at each point (found independently by orbits.orbits on its default grid):
    the watch's orbit is the one the independent finder puts the twin's settled state nearest
    to (a step start from rest: the one marked (rest); a ramp may reach the other: MODEL.md,
    'Which orbit a start reaches'), and the twin is on it."""
    p = _params(c_v)
    found = orbits.orbits(p, f_hz)
    assert len(found['orbits']) == 2, orbits.describe(found)
    watch, _, (u, ud) = _command_run(p, f_hz, 12.0, ramp_s=ramp_s)
    s = watch.state
    assert s.orbits == 2 and abs(s.table_hz - f_hz) < 1e-9
    assert s.twin_distance_rad < 1e-3 and s.moves == 0
    mine = watch.follower.table.found['orbits'][s.twin_orbit]
    theirs = found['orbits'][orbits.nearest_orbit(found, u, ud)]
    assert abs(mine['u0_rad'] - theirs['u0_rad']) < 1e-6, (mine['u0_rad'], theirs['u0_rad'])
    assert math.hypot(u - theirs['u0_rad'], (ud - theirs['ud0_rad_s']) / (TWO_PI * f_hz)) < 1e-3
    if ramp_s == 0.0:
        assert s.labels[s.twin_orbit].endswith('(rest)') and theirs['from_rest'], s.labels


@pytest.mark.slow
@pytest.mark.parametrize('f_hz, c_v', [(3.5, None), (2.5, 1e-3)])
def test_the_command_watch_names_the_other_orbit_for_a_twin_started_on_it(f_hz, c_v):
    p = _params(c_v)
    _, _, not_rest = _two_orbits(p, f_hz)
    watch, _, (u, ud) = _command_run(p, f_hz, 12.0, u0=not_rest['u0_rad'],
                                     ud0=not_rest['ud0_rad_s'])
    s = watch.state
    assert not s.labels[s.twin_orbit].endswith('(rest)') and s.moves == 0, s
    assert s.twin_distance_rad < 1e-3
    assert abs(u - not_rest['u0_rad']) < 1e-3     # the twin stayed there


@pytest.mark.slow
def test_the_command_watch_forgets_when_the_schedule_stops_and_starts_again_on_a_new_twin():
    from batwing_sim.twin import Twin
    p = _params(None)
    watch, tw, _ = _command_run(p, 3.5, 10.0)
    assert watch.state.orbits == 2
    tw.command(False, 0.0, 0.0, tw.time_s)
    t = tw.time_s
    for k in range(1, 50):
        watch.observe(tw, t + k / RATE_HZ, tw.advance_to(t + k / RATE_HZ))
    s = watch.state
    assert s.orbits == 0 and s.twin_orbit == -1 and math.isnan(s.twin_distance_rad)
    assert watch.state.values()['orbit_twin'] == 'unknown'
    # a new twin (sim_node's restart): its cycles are counted from its own start, the cached
    # table serves again without a second search
    searches = s.searches
    tw2 = Twin(p, dt_s=0.0025, t0_s=0.0)
    tw2.command(True, 3.5, 0.0, 0.0)
    for k in range(1, 8 * RATE_HZ):
        watch.observe(tw2, k / RATE_HZ, tw2.advance_to(k / RATE_HZ))
    assert watch.state.orbits == 2 and watch.state.searches == searches
    assert watch.state.labels[watch.state.twin_orbit].endswith('(rest)')
