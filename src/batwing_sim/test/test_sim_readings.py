"""The readings comparison (python -m batwing_sim.readings) and the Floquet multipliers."""

import json

import numpy as np
import pytest

from batwing_sim import integrate, readings
from batwing_sim.params import load_params


def test_floquet_multipliers_predict_perturbation_decay():
    """Independent of the Jacobian: a small perturbation of the orbit shrinks per cycle by the
    largest multiplier's modulus (for the default, an attractor)."""
    p = load_params()
    u0, ud0 = integrate.periodic_orbit(p)
    mods = np.abs(integrate.floquet_multipliers(p, u0, ud0))
    assert np.all(mods < 1.0)
    period = 2 * np.pi / p.omega_rad_s
    n = 8
    a = integrate.rk4_cosine(p, u0, ud0, n * period, period / 400, record_every=400)
    b = integrate.rk4_cosine(p, u0 + 1e-6, ud0, n * period, period / 400, record_every=400)
    dist = np.hypot(a.q[:, 1] - b.q[:, 1], a.qd[:, 1] - b.qd[:, 1])
    rate = (dist[-1] / dist[-3]) ** 0.5          # per-cycle contraction, late (dominant mode)
    assert abs(rate - mods.max()) < 0.05, (rate, mods)


def test_printed_damping_is_elliptic():
    p = load_params(overrides={'c_v_n_m_s': 0.0})
    u0, ud0 = integrate.periodic_orbit(p, 0.0595, -1.44)
    mods = np.abs(integrate.floquet_multipliers(p, u0, ud0))
    assert np.allclose(mods, 1.0, atol=1e-4)


@pytest.mark.slow
def test_readings_cli_prints_tables_and_json(capsys):
    assert readings.main(['--freqs', '2.0,2.5', '--damping', '2e-3']) == 0
    out = capsys.readouterr().out.strip().splitlines()
    res = json.loads(out[-1])
    default = res['readings']['default']
    assert default['eight'] and default['eight_hz'] == [2.5]
    assert default['from_rest']['last_cycle_change_rad'] < 1e-3
    printed = res['readings']['printed (c_v 0, no gyroscopic term)']
    assert not printed['eight'] and printed['from_rest']['last_cycle_change_rad'] > 1e-2
    assert res['damping_window']['0.002']['eight']
    assert any(line.startswith('| default |') for line in out)
