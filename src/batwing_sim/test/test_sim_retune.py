"""The twin's joint damping changed while it runs: the state carries on, the physics changes."""

import numpy as np
import pytest

from batwing_sim import twin
from batwing_sim.params import ParamsError, load_params


def _run(tw: twin.Twin, times) -> np.ndarray:
    return np.array([tw.advance_to(t).q for t in times])


def test_new_damping_applies_from_the_change_on_and_the_same_one_changes_nothing():
    p = load_params()
    before, after = np.arange(1, 201) * 0.005, 1.0 + np.arange(1, 201) * 0.005
    runs = {}
    for case in ('kept', 'same', 'changed'):
        tw = twin.Twin(p)
        tw.command(True, 2.0, 0.5, 0.0)
        q0 = _run(tw, before)
        if case == 'same':
            tw.set_joint_damping(p.c_v_n_m_s)
        elif case == 'changed':
            tw.set_joint_damping(20 * p.c_v_n_m_s)
        runs[case] = (q0, _run(tw, after), tw)
    np.testing.assert_array_equal(runs['kept'][0], runs['changed'][0])
    np.testing.assert_array_equal(runs['kept'][1], runs['same'][1])
    # the passive joint q2 moves differently once damped 20x more; the driven q1 does not
    np.testing.assert_allclose(runs['kept'][1][:, 0], runs['changed'][1][:, 0], atol=1e-12)
    assert np.max(np.abs(runs['kept'][1][:, 1] - runs['changed'][1][:, 1])) > 1e-3
    assert runs['changed'][2].params.c_v_n_m_s == 20 * p.c_v_n_m_s


def test_a_refused_damping_changes_nothing():
    p = load_params()
    tw = twin.Twin(p)
    with pytest.raises(ParamsError, match='c_v_n_m_s'):
        tw.set_joint_damping(-1.0)
    assert tw.params is p
