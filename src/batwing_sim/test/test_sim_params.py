"""Table I loading, overrides and validation."""

import math

import pytest

from batwing_sim.params import ParamsError, load_params


def test_table1_defaults_in_si():
    p = load_params()
    assert p.m_a_kg == pytest.approx(11e-3)
    assert p.l_h_m == pytest.approx(94e-3)
    assert p.I_f_kg_m2 == pytest.approx((6.2e-5, 0.076e-5, 6.3e-5))
    assert p.alpha_a_rad == pytest.approx(math.radians(3.0))
    assert p.amplitude_rad == pytest.approx(math.radians(70.0))
    assert p.omega_rad_s == pytest.approx(5 * math.pi)
    assert p.frequency_hz == pytest.approx(2.5)
    assert p.x_lr_m == pytest.approx(0.2 * p.c_r_m)
    assert p.x_lt_m == pytest.approx(0.5 * p.c_t_m)
    assert p.q1_mean_rad == pytest.approx(math.radians(10.0))   # eq. 1 as printed
    assert p.motor.gear_ratio == 58.0


def test_overrides_apply_and_convert():
    p = load_params(overrides={'amplitude_deg': 0.0, 'chord_scale': 10.0,
                               'q10_reading': 'additive', 'motor.efficiency': 0.5})
    assert p.amplitude_rad == 0.0
    assert p.c_r_m == pytest.approx(63e-3)
    assert p.q1_mean_rad == pytest.approx(math.radians(-10.0))
    assert p.motor.efficiency == 0.5


@pytest.mark.parametrize('key,value,field', [
    ('m_a_kg', -1e-3, 'm_a_kg'), ('c_r_m', 0.0, 'c_r_m'), ('c_t_m', 0.0, 'c_t_m'),
    ('l_f_m', float('nan'), 'l_f_m'), ('k_n_per_m', -1.0, 'k_n_per_m'),
    ('I_h_kg_m2', [1e-5, -1e-6, 1e-5], 'I_h_kg_m2'), ('membrane_stiffness', 'soft',
                                                      'membrane_stiffness'),
    ('motor.efficiency', 1.5, 'motor.efficiency'), ('aero', 'yes', 'aero'),
    ('m_h_kg', 'heavy', 'm_h_kg'),
])
def test_bad_values_refused_with_their_name(key, value, field):
    with pytest.raises(ParamsError, match=field) as err:
        load_params(overrides={key: value})
    assert err.value.name == field


def test_unknown_key_and_bad_file(tmp_path):
    with pytest.raises(ParamsError, match='wingspan'):
        load_params(overrides={'wingspan': 1.0})
    with pytest.raises(ParamsError, match='cannot be read'):
        load_params(str(tmp_path / 'missing.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('- just\n- a list\n')
    with pytest.raises(ParamsError, match='mapping'):
        load_params(str(bad))


def test_every_yaml_entry_is_commented():
    from batwing_sim.params import DEFAULT_PATH
    for line in open(DEFAULT_PATH, encoding='utf-8'):
        s = line.strip()
        if s and not s.startswith('#') and not s.endswith(':'):
            assert '#' in s, f'uncommented entry: {s}'
