"""Rig and twin on different orbits: analysis.json and the page say so (orbit_check, #22 §2).

The two sources' currents are the model's own on its two orbits at 3.5 Hz (the default c_v),
found by orbits.orbits and integrated by CrankWing at a constant crank rate, with noise; the
rig's with a sensor gain, offset and delay.
"""

from __future__ import annotations

from dataclasses import replace
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from batwing_analysis import html_report
from batwing_analysis.orbit_check import OrbitCheck, judge, orbit_checks
from batwing_analysis.synthetic import flap_command_rows
from batwing_sim import motor, orbits
from batwing_sim.crank import CrankWing
from batwing_sim.replay import ReplayConfig

TWO_PI = 2.0 * math.pi
F_HZ = 3.5
RATE_HZ = 500


@pytest.fixture(scope='module')
def case():
    cfg = ReplayConfig.from_parameters(None)       # sim.yaml's twin: Table I, c_v 2e-3
    p = cfg.params
    found = orbits.orbits(p, F_HZ, n_u=10, n_ud=10)
    assert len(found['orbits']) == 2, orbits.describe(found)
    return p, found, cfg


def series(p, o, seconds: float, seed: int, gain=1.0, offset_a=0.0, delay=0, noise_a=0.05):
    """A CurrentSeries-like stream of the model wing on orbit o (t, phase, currents)."""
    rng = np.random.default_rng(seed)
    w = TWO_PI * F_HZ
    wing = CrankWing(p)
    wing.u, wing.ud = o['u0_rad'], o['ud0_rad_s']
    n = int(seconds * RATE_HZ)
    cur = np.empty((n, 2))
    t = np.arange(n) / RATE_HZ
    for k in range(n):
        th = w * t[k]
        sol = wing.solution(th, w, 0.0)
        c = motor.currents(p.motor, float(sol[3][0]), p.amplitude_rad * math.sin(th), w,
                           float(sol[1][0]))
        cur[k] = c.upstroke_a, c.downstroke_a
        wing.advance(th, w, 0.0, 1.0 / RATE_HZ)
    cur = np.roll(cur, delay, axis=0) * gain + offset_a + noise_a * rng.standard_normal((n, 2))
    return SimpleNamespace(t=t, seq=np.arange(n), phase=(w * t) % TWO_PI,
                           upstroke=cur[:, 0], downstroke=cur[:, 1])


def _data(p, found, rig_k: int, twin_k: int):
    rig = series(p, found['orbits'][rig_k], 4.0, 1, gain=1.1, offset_a=0.05, delay=2)
    twin = series(p, found['orbits'][twin_k], 4.0, 2, noise_a=0.0)
    step = SimpleNamespace(commanded_hz=F_HZ, reached_hz=F_HZ, settled_from_s=1.0,
                           settled_to_s=4.0)
    return SimpleNamespace(currents={'rig': rig, 'twin': twin}), [step]


@pytest.mark.slow
@pytest.mark.parametrize('rig_k, twin_k', [(0, 1), (1, 0)])
def test_different_orbits_are_flagged(case, rig_k, twin_k):
    p, found, cfg = case
    data, steps = _data(p, found, rig_k, twin_k)
    checks = orbit_checks(data, steps, 0.0, cfg)
    assert len(checks) == 1
    c = checks[0]
    assert c.orbits == 2 and c.differ
    # the check's own orbit search numbers the orbits as the one above does
    assert (c.rig_orbit, c.twin_orbit) == (rig_k, twin_k)
    assert 'DIFFERENT orbits' in c.line()


@pytest.mark.slow
@pytest.mark.parametrize('k', [0, 1])
def test_the_same_orbit_is_not_flagged(case, k):
    p, found, cfg = case
    data, steps = _data(p, found, k, k)
    c, = orbit_checks(data, steps, 0.0, cfg)
    assert not c.differ and c.rig_orbit == c.twin_orbit == k
    assert 'DIFFERENT' not in c.line()


@pytest.mark.slow
def test_the_rigs_phase_offset_is_applied(case):
    """sim_node adds rig_phase_offset_rad to the rig's angle: so does the check."""
    p, found, cfg = case
    data, steps = _data(p, found, 0, 0)
    data.currents['rig'].phase = (data.currents['rig'].phase - 0.7) % TWO_PI
    c, = orbit_checks(data, steps, 0.0, replace(cfg, rig_phase_offset_rad=0.7))
    assert not c.differ and c.rig_orbit == 0


def test_short_or_unreached_steps_are_left_out(case):
    p, found, cfg = case
    data, steps = _data(p, found, 0, 1)
    short = SimpleNamespace(commanded_hz=F_HZ, reached_hz=F_HZ, settled_from_s=1.0,
                            settled_to_s=1.5)
    stop = SimpleNamespace(commanded_hz=0.0, reached_hz=math.nan, settled_from_s=1.0,
                           settled_to_s=4.0)
    assert orbit_checks(data, [short, stop], 0.0, cfg) == []
    del data.currents['twin']
    assert orbit_checks(data, steps, 0.0, cfg) == []


def test_judge_needs_the_margin():
    assert judge([0.02, 0.08], 0.3) == 0
    assert judge([0.08, 0.02], 0.3) == 1
    assert judge([0.07, 0.08], 0.3) is None
    assert judge([math.nan, 0.08], 0.3) is None
    assert judge([0.5], 0.3) == 0


def test_analysis_json_and_the_page_say_so():
    differ = OrbitCheck(3.5, 3.381, 2, 0, 1, [0.02, 0.07], [0.06, 0.0], True)
    same = OrbitCheck(2.5, 2.5, 2, 1, 1, [0.07, 0.02], [0.06, 0.0], False)
    assert OrbitCheck.from_dict(differ.as_dict()) == differ
    analysis = {'orbit_check': [differ.as_dict(), same.as_dict()], 'frequency_steps': [
        {'commanded_hz': 3.5, 'reached_hz': 3.381, 'reached': False}]}
    ok, head, problems, notes = html_report.verdict(None, analysis)
    assert any('different orbits at 3.5 Hz (rig on orbit 0, twin on orbit 1)' in n
               for n in notes)
    page = html_report._orbits(analysis)
    assert 'id="orbits"' in page and page.count('<li') == 2
    assert 'DIFFERENT orbits' in page
    _, _, _, notes = html_report.verdict(None, {'orbit_check': [same.as_dict()]})
    assert not any('different orbits' in n for n in notes)


@pytest.mark.slow
@pytest.mark.parametrize('rig_k, twin_k', [(0, 1), (1, 1)])
def test_a_bag_where_they_differ_is_flagged_and_one_where_they_agree_is_not(
        case, tmp_path, capsys, rig_k, twin_k):
    """batwing-analyze on a rosbag2 bag: rig and twin streams (stamps from 100 s, both with
    the rig's crank phase, the twin's samples on the rig's stamps) and one 3.5 Hz command."""
    from batwing_analysis.offline import main
    from batwing_analysis.synthetic import write_currents_bag
    from batwing_common.topics import FLAP_COMMAND, full
    p, found, _ = case
    streams = {}
    for name, k, kw in (('rig', rig_k, {'gain': 1.1, 'offset_a': 0.05, 'delay': 2}),
                        ('twin', twin_k, {'noise_a': 0.0})):
        s = series(p, found['orbits'][k], 6.0, 5, **kw)
        streams[name] = {'t': 100.0 + s.t, 'phase': s.phase, 'upstroke': s.upstroke,
                         'downstroke': s.downstroke, 'seq': s.seq}
    cmd = full(FLAP_COMMAND)
    bag = write_currents_bag(tmp_path / 'bag', streams,
                             extra={cmd: flap_command_rows([(100.0, F_HZ, 0.0)])},
                             extra_types={cmd: 'batwing_msgs/msg/FlapCommand'})
    out = tmp_path / 'out'
    assert main([str(bag), '--out', str(out), '--no-figures']) == 0
    printed = capsys.readouterr().out
    doc = json.loads((out / 'analysis.json').read_text())
    (c,) = doc['orbit_check']
    assert c['orbits'] == 2 and (c['rig_orbit'], c['twin_orbit']) == (rig_k, twin_k)
    assert doc['orbits_differ'] is (rig_k != twin_k)
    assert ('DIFFERENT orbits' in printed) is (rig_k != twin_k)
    assert 'orbits: 3.5 Hz step' in printed
