"""The virtual rig's truth (config/plant.yaml, batwing_rig/truth.py) and its unmodelled effects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from batwing_rig import truth
from batwing_rig.plant import A_PER_COUNT_ACS712_5A, PlantConfig, RigPlant
from batwing_sim.params import load_params


def test_the_truth_differs_from_the_twins_table1_reading_by_realistic_amounts():
    cfg = truth.load_plant()
    nominal = load_params()
    wing = dict(cfg.wing_overrides)
    pairs = {'c_v_n_m_s': (wing['c_v_n_m_s'], nominal.c_v_n_m_s)}
    for key in ('efficiency', 'torque_constant_n_m_per_a', 'no_load_current_a',
                'stroke_share'):
        pairs[key] = (getattr(cfg.motor, key), getattr(nominal.motor, key))
    for key, (plant, twin) in pairs.items():
        assert 0.03 <= abs(plant / twin - 1.0) <= 0.5, key
    # effects the twin does not have
    for name in ('electrical_tau_s', 'gearbox_coulomb_n_m', 'supply_internal_ohm',
                 'sensor_filter_hz', 'sensor_delay_s'):
        assert getattr(cfg, name) > 0.0, name
    assert cfg.sensor_offset_up_a != 0.0 and cfg.sensor_offset_down_a != 0.0
    assert cfg.sensor_gain_up != 1.0 and cfg.sensor_gain_down != 1.0
    plant = RigPlant(config=cfg)
    assert plant.wing_params.c_v_n_m_s == wing['c_v_n_m_s']
    assert plant.motor == cfg.motor


def test_plant_set_overrides_every_kind_of_key_and_the_environment_adds_more():
    cfg = truth.load_plant(sets=['motor.efficiency=0.5', 'sensor.delay_s=0.002',
                                 'c_v_n_m_s=1e-3', 'k_n_per_m=30'])
    assert cfg.motor.efficiency == 0.5
    assert cfg.sensor_delay_s == 0.002
    assert dict(cfg.wing_overrides) == {'c_v_n_m_s': 1e-3, 'k_n_per_m': 30}
    assert RigPlant(config=cfg).wing_params.k_n_per_m == 30
    env = truth.env_sets({truth.ENV_PLANT_SET: 'gearbox.coulomb_n_m=0;supply.voltage_v=7'})
    assert truth.load_plant(sets=env).supply_v == 7.0
    summary = truth.truth_summary(cfg)
    assert summary['motor.efficiency'] == 0.5 and summary['sensor.delay_s'] == 0.002


@pytest.mark.parametrize('entry, words', [
    ('motor.eficiency=0.5', ['motor.eficiency', 'unknown key', 'motor.efficiency',
                             'sensor.delay_s', 'c_v_n_m_s']),
    ('motor.efficiency=abc', ['motor.efficiency', "'abc'", 'bad value']),
    ('motor.efficiency=1.5', ['motor.efficiency', '1.5']),
    ('sensor.gain_up=0', ['sensor.gain_up', 'bad value']),
    ('sensor.delay_s=-1', ['sensor_delay_s', '-1']),
    ('c_v_n_m_s=.nan', ['c_v_n_m_s', 'nan']),
    ('novalue', ['novalue', 'KEY=VALUE']),
])
def test_a_bad_plant_set_is_one_line_naming_it(entry, words):
    with pytest.raises(truth.PlantSetError) as info:
        truth.load_plant(sets=[entry])
    text = str(info.value)
    assert '\n' not in text
    for w in words:
        assert w in text


def _steady(cfg: PlantConfig, f: float = 2.0, seconds: float = 2.0, wing: bool = False):
    plant = RigPlant(config=cfg)
    t = 0.0
    while t < seconds - 1e-9:
        t += 0.002
        plant.step_to(t, min(f, f * t / 0.3), 0.0, True, 1.0)
    return plant, t


def test_gearbox_coulomb_friction_adds_its_torque_through_the_gearbox():
    base = dict(noise_counts=0.0, wing=False)
    ideal, _ = _steady(PlantConfig(**base))
    rough, _ = _steady(PlantConfig(**base, gearbox_coulomb_n_m=2e-3))
    m = ideal.motor
    extra = (rough.current_up_a + rough.current_down_a) - \
        (ideal.current_up_a + ideal.current_down_a)
    expected = 2e-3 / (m.gear_ratio * m.efficiency * m.torque_constant_n_m_per_a)
    assert extra == pytest.approx(expected, rel=1e-6)


def test_sensor_zero_and_gain_errors_show_in_the_adc_counts():
    cfg = PlantConfig(noise_counts=0.0, wing=False, sensor_offset_up_a=0.1,
                      sensor_offset_down_a=-0.05, sensor_gain_up=1.05, sensor_gain_down=0.95)
    plant = RigPlant(config=cfg)
    out = plant.step_to(0.1, 0.0, 0.0, False)          # motors off: only the zero error
    assert out.adc_up == round(512 + 0.1 / A_PER_COUNT_ACS712_5A)
    assert out.adc_down == round(512 - 0.05 / A_PER_COUNT_ACS712_5A)
    plant, t = _steady(cfg)
    out = plant.step_to(t + 0.002, 2.0, 0.0, True, 1.0)
    i = plant.current_up_a
    assert out.adc_up == round(512 + (1.05 * i + 0.1) / A_PER_COUNT_ACS712_5A)


def test_the_sensor_filter_and_delay_lag_a_current_step():
    """A current step at t = 0 (motors armed at speed) reaches the ADC through the RC and the
    delay: nothing before the delay, then 1 - exp(-(t - delay) 2 pi f_c) of it."""
    cfg = PlantConfig(noise_counts=0.0, wing=False, sensor_filter_hz=100.0,
                      sensor_delay_s=0.004, electrical_tau_s=0.0, plant_dt_s=0.001)
    plant = RigPlant(config=cfg)
    plant.omega_rad_s = 2 * math.pi * 2.0
    reads = []
    for k in range(1, 20):
        plant.step_to(k * 0.001 + 1e-7, 2.0, 0.0, True, 1.0)   # whole steps, no rounding
        reads.append(plant.sensed_a()[0])
    i = plant.current_up_a
    kf = 1.0 - math.exp(-2 * math.pi * 100.0 * 0.001)
    # the chain's output at t_k - delay: the RC's discrete step response 1 - (1 - kf)^n
    for k, r in enumerate(reads, start=1):
        n = k - 4
        expected = 0.0 if n <= 0 else i * (1.0 - (1.0 - kf) ** n)
        assert r == pytest.approx(expected, abs=1e-9 + 1e-6 * i), k


def test_the_motor_current_lags_by_its_electrical_time_constant():
    cfg = PlantConfig(noise_counts=0.0, wing=False, electrical_tau_s=0.003,
                      plant_dt_s=0.001)
    plant = RigPlant(config=cfg)
    plant.omega_rad_s = 2 * math.pi * 2.0
    plant.step_to(0.001, 2.0, 0.0, True, 1.0)
    first = plant.current_up_a
    plant.step_to(0.05, 2.0, 0.0, True, 1.0)
    steady = plant.current_up_a
    assert first == pytest.approx(steady * (1.0 - math.exp(-1.0 / 3.0)), rel=1e-3)


def test_supply_sag_raises_the_duty_the_same_speed_needs():
    stiff, _ = _steady(PlantConfig(noise_counts=0.0), f=2.0, seconds=3.0)
    soft, _ = _steady(PlantConfig(noise_counts=0.0, supply_internal_ohm=1.0), f=2.0,
                      seconds=3.0)
    assert soft.supply_now_v < stiff.supply_now_v - 0.1
    assert soft.duty > stiff.duty
    sag = 1.0 * abs(soft.duty) * (abs(soft.current_up_a) + abs(soft.current_down_a))
    assert soft.supply_now_v == pytest.approx(6.0 - sag, abs=0.2)


def test_the_default_plant_config_is_still_the_ideal_twin_identical_plant():
    cfg = PlantConfig()
    assert (cfg.electrical_tau_s, cfg.gearbox_coulomb_n_m, cfg.sensor_filter_hz,
            cfg.sensor_delay_s, cfg.supply_internal_ohm) == (0.0,) * 5
    assert np.allclose([cfg.sensor_gain_up, cfg.sensor_gain_down], 1.0)
    assert RigPlant().motor == load_params().motor


def test_the_built_wing_preset_and_wing_keys():
    """--plant-preset built-wing: the paper's built wing (Fig. 5: humerus 37.2, radioulna
    68.1, digit III 39.9 + 29.1 + 37.9 mm), every other value plant.yaml's; wing.KEY names the
    same Table I key as KEY; an unknown preset is one line naming the known ones."""
    from batwing_rig.plant import RigPlant
    from batwing_rig.truth import load_plant, PlantSetError
    base = RigPlant(config=load_plant()).wing_params
    built = RigPlant(config=load_plant(sets=['preset=built-wing'])).wing_params
    assert (built.l_a_m, built.l_f_m) == pytest.approx((0.0372, 0.0681))
    assert built.l_h_m == pytest.approx(0.1069)
    assert (built.m_a_kg, built.c_v_n_m_s, built.k_n_per_m) == (
        base.m_a_kg, base.c_v_n_m_s, base.k_n_per_m)
    both = RigPlant(config=load_plant(sets=['wing.k_n_per_m=30.0'])).wing_params
    assert both.k_n_per_m == 30.0
    later = RigPlant(config=load_plant(sets=['preset=built-wing', 'wing.l_a_m=0.035']))
    assert later.wing_params.l_a_m == 0.035          # --plant-set after the preset wins
    with pytest.raises(PlantSetError, match='known presets: built-wing'):
        load_plant(sets=['preset=paper'])
