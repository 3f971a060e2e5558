"""batwing-explore: seeded NSGA-II over membrane designs; the same on 2 dask workers; YAMLs
that load as the design."""

import json

import pytest

from batwing_sim import distributed, explore
from batwing_sim.params import load_params

SMALL = dict(population=6, generations=2, seed=3, steps=60, settle=25, n_best=2,
             sweep_freqs=(2.0, 4.0))


def _explore(tmp_path, name, workers):
    with distributed.Evaluator(str(tmp_path / f'{name}.jsonl'), workers=workers, batch_size=3,
                               progress=False) as ev:
        return explore.explore(None, ev, (2.5,), **SMALL), ev.tasks_run


@pytest.fixture(scope='module')
def single(tmp_path_factory):
    return _explore(tmp_path_factory.mktemp('x'), 'single', 0)[0]


@pytest.mark.slow
def test_search_is_seeded_and_complete(single, tmp_path):
    trials = single['trials']
    assert len(trials) == 12 and {t['generation'] for t in trials} == {0, 1}
    for t in trials:
        for k, (lo, hi, _) in explore.SPACE.items():
            assert lo <= t['design'][k] <= hi
    done = [t for t in trials if t['state'] == 'complete']
    feasible = [t for t in done if t['feasible']]
    assert feasible and single['pareto_front']
    for t in done:
        assert t['feasible'] == (t['downstroke_lift_kept'] >= explore.MIN_DOWNSTROKE_LIFT)
    # the front: feasible designs that no other feasible design dominates
    for n in single['pareto_front']:
        a = next(t for t in feasible if t['number'] == n)
        assert not any(b['upstroke_saving'] > a['upstroke_saving']
                       and b['mean_lift_n'] > a['mean_lift_n'] for b in feasible)
    again, _ = _explore(tmp_path, 'again', 0)
    assert again == single


@pytest.mark.slow
def test_two_local_workers_equal_one_process(single, tmp_path):
    data, tasks = _explore(tmp_path, 'local', 2)
    assert tasks > 0 and data == single


def test_design_yaml_loads_as_the_design(single, tmp_path):
    b = single['best'][0]
    path = tmp_path / 'd.yaml'
    path.write_text(explore.design_yaml(None, b['design'], 'test design'))
    p = load_params(str(path))
    assert p.k_n_per_m == b['design']['k_n_per_m'] and p.l0_m == b['design']['l0_m']
    assert p.x_lr_m == pytest.approx(b['design']['x_lr_fraction'] * p.c_r_m, rel=1e-15)
    assert p.x_lt_m == pytest.approx(b['design']['x_lt_fraction'] * p.c_t_m, rel=1e-15)
    assert p.c_v_n_m_s == load_params().c_v_n_m_s      # the rest is the base file
    assert set(b['tip_paths_m']) == {'2.5'} and len(b['fold_vs_frequency']['fold_deg']) == 2


def test_the_chosen_designs_say_which_orbit_the_main_jobs_ramp_reaches(single):
    lists = [found for b in single['best']
             for found in b['orbits_with_uniform_stiffness'].values()]
    assert any(lists), 'no chosen design has a settled orbit to judge'
    for b in single['best']:
        for f, found in b['orbits_with_uniform_stiffness'].items():
            assert sum(o['from_main_job_ramp'] for o in found) <= 1
            assert sum(o['from_rest'] for o in found) <= 1
            if len(found) == 1:     # one orbit: every start reaches it
                assert found[0]['from_main_job_ramp'] and found[0]['from_rest'], (f, found)


@pytest.mark.slow
def test_cli_writes_front_plots_and_designs(tmp_path):
    out = tmp_path / 'x'
    assert explore.main(['--out', str(out), '--population', '4', '--generations', '1',
                         '--steps', '40', '--settle', '20', '--freqs', '3', '--best', '1',
                         '--workers', '0', '--uniform-stiffness']) == 0
    data = json.loads((out / 'explore.json').read_text())
    assert all(t['design']['chord_weighting'] == 0.0 for t in data['trials'])
    for name in ('pareto.png', 'best_tip_paths.png', 'best_fold_vs_frequency.png'):
        assert (out / name).stat().st_size > 5000
    yamls = list((out / 'designs').glob('*.yaml'))
    assert len(yamls) == len(data['best']) == 1
    load_params(str(yamls[0]))
