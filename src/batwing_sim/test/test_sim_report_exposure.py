"""batwing-sim-report: the mean vertical force is the time average; Fig. 8's long exposure."""

import json
import math

import numpy as np
import pytest

from batwing_sim import distributed, efficiency, report
from batwing_sim.params import load_params


def test_mean_vertical_force_is_the_time_average():
    """Against the batch kernel's independent time average (400 steps per cycle, from rest,
    settled): the report's 2.5 ms trapezoid agrees, the plain sample mean does not."""
    run = report.simulate()
    fig = run['figures']
    w = efficiency.variant_wings(load_params(), 2.5, 400, 40, ('folding',))['folding']
    ref = dict(distributed.evaluate_batch([w]))[w.key]['mean_lift_n']
    assert abs(fig['mean_vertical_aero_force_n'] - ref) < 2e-6, (fig, ref)
    assert abs(fig['mean_vertical_aero_force_sampled_n'] - ref) > 3e-5
    assert math.isclose(fig['mean_aero_force_n'][2], fig['mean_vertical_aero_force_n'])


def test_long_exposure_covers_the_exposure_and_folds_more_at_the_high_frequency(tmp_path):
    p = load_params()
    ex = report.long_exposure(p, (2.0, 5.0), exposure_s=3.0, settle_s=4.0)
    low, high = ex
    for e in ex:
        assert math.isclose(e['t'][-1] - e['t'][0], 3.0, rel_tol=1e-9)
        assert np.all(np.isfinite(e['tip']))
        # the tip stays at the hand's reach from the shoulder
        assert np.max(np.linalg.norm(e['tip'], axis=1)) < p.l_a_m + p.l_f_m + p.l_h_m
        assert (e['q1_dot'] > 0).any() and (e['q1_dot'] < 0).any()
    assert high['fold_deg'] > 2 * low['fold_deg'] > 0.0
    png = report.write_long_exposure(ex, str(tmp_path), 3.0)
    assert (tmp_path / 'long_exposure.png').stat().st_size > 5000 and png.endswith('.png')


@pytest.mark.slow
def test_report_cli_writes_the_long_exposure(tmp_path):
    assert report.main(['--out', str(tmp_path), '--exposure-freqs', '2,5',
                        '--exposure-s', '2']) == 0
    fig = json.loads((tmp_path / 'report.json').read_text())
    assert set(fig['long_exposure_fold_deg']) == {'2', '5'}
    assert (tmp_path / 'long_exposure.png').stat().st_size > 5000


def test_the_tip_is_further_out_on_the_upstroke_over_most_of_the_stroke():
    """MODEL.md's description of the 8 (upstroke = q1_dot > 0): further out on the upstroke
    (+6 mm at q1 = 0, +8 mm at 30 deg), on the downstroke only near the bottom."""
    run = report.simulate()
    one = run['t'] <= run['period'] + 1e-12
    q1 = np.degrees(run['q'][one, 0])
    up = run['qd'][one, 0] > 0
    r = 1e3 * np.hypot(run['tip'][one, 1], run['tip'][one, 2])

    def branch(mask, at):
        o = np.argsort(q1[mask])
        return np.interp(at, q1[mask][o], r[mask][o])

    at = np.array([-55.0, 0.0, 30.0])
    d = branch(up, at) - branch(~up, at)
    assert d[0] < -0.2                       # near the bottom: the downstroke is further out
    assert 5.0 < d[1] < 7.5 and 7.0 < d[2] < 9.0
