"""The fit predicts each window on the orbit the rig is on (issue #22 section 2, "Orbits").

The case: the virtual rig's truth at c_v = 1e-3 N m s/rad flown on a staircase 1.75 -> 2.5 ->
2.75 Hz. At 2.5 and 2.75 Hz the wing has two settled orbits there (batwing_sim.orbits); the
plant's ramps from 1.75 Hz leave it on the one that the twin's run along the dwell path (each
dwell from the previous one's orbit, no ramps: the fit's old and only prediction) does not
reach at the truth.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from batwing_fit import cli, fit, orbit_choice, record
from batwing_fit.twin_model import OrbitHold, TwinModel

pytestmark = pytest.mark.slow   # fits on simulated records: seconds each, a shared record of ~7 s

LOW_CV = 1e-3
SETS = [f'c_v_n_m_s={LOW_CV}']
FREQS = [1.75, 2.5, 2.75]
DWELL = [16.0, 8.0, 8.0]


def _truth(sets):
    from batwing_rig import truth
    cfg = truth.load_plant(sets=sets)
    m = cfg.motor
    return {'c_v_n_m_s': dict(cfg.wing_overrides)['c_v_n_m_s'],
            'motor.efficiency': m.efficiency,
            'motor.torque_constant_n_m_per_a': m.torque_constant_n_m_per_a,
            'motor.no_load_current_a': m.no_load_current_a,
            'motor.stroke_share': m.stroke_share}


@pytest.fixture(scope='module')
def low_damping_record():
    cmds, length = record.staircase(FREQS, DWELL)
    return record.simulate(cmds, length, plant_sets=SETS, seed=3)


@pytest.fixture(scope='module')
def fits(low_damping_record):
    """The record fitted with the orbit choice and the old way (every window on the path's
    run), each on a fresh model."""
    new = fit.fit(low_damping_record, model=TwinModel(), check_model=False)
    old = fit.fit(low_damping_record, model=TwinModel(), check_model=False,
                  choose_orbits=False)
    return new, old


def test_the_case_has_two_orbits_and_the_path_reaches_the_other_one():
    """Checked first with the orbit finder: two orbits at 2.5 and 2.75 Hz at the truth's c_v,
    and the dwell path's run ends on the one a start from rest reaches, not the rig's."""
    from batwing_sim import orbits
    model = TwinModel()
    vals = {'c_v_n_m_s': LOW_CV}
    p = model.params(vals)
    for k, f in enumerate(FREQS[1:], start=1):
        found = orbits.orbits(p, f)     # the finder's default grid, not the fit's
        assert len(found['orbits']) == 2, orbits.describe(found)
        path_end = model.cycle(vals, f, FREQS[:k])
        on = orbits.nearest_orbit(found, path_end.u_end, path_end.ud_end)
        assert found['orbits'][on]['from_rest'], orbits.describe(found)
        # the two orbits' loads are close: upstroke work 2-4 % apart
        w = sorted(o['upstroke_work_j'] for o in found['orbits'])
        assert 0.01 < w[1] / w[0] - 1.0 < 0.05, orbits.describe(found)


def test_a_rig_on_the_orbit_the_path_misses_is_fitted_on_it_and_its_truth_recovered(fits):
    res, _ = fits
    truth = _truth(SETS)
    by_f = {w['frequency_hz']: w for w in res.per_window}
    assert sorted(by_f) == FREQS
    for f in (2.5, 2.75):
        orb = by_f[f]['orbit']
        assert orb['orbits_found'] == 2
        assert not orb['chosen']['from_path'] and orb['off_path']
        assert not orb['chosen']['from_rest']
        assert not orb['ambiguous']
        # the other orbit fits clearly worse
        assert orb['second_best_ratio'] > 1.5, orb['candidates']
        assert orb['chosen']['residual_rms_a'] == orb['candidates'][0]['residual_rms_a']
    assert by_f[1.75]['orbit']['orbits_found'] == 1
    assert by_f[1.75]['orbit']['chosen']['from_path']
    assert res.orbit_choice['off_path_hz'] == [2.5, 2.75]
    assert res.ok, res.reasons
    rel = {n: abs(res.values[n] / truth[n] - 1.0) for n in truth if n != 'motor.stroke_share'}
    assert rel['c_v_n_m_s'] < 0.15, rel
    assert rel['motor.efficiency'] < 0.05 and rel['motor.torque_constant_n_m_per_a'] < 0.05, rel
    assert rel['motor.no_load_current_a'] < 0.10, rel
    assert abs(res.values['motor.stroke_share'] - truth['motor.stroke_share']) < 0.02
    assert res.residual_fitted_a < 0.012


def test_fitted_on_the_path_only_the_same_record_fits_worse(fits):
    """The old way on the same record: a residual at least 1.5 times the chosen orbits', and
    c_v pulled off the truth to make up the other orbit's load (so the test above does not
    pass by construction: the choice is what recovers the truth)."""
    new, old = fits
    assert old.orbit_choice['enabled'] is False
    assert all(w['orbit'] is None for w in old.per_window)
    assert old.residual_fitted_a > 1.5 * new.residual_fitted_a, (old.residual_fitted_a,
                                                                 new.residual_fitted_a)
    assert abs(old.values['c_v_n_m_s'] / LOW_CV - 1.0) > \
        2.0 * abs(new.values['c_v_n_m_s'] / LOW_CV - 1.0)


def test_evaluate_scores_values_on_the_orbits_that_fit_best(fits, low_damping_record):
    """fit.evaluate (the held-out check) chooses the orbits too: the fitted values score the
    fit's own residual, and clearly worse with every window on the path's run."""
    res, _ = fits
    on, _ = fit.evaluate(low_damping_record, res.values, res.time_offset_s, model=TwinModel())
    path, _ = fit.evaluate(low_damping_record, res.values, res.time_offset_s,
                           model=TwinModel(), choose_orbits=False)
    assert on == pytest.approx(res.residual_fitted_a, rel=0.02)
    assert path > 1.5 * on


def test_fit_json_names_each_windows_orbit(fits, tmp_path):
    res, _ = fits
    doc = json.loads(json.dumps(cli.fit_json(res), default=cli._json_default))
    assert doc['orbit_choice']['off_path_hz'] == [2.5, 2.75]
    assert doc['orbit_choice']['ambiguous_hz'] == []
    for w in doc['per_frequency']:
        orb = w['orbit']
        chosen = orb['chosen']
        for key in ('index', 'from_rest', 'from_path', 'basin_share', 'fold_deg',
                    'q2_mean_deg', 'q2_amplitude_deg', 'poincare_q2_rad', 'residual_rms_a'):
            assert key in chosen, key
        assert len(orb['candidates']) == orb['orbits_found']
        assert all(c['residual_rms_a'] >= chosen['residual_rms_a'] for c in orb['candidates'])
        assert 0.0 < chosen['basin_share'] <= 1.0
        assert -17.0 < chosen['q2_mean_deg'] - chosen['q2_amplitude_deg']
        assert chosen['q2_mean_deg'] + chosen['q2_amplitude_deg'] < 21.3


def test_a_record_on_the_paths_orbits_fits_as_before():
    """One orbit per window (Table I's c_v + 30 %, the plant file's truth): the orbit choice
    changes nothing but round-off (held runs and path runs settle on the same orbit)."""
    cmds, length = record.staircase([1.75, 2.25], [16.0, 8.0])
    rec = record.simulate(cmds, length, seed=5)
    names = ('c_v_n_m_s', 'motor.efficiency', 'motor.torque_constant_n_m_per_a')
    new = fit.fit(rec, names, model=TwinModel(), check_model=False)
    old = fit.fit(rec, names, model=TwinModel(), check_model=False, choose_orbits=False)
    assert new.orbit_choice['off_path_hz'] == [] and new.orbit_choice['refits'] == 0
    assert all(w['orbit']['chosen']['from_path'] for w in new.per_window)
    for n in names:
        assert new.values[n] == pytest.approx(old.values[n], rel=1e-5), n
    assert new.time_offset_s == pytest.approx(old.time_offset_s, abs=1e-7)
    assert new.residual_fitted_a == pytest.approx(old.residual_fitted_a, rel=1e-4)


def test_two_orbits_that_fit_equally_well_are_ambiguous(low_damping_record):
    """A window whose measured waveform lies halfway between the two orbits' predictions is
    ambiguous; on one orbit's own prediction it is not, and that orbit is chosen."""
    model = TwinModel()
    truth = _truth(SETS)
    wins = fit.windows(low_damping_record, offsets=fit.sensor_offsets(low_damping_record)[:2])
    w = next(w for w in wins if w.frequency_hz == 2.5)
    prob = fit.Problem(model, [w], truth, [])
    cands, found = orbit_choice.candidates(model, truth, w.frequency_hz, w.path)
    assert len(cands) == 2 and len(found['orbits']) == 2
    preds = [prob.predict(w, truth, 0.0, c.cycle) for c in cands]

    def score(cyc):
        return prob.window_rms(w, truth, 0.0, cyc)

    w.up_a, w.down_a = (0.5 * (preds[0][0] + preds[1][0]), 0.5 * (preds[0][1] + preds[1][1]))
    ch = orbit_choice.choose_window(model, truth, w.frequency_hz, w.path, score)
    assert ch.report['ambiguous'] and ch.report['second_best_ratio'] < 1.01
    for k in (0, 1):
        w.up_a, w.down_a = preds[k]
        ch = orbit_choice.choose_window(model, truth, w.frequency_hz, w.path, score)
        assert not ch.report['ambiguous']
        assert ch.chosen.index == cands[k].index
        assert ch.report['chosen']['residual_rms_a'] < 1e-9


def test_a_held_window_follows_its_orbit_as_the_parameters_move():
    """Held on the orbit the path's run does not reach, the window stays on it as c_v moves
    (each run continued from the previous one's end), where the path's run changes orbit."""
    from batwing_sim import orbits
    model = TwinModel()
    f, path = 2.5, (1.75,)
    found = orbits.orbits(model.params({'c_v_n_m_s': LOW_CV}), f)
    other = next(o for o in found['orbits'] if not o['from_rest'])
    hold = OrbitHold(other['u0_rad'], other['ud0_rad_s'])
    for cv in np.linspace(LOW_CV, 1.3e-3, 7):
        vals = {'c_v_n_m_s': float(cv)}
        held = model.cycle(vals, f, path, hold)
        assert held.valid
        here = orbits.orbits(model.params(vals), f, n_u=6, n_ud=4, settle=30)
        k = orbits.nearest_orbit(here, held.u_end, held.ud_end)
        o = here['orbits'][k]
        d = math.hypot(held.u_end - o['u0_rad'],
                       (held.ud_end - o['ud0_rad_s']) / (2 * math.pi * f))
        assert d < 1e-6 and o['ud0_rad_s'] < 0.0, (cv, o)
    # the path's run is on the other (q2_dot > 0 at phase 0) orbit at the low end
    assert model.cycle({'c_v_n_m_s': LOW_CV}, f, path).ud_end > 0.0


def test_a_window_the_start_values_put_on_the_wrong_orbit_is_moved_and_refitted():
    """Started at 2.75 Hz with no ramp, the rig sits on the orbit a start from rest reaches.
    At the start values (c_v 2e-3) that orbit does not exist yet, so the 2.75 Hz window is held
    on the other branch, and the least squares follow it; chosen again at the fitted values,
    the window moves to the rest orbit and the fit is repeated from there. It ends where the
    path's run (here the rig's orbit) ends, on the truth."""
    cmds, length = record.staircase([2.75, 1.75], [16.0, 8.0], first_ramp_s=0.0)
    rec = record.simulate(cmds, length, plant_sets=SETS, seed=3)
    names = ('c_v_n_m_s', 'motor.efficiency', 'motor.torque_constant_n_m_per_a',
             'motor.no_load_current_a', 'motor.stroke_share')
    lines: list[str] = []
    new = fit.fit(rec, names, model=TwinModel(), check_model=False, progress=lines.append)
    old = fit.fit(rec, names, model=TwinModel(), check_model=False, choose_orbits=False)
    assert new.orbit_choice['refits'] == 1 and new.orbit_choice['settled']
    assert any('refitting on the orbits chosen at the fitted values' in m for m in lines)
    w = next(w for w in new.per_window if w['frequency_hz'] == 2.75)
    assert w['orbit']['chosen']['from_path'] and w['orbit']['orbits_found'] == 2
    assert w['orbit']['second_best_ratio'] > 1.5
    assert new.values['c_v_n_m_s'] == pytest.approx(LOW_CV, rel=0.05)
    assert new.residual_fitted_a == pytest.approx(old.residual_fitted_a, rel=0.02)


def test_an_orbit_the_start_values_lack_is_found_by_the_probe():
    """Started at 2.5 Hz with no ramp, the rig sits on an orbit that exists only below c_v
    0.00135, none of the start values' (2e-3): the first fit ends above it (c_v ~1.5e-3, a
    residual about 10 % of the waveform), the probe at 0.7 c_v finds that orbit fitting the
    2.5 Hz window best, and the second fit, started there, recovers the truth and is kept.
    The old way never leaves the first fit's c_v."""
    cmds, length = record.staircase([2.5, 1.75], [16.0, 8.0], first_ramp_s=0.0)
    rec = record.simulate(cmds, length, plant_sets=SETS, seed=3)
    names = ('c_v_n_m_s', 'motor.efficiency', 'motor.torque_constant_n_m_per_a',
             'motor.no_load_current_a', 'motor.stroke_share')
    lines: list[str] = []
    new = fit.fit(rec, names, model=TwinModel(), check_model=False, progress=lines.append)
    old = fit.fit(rec, names, model=TwinModel(), check_model=False, choose_orbits=False)
    probe = new.orbit_choice['probe']
    assert probe['kept'] and probe['residual_rms_a'] < 0.5 * probe['first_residual_rms_a']
    assert any('another orbit than its branch fits it best' in m for m in lines)
    assert new.values['c_v_n_m_s'] == pytest.approx(LOW_CV, rel=0.05)
    assert new.residual_fitted_a < 0.012
    w = next(w for w in new.per_window if w['frequency_hz'] == 2.5)
    assert w['orbit']['orbits_found'] == 2 and w['orbit']['second_best_ratio'] > 1.5
    assert abs(old.values['c_v_n_m_s'] / LOW_CV - 1.0) > 0.3
    assert old.residual_fitted_a > 3.0 * new.residual_fitted_a
