"""batwing-fit on virtual-rig records made straight from the plant library (no processes).

The virtual rig's truth (batwing_rig config/plant.yaml, --plant-set) is set away from the
twin's nominal Table I reading in both directions; the plant adds what the twin lacks (gearbox
Coulomb and viscous loss, armature L/R, sensor RC + delay, sensor zero and gain errors, supply
sag, noise, the ADC). Tolerances (README.md, "What the fit recovers"):

* c_v within 15 %: it is seen through the wing's orbit and the shoulder damping torque; the
  time offset (sensor RC + delay, correlated with c_v at -0.9) takes up part of its signature.
* efficiency and K_t within 5 % each, their product within 3 %: the back-driven part of the
  stroke (current ~ eta / K_t) separates them from the motoring part (~ 1 / (eta K_t)); the
  sensor gain errors (+1.2 %, -1 %) bias both.
* no-load current within 10 % of the motor's own: the twin's current model has the gearbox's
  Coulomb + viscous loss (batwing_fit.twin_model.RIG_DEFAULTS), so nothing else hides in it;
  the armature resistance within 10 % (from the duty).
* stroke share within 0.02 (absolute).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from batwing_fit import cli, fit, record
from batwing_fit.twin_model import TwinModel

FIT_F = [1.75, 2.25, 2.75]          # fitted dwells
FIT_DWELL = [16.0, 8.0, 8.0]
HELD_F = [2.0, 2.5]                 # held out (other frequencies)
HELD_DWELL = [16.0, 8.0]

DRAWS = {
    # name: plant overrides (the default truth is config/plant.yaml: c_v +30 %, eta -8 %,
    # K_t +6.5 %, I_0 +13 %, share 0.64 against 0.6)
    'file_default': [],
    'below_nominal': ['c_v_n_m_s=1.7e-3', 'motor.efficiency=0.66',
                      'motor.torque_constant_n_m_per_a=2.15e-3',
                      'motor.no_load_current_a=0.13', 'motor.stroke_share=0.56'],
    'mixed': ['c_v_n_m_s=2.3e-3', 'motor.efficiency=0.52',
              'motor.torque_constant_n_m_per_a=2.2e-3', 'motor.no_load_current_a=0.19',
              'motor.stroke_share=0.62', 'sensor.delay_s=2e-3'],
}


@pytest.fixture(scope='module')
def model():
    return TwinModel()


def _record(sets, freqs=FIT_F, dwell=FIT_DWELL, seed=1):
    cmds, length = record.staircase(freqs, dwell)
    return record.simulate(cmds, length, plant_sets=sets, seed=seed)


def _truth(sets):
    from batwing_rig import truth
    cfg = truth.load_plant(sets=sets)
    m = cfg.motor
    return cfg, {'c_v_n_m_s': dict(cfg.wing_overrides)['c_v_n_m_s'],
                 'motor.efficiency': m.efficiency,
                 'motor.torque_constant_n_m_per_a': m.torque_constant_n_m_per_a,
                 'motor.no_load_current_a': m.no_load_current_a,
                 'motor.stroke_share': m.stroke_share}


@pytest.fixture(scope='module')
def default_fit(model):
    rec = _record([])
    return rec, fit.fit(rec, model=model)


@pytest.mark.slow
@pytest.mark.parametrize('draw', list(DRAWS))
def test_the_fit_recovers_the_virtual_rigs_truth(draw, model, default_fit):
    sets = DRAWS[draw]
    rec, res = default_fit if draw == 'file_default' else (None, None)
    if res is None:
        rec = _record(sets, seed=7)
        res = fit.fit(rec, model=model)
    cfg, truth = _truth(sets)
    assert res.not_identifiable == {}, res.correlations
    v = res.values
    nominal = TwinModel().params({})
    # the draws are away from the nominal reading: the check below is not trivially met
    assert abs(truth['c_v_n_m_s'] / nominal.c_v_n_m_s - 1) > 0.1
    assert v['c_v_n_m_s'] == pytest.approx(truth['c_v_n_m_s'], rel=0.15)
    assert v['motor.efficiency'] == pytest.approx(truth['motor.efficiency'], rel=0.05)
    assert v['motor.torque_constant_n_m_per_a'] == pytest.approx(
        truth['motor.torque_constant_n_m_per_a'], rel=0.05)
    assert v['motor.efficiency'] * v['motor.torque_constant_n_m_per_a'] == pytest.approx(
        truth['motor.efficiency'] * truth['motor.torque_constant_n_m_per_a'], rel=0.03)
    m = cfg.motor
    # the twin's current model has the gearbox loss: the motor's own no-load current
    assert v['motor.no_load_current_a'] == pytest.approx(m.no_load_current_a, rel=0.10)
    assert v['motor.resistance_ohm'] == pytest.approx(m.resistance_ohm, rel=0.10)
    assert v['motor.stroke_share'] == pytest.approx(truth['motor.stroke_share'], abs=0.02)
    # the sensor zero the fit measured while the motors were off is the plant's
    assert res.sensor_offsets_a[0] == pytest.approx(cfg.sensor_offset_up_a, abs=0.005)
    assert res.sensor_offsets_a[1] == pytest.approx(cfg.sensor_offset_down_a, abs=0.005)
    assert res.residual_fitted_a < 0.25 * res.residual_nominal_a
    assert res.verdict == 'ok' and res.model_error['findings'] == []
    for name in fit.DEFAULT_FIT:      # each interval is a real interval around the value
        lo, hi = res.ci95[name]
        assert lo < v[name] < hi


@pytest.mark.slow
def test_held_out_the_fitted_twin_predicts_other_frequencies_three_times_better(
        model, default_fit):
    _, res = default_fit
    held = _record([], freqs=HELD_F, dwell=HELD_DWELL, seed=11)
    nominal_rms, _ = fit.evaluate(held, res.start, None, model=model)
    fitted_rms, _ = fit.evaluate(held, res.values, res.time_offset_s, model=model)
    freqs = {w.frequency_hz for w in fit.windows(held)}
    assert freqs == set(HELD_F) and not freqs & set(FIT_F)
    assert fitted_rms <= nominal_rms / 3.0, (fitted_rms, nominal_rms)


@pytest.mark.slow
def test_a_pair_the_data_cannot_separate_is_reported_as_its_product(model, default_fit):
    """K_t and the gear ratio only ever appear as N K_t in the currents."""
    rec, _ = default_fit
    names = list(fit.DEFAULT_FIT) + ['motor.gear_ratio']
    res = fit.fit(rec, names, model=model)
    key = 'motor.torque_constant_n_m_per_a*motor.gear_ratio'
    assert list(res.not_identifiable) == [key]
    combo = res.not_identifiable[key]
    assert combo['correlation'] < -fit.NON_IDENTIFIABLE_CORR
    assert combo['value'] == pytest.approx(58.0 * 2.45e-3, rel=0.05)
    doc = cli.fit_json(res)
    for name in ('motor.torque_constant_n_m_per_a', 'motor.gear_ratio'):
        assert doc['parameters'][name]['value'] is None
        assert doc['parameters'][name]['identifiable'] is False
    assert doc['not_identifiable'][key]['ci95'][0] < combo['value'] < \
        doc['not_identifiable'][key]['ci95'][1]
    json.dumps(doc)


@pytest.mark.slow
def test_outputs_follow_the_schema_and_params_yaml_is_a_wing_file(default_fit, tmp_path,
                                                                  model):
    from batwing_sim.params import load_params
    _, res = default_fit
    doc = cli.fit_json(res)
    assert set(doc) >= {'parameters', 'residual_rms_a', 'frequencies_hz', 'correlations'}
    for name in fit.DEFAULT_FIT:
        entry = doc['parameters'][name]
        assert set(entry) >= {'value', 'ci95', 'nominal'}
        assert len(entry['ci95']) == 2
    assert set(doc['residual_rms_a']) == {'nominal', 'fitted'}
    assert doc['frequencies_hz'] == FIT_F
    assert 'c_v_n_m_s|motor.efficiency' in doc['correlations']
    path = tmp_path / 'params.yaml'
    path.write_text(cli.params_yaml(res, None, 'test'))
    p = load_params(str(path))
    assert p.c_v_n_m_s == pytest.approx(res.values['c_v_n_m_s'])
    assert p.motor.efficiency == pytest.approx(res.values['motor.efficiency'])
    names = cli.figures(res, model, tmp_path)
    assert all((tmp_path / n).stat().st_size > 1000 for n in names)


def test_a_record_too_short_to_fit_is_refused_in_one_line():
    cmds, _ = record.staircase([2.0], [3.0])
    rec = record.simulate(cmds, 5.0)
    with pytest.raises(record.FitInputError) as info:
        fit.fit(rec)
    assert 'too short' in str(info.value) and '\n' not in str(info.value)


def test_steady_samples_drop_gaps_stops_and_saturation():
    f = 2.0
    t = np.arange(0, 10, 0.002)
    ph = (2 * math.pi * f * t) % (2 * math.pi)
    ph[(t > 4.0) & (t < 4.3)] = ph[np.searchsorted(t, 4.0)]      # the crank stood (watchdog)
    keep = fit.steady_samples(t, ph, f, settle_s=1.0)
    assert keep[t < 3.8].all() and not keep[(t > 3.95) & (t < 5.3)].any() and keep[t > 5.4].all()
    duty = np.where((t > 7) & (t < 7.1), 0.95, 0.5)
    keep = fit.steady_samples(t, (2 * math.pi * f * t) % (2 * math.pi), f, 1.0, duty=duty)
    assert not keep[(t > 7) & (t < 8.05)].any() and keep[t > 8.2].all()


@pytest.mark.slow
def test_compare_twins_scores_a_fitted_file_against_the_nominal_twin(default_fit, tmp_path):
    """What batwing-run --twin-params prints: the twin on the fitted file predicts a held-out
    record three times better than the nominal twin; on the nominal file, equally well."""
    rec, res = default_fit
    path = tmp_path / 'params.yaml'
    path.write_text(cli.params_yaml(res, None, 'test'))
    held = _record([], freqs=HELD_F, dwell=HELD_DWELL, seed=11)
    nominal, on_file = fit.compare_twins(held, str(path))
    assert on_file <= nominal / 3.0, (on_file, nominal)
    from batwing_sim.params import DEFAULT_PATH
    same = fit.compare_twins(held, DEFAULT_PATH)
    assert same[1] == pytest.approx(same[0], rel=1e-9)


# --- issue #22: never a traceback, never a silent wrong answer; truths at scale ------------

def _folded_record():
    """A staircase on a plant without end stops at low joint damping whose start from rest
    folds the wing through its valid fold range (the start-up transient peaks at q2 ~21.2 deg
    against the 21.27 deg limit; at c_v 1e-3 most command times tip it over, this one does):
    the shared fit-crash bag's case, its currents about a third of a physical wing's."""
    cmds, length = record.staircase([1.75, 2.25, 2.75], [16.0, 8.0, 8.0])
    return record.simulate(cmds, length, plant_sets=['c_v_n_m_s=1e-3',
                                                     'stops.stiffness_n_m_per_rad=0'])


@pytest.mark.slow
def test_a_rig_whose_wing_folded_through_is_refused_with_reasons_not_fitted(model):
    rec = _folded_record()
    assert rec.rig_events['wing_domain_exits'] >= 1       # the plant's own count
    res = fit.fit(rec, model=model)
    assert not res.ok and res.verdict == 'refused'
    assert any('left the model' in r for r in res.reasons)
    rec.rig_events = {}                 # a bag whose rig reports nothing: the data alone
    res = fit.fit(rec, model=model)
    assert not res.ok
    assert any('below those of any physical twin' in r or 'cannot reproduce' in r
               for r in res.reasons), res.reasons
    doc = cli.fit_json(res)
    assert doc['verdict'] == 'refused' and '\n' not in doc['reason']
    json.dumps(doc, default=cli._json_default)


def test_an_orbit_outside_the_valid_domain_is_a_rejected_step_not_a_crash(model):
    """At c_v 1e-5 the twin's wing does not settle inside the fold range: the cycle is invalid
    (NaN currents, a reason) and the residual all NaN, which least_squares rejects."""
    from batwing_sim import monitor
    cyc = model.cycle({'c_v_n_m_s': 1e-5}, 1.75)
    lo, hi = monitor.fold_range_rad(model.params({}))
    assert not cyc.valid and ('fold range' in cyc.invalid or 'not finite' in cyc.invalid)
    assert not (lo < cyc.q2_min_rad and cyc.q2_max_rad < hi)   # NaN compares False too
    _, up, _ = model.currents({'c_v_n_m_s': 1e-5}, 1.75)
    assert np.isnan(up).all()
    ok = model.cycle({}, 1.75)
    assert ok.valid and lo < ok.q2_min_rad < ok.q2_max_rad < hi


@pytest.mark.slow
def test_the_time_offset_is_found_over_its_whole_range(model, default_fit):
    """Currents delayed by 20 ms more than the rig's sensor chain: the global search finds it
    (a local search from 0 ms sits in the nearest dip), and the fit reports the full
    correlation matrix and its condition number."""
    rec, res0 = default_fit
    shifted = record.RigRecord(rec.t_s, np.interp(rec.t_s - 0.02, rec.t_s, rec.up_a),
                               np.interp(rec.t_s - 0.02, rec.t_s, rec.down_a), rec.phase_rad,
                               rec.commands, rec.duty, rec.status_t_s, rec.status_enabled)
    res = fit.fit(shifted, model=model)
    assert res.time_offset_s == pytest.approx(res0.time_offset_s + 0.02, abs=1e-3)
    m = np.array(res.correlation_matrix['matrix'])
    n = len(fit.DEFAULT_FIT) + 1
    assert m.shape == (n, n) and np.allclose(np.diag(m), 1.0)
    assert res.correlation_matrix['names'][-1] == fit.TIME_OFFSET
    assert 1.0 <= res.condition_number < 1e4


@pytest.mark.slow
@pytest.mark.parametrize('index', [0, 1])
def test_held_out_truths_drawn_over_the_ranges_are_recovered(index):
    """Two truths of bench/fit_truths.py's draw (seed 3) over the stated ranges, on the
    installed identification profile: every parameter within its tolerance, against the
    plant's truth (not the fit's own output)."""
    from pathlib import Path

    from batwing_fit import truths
    prof = Path(__file__).resolve().parents[3] / 'src' / 'batwing_bringup' / 'config' / \
        'profiles' / 'identification.yaml'
    t = truths.draw(2, 3)[index]
    out = truths.run_truth(index, t, 3, str(prof))
    assert 'failure' not in out, out.get('failure')
    assert out['verdict'] == 'ok', out['reasons']
    bad = {n: e for n, e in out['errors'].items() if not out['ok'][n]}
    assert not bad, (t, out['errors'])


# --- issue #22 section 5: a wing that is not the twin's -----------------------------------

BUILT_F = [1.75, 2.0, 2.25, 2.5]      # the built wing's drive saturates at 2.75 Hz
BUILT_DWELL = [14.0, 7.0, 7.0, 7.0]


@pytest.fixture(scope='module')
def built_wing():
    """The identification staircase on a rig with the built wing's links (plant preset
    built-wing: 37.2 / 68.1 / 106.9 mm against Table I's 34 / 62 / 94), fitted with the
    default set on the Table I twin."""
    rec = _record(['preset=built-wing'], freqs=BUILT_F, dwell=BUILT_DWELL, seed=5)
    return rec, fit.fit(rec, model=TwinModel())


@pytest.mark.slow
def test_a_built_wing_is_reported_as_a_model_error_not_absorbed(built_wing, default_fit):
    _, res = built_wing
    me = res.model_error
    assert res.ok and res.verdict == 'model_error'
    assert me['geometry']['explained_share'] >= fit.GEOMETRY_EXPLAINED
    assert me['geometry']['suggested_scale'] > 1.05     # the built links are 9-14 % longer
    assert any('length scale' in f for f in me['findings'])
    # the report: residual against crank phase and frequency, held-out prediction
    rows = me['structure']['per_window']
    assert [r['frequency_hz'] for r in rows] == BUILT_F
    assert len(rows[0]['upstroke']['harmonics_a']) == fit.HARMONICS
    assert len(me['structure']['by_phase']['upstroke_a']) == 60
    assert {d['frequency_hz'] for d in me['held_out']['per_window']} == set(BUILT_F)
    assert me['held_out']['residual_rms_a'] > 0.0
    # on the twin's own structure (the default plant) the same checks find nothing
    _, ok = default_fit
    assert ok.model_error['geometry']['explained_share'] < 0.1
    assert ok.model_error['held_out']['ratio'] < fit.HELD_OUT_RATIO
    doc = cli.fit_json(res)
    assert doc['verdict'] == 'model_error' and doc['model_error']['findings']
    json.dumps(doc, default=cli._json_default)


@pytest.mark.slow
def test_fitting_a_length_scale_predicts_held_out_frequencies_again():
    """--fit DEFAULT,length_scale on the built wing: fitted on 1.75 / 2.25 Hz, the twin
    predicts 2.0 / 2.5 Hz within a third of the nominal twin's residual, better than the
    default set does, and recovers the plant's efficiency (plant.yaml: 0.55)."""
    model = TwinModel()
    train = _record(['preset=built-wing'], freqs=[1.75, 2.25], dwell=[14.0, 8.0], seed=6)
    held = _record(['preset=built-wing'], freqs=[2.0, 2.5], dwell=[14.0, 8.0], seed=7)
    names = list(fit.DEFAULT_FIT) + ['length_scale']
    geo = fit.fit(train, names, model=model, check_model=False)
    plain = fit.fit(train, model=model, check_model=False)
    nominal_rms, _ = fit.evaluate(held, geo.start, None, model=model)
    geo_rms, _ = fit.evaluate(held, geo.values, geo.time_offset_s, model=model)
    plain_rms, _ = fit.evaluate(held, plain.values, plain.time_offset_s, model=model)
    assert geo_rms <= nominal_rms / 3.0, (geo_rms, nominal_rms)
    assert geo_rms < 0.8 * plain_rms, (geo_rms, plain_rms)
    assert 1.05 < geo.values['length_scale'] < 1.2
    # with the length scale the fitted values are the plant's again
    assert geo.values['motor.efficiency'] == pytest.approx(0.55, rel=0.05)
    assert plain.values['motor.efficiency'] < 0.55 * 0.95     # the default set absorbed it
