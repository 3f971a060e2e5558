"""The SIMD batch kernel (batwing_sim.lanes) against today's kernels, and the orbit finder."""

import math

import numpy as np
import pytest

from batwing_sim import fast, lane_math, lanes, monitor, orbits
from batwing_sim.params import VECTOR_FIELDS, load_params


def test_generated_lanes_file_is_current():
    with open(lanes.GENERATED_LANES, encoding='utf-8') as fh:
        assert fh.read() == lanes.generate_source()


def test_lane_sin_cos_within_two_ulp_of_libm():
    x = np.concatenate([np.linspace(-60.0, 60.0, 20001), [0.0, 1e-300, math.pi / 4, 1e5]])
    s = np.array([lane_math.lane_sin(v) for v in x[::7]])
    c = np.array([lane_math.lane_cos(v) for v in x[::7]])
    assert np.all(np.abs(s - np.sin(x[::7])) <= 2 * np.spacing(1.0) * np.maximum(
        1e-300, np.abs(np.sin(x[::7]))) + 2.3e-16)
    assert np.max(np.abs(c - np.cos(x[::7]))) <= 2.3e-16
    assert math.isnan(lane_math.lane_sin(math.nan)) and math.isnan(lane_math.lane_cos(1e12))


def _wings(n, f_lo=2.0, f_hi=3.5):
    p = load_params()
    rng = np.random.default_rng(1)
    Pm = np.tile(p.vector(), (n, 1))
    Pm[:, VECTOR_FIELDS.index('kw')] *= rng.uniform(0.9, 1.1, n)
    w = 2 * np.pi * np.linspace(f_lo, f_hi, n)
    return p, Pm, np.full(n, p.amplitude_rad), w, np.full(n, p.q1_mean_rad)


@pytest.mark.slow
@pytest.mark.parametrize('threads', [1, 2])
def test_cosine_batch_equals_todays_kernel(threads):
    p, Pm, A, w, qm = _wings(11)
    u0 = np.linspace(-0.05, 0.15, 11)
    ud0 = np.linspace(-2.0, 2.0, 11)
    ref = fast.cosine_batch(Pm, A, w, qm, u0, ud0, 2.5e-3, 800, 40)
    new = lanes.cosine_batch(Pm, A, w, qm, u0, ud0, 2.5e-3, 800, 40, threads=threads)
    for a, b in zip(ref, new):
        assert np.all(np.isfinite(a))
        assert np.max(np.abs(a - b)) < 1e-12


@pytest.mark.slow
def test_orbit_batch_equals_todays_kernel_with_variants():
    p, Pm, A, w, qm = _wings(9, 1.5, 6.0)
    u0 = np.full(9, 0.04)
    ud0 = np.zeros(9)
    beta = np.array([0, 1, -1, 0.5, 0, 0, -0.3, 0, 1.0])
    hold = np.array([0, 0, 0, 0, 1, 0, 0, 1, 0], float)
    ref = fast.orbit_batch(Pm, A, w, qm, u0, ud0, beta, hold, 200, 3, 1)
    new = lanes.orbit_batch(Pm, A, w, qm, u0, ud0, beta, hold, 200, 3, 1)
    for a, b in zip(ref, new):
        assert np.max(np.abs(a - b)) < 1e-12
    assert np.all(new[0][4] == 0.04)   # held


def test_domain_exit_is_flagged():
    p, Pm, A, w, qm = _wings(3)
    lo, hi = monitor.fold_range_rad(p)
    us, uds, ex = lanes.cosine_batch(Pm, A, w, qm, np.array([0.05, hi - 1e-3, 0.05]),
                                     np.array([0.0, 80.0, 0.0]), 2.5e-3, 200, 200, lo=lo, hi=hi)
    assert ex[0] == -1 and ex[2] == -1
    assert 0 <= ex[1] < 200


def test_two_orbits_at_3p5_hz_with_round_off_residual():
    p = load_params()
    found = orbits.orbits(p, 3.5, n_u=8, n_ud=6, settle=60)
    assert len(found['orbits']) == 2, orbits.describe(found)
    folds = sorted(o['fold_deg'] for o in found['orbits'])
    assert folds[0] == pytest.approx(11.65, abs=0.05) and folds[1] == pytest.approx(11.93,
                                                                                    abs=0.05)
    for o in found['orbits']:
        assert o['residual'] < 1e-11 and o['stable']
    shares = sum(o['basin_share'] for o in found['orbits'])
    assert shares + found['left_domain_share'] + found['unsettled_share'] == pytest.approx(1.0)
    # the node's API: the orbit's own Poincare point is nearest itself, and settles onto it
    for k, o in enumerate(found['orbits']):
        assert orbits.nearest_orbit(found, o['u0_rad'], o['ud0_rad_s']) == k
    assert found['rest'] is not None
    rest = found['orbits'][found['rest']]
    assert orbits.settle_to(p, found, rest['u0_rad'] + 1e-4, rest['ud0_rad_s']) == found['rest']


def test_one_orbit_at_2p5_hz():
    found = orbits.orbits(load_params(), 2.5, n_u=8, n_ud=6, settle=60)
    assert len(found['orbits']) == 1, orbits.describe(found)
    assert found['orbits'][0]['from_rest']


def test_starts_outside_the_domain_are_counted_not_clustered():
    found = orbits.orbits(load_params(), 2.5, n_u=4, n_ud=3, ud_max=60.0, settle=20)
    assert found['left_domain_share'] > 0.0
    assert all(o['basin_share'] < 1.0 for o in found['orbits'])


@pytest.mark.slow
def test_orbits_cli_writes_map_and_resumes(tmp_path, capsys):
    import json

    from batwing_sim import orbit_map
    args = ['--out', str(tmp_path), '--freqs', '3.5', '--cv-scales', '1', '--k-scales', '1,2',
            '--grid', '4x3', '--settle', '40', '--basin-points', '3.5:1:1', '--workers', '0']
    assert orbit_map.main(args) == 0
    data = json.loads((tmp_path / 'orbits.json').read_text())
    assert len(data['points']) == 2 and data['wing_runs'] == 2 * 13
    for pt in data['points']:
        assert pt['left_domain_share'] + pt['unsettled_share'] + sum(
            o['basin_share'] for o in pt['orbits']) == pytest.approx(1.0)
        for o in pt['orbits']:
            for key in ('fold_deg', 'upstroke_work_j', 'cycle_work_j', 'mean_lift_n'):
                assert math.isfinite(o[key])
    assert (tmp_path / 'coexistence.png').stat().st_size > 5000
    assert (tmp_path / 'basins.png').stat().st_size > 5000
    capsys.readouterr()
    assert orbit_map.main(args) == 0
    assert '2 from' in capsys.readouterr().err     # resumed: nothing recomputed


@pytest.mark.slow
def test_efficiency_reports_every_orbit(tmp_path):
    from batwing_sim import distributed, efficiency
    p = load_params()
    with distributed.Evaluator(str(tmp_path / 'r.jsonl'), workers=0, progress=False,
                               log=lambda m: None) as ev:
        data = efficiency.compute(p, [3.5], ev, steps=400, settle=40,
                                  variants=('folding', 'no_network', 'held_extended'))
    rows = data['orbits_by_frequency']['3.5']['folding']
    assert len(rows) == 2
    sav = sorted(r['upstroke_saving'] for r in rows)
    assert sav[0] == pytest.approx(0.039, abs=0.002) and sav[1] == pytest.approx(0.057,
                                                                                 abs=0.002)
    assert sum(r['from_rest'] for r in rows) == 1
    assert 'on every orbit' in data['conclusion_per_orbit']


@pytest.mark.slow
def test_the_orbit_a_ramped_start_reaches_and_the_step_start_agree_with_the_finder():
    """reached_by_ramp runs the command-schedule twin (batwing_sim.twin, its own integrator):
    with no ramp it lands on the finder's from_rest orbit (the SIMD kernel's step start); the
    main job's 1 s ramp to 3.5 Hz lands on the other one (MODEL.md, 'Which orbit a start
    reaches'); with one orbit (2.5 Hz) every start reaches it."""
    p = load_params()
    found = orbits.orbits(p, 3.5, n_u=10, n_ud=10)
    assert len(found['orbits']) == 2 and found['rest'] is not None
    assert orbits.reached_by_ramp(p, found, ramp_s=0.0) == found['rest']
    ramped = orbits.reached_by_ramp(p, found)
    assert ramped is not None and ramped != found['rest']
    one = orbits.orbits(p, 2.5, n_u=6, n_ud=6)
    assert len(one['orbits']) == 1
    assert orbits.reached_by_ramp(p, one) == 0 == orbits.reached_by_ramp(p, one, ramp_s=0.0)
