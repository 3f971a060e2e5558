"""Aero and membrane off, q1 held (A = 0), no damping: total mechanical energy is conserved."""

import numpy as np
import pytest

from batwing_sim import _generated as gen
from batwing_sim import outputs as ov
from batwing_sim import integrate, model
from batwing_sim.params import load_params


def _energy(p, tr):
    pv = p.vector()
    e = []
    for qq, qdq in zip(tr.q, tr.qd):
        o = gen.outputs(*qq, *qdq, 0.0, pv)
        e.append(o[ov.KINETIC_ENERGY] + o[ov.POTENTIAL_ENERGY])
    return np.array(e)


def _params():
    return load_params(overrides={'aero': False, 'membrane': False, 'amplitude_deg': 0.0,
                                  'gyroscopic': True,
                                  'c_v_n_m_s': 0.0})


@pytest.mark.slow
def test_energy_conserved_full_state_rk4():
    p = _params()
    path = integrate.cosine_path_fn(p)
    q0, qd0 = model.on_manifold(p, 0.4, 0.0, path(0.0))
    tr = integrate.rk4_full(p, q0, qd0, 0.0, 2.0, 1e-3, path, integrate.cosine_breaks(p),
                            record_every=10)
    e = _energy(p, tr)
    assert np.ptp(tr.q[:, 1]) > 0.3          # the wing really swings
    drift = np.max(np.abs(e - e[0])) / abs(e[0])
    assert drift < 1e-6, drift


def test_energy_conserved_reduced_rk4():
    p = _params()
    tr = integrate.rk4_cosine(p, 0.4, 0.0, 2.0, 1e-3, record_every=10)
    e = _energy(p, tr)
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-6


def test_damping_dissipates():
    p = _params().with_(c_v_n_m_s=1e-3)
    tr = integrate.rk4_cosine(p, 0.4, 0.0, 2.0, 1e-3, record_every=10)
    e = _energy(p, tr)
    assert np.all(np.diff(e) <= 1e-12) and e[-1] < e[0] - 1e-4

