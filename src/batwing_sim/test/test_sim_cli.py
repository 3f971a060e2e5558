"""batwing-sim-report and batwing-sim-sweep write what they promise."""

import csv
import json

import pytest

from batwing_sim import report, sweep


@pytest.mark.slow
def test_report_writes_figures_and_key_numbers(tmp_path):
    assert report.main(['--out', str(tmp_path), '--cycles', '2']) == 0
    for name in ('joints.png', 'aero_force.png', 'tip_path.png'):
        assert (tmp_path / name).stat().st_size > 5000
    fig = json.loads((tmp_path / 'report.json').read_text())
    for key in ('joint_range_deg', 'tip_path_self_intersects', 'mean_vertical_aero_force_n',
                'peak_shoulder_torque_n_m'):
        assert key in fig
    assert abs(fig['joint_range_deg'][0] - 140.0) < 1e-6   # the shoulder sweeps 2 A
    assert fig['max_constraint_residual'] < 1e-6
    assert 0.0 < fig['peak_shoulder_torque_n_m'] < 10.0


def test_report_refuses_bad_parameters(tmp_path, capsys):
    assert report.main(['--out', str(tmp_path), '--set', 'm_a_kg=-1']) == 2
    assert 'm_a_kg' in capsys.readouterr().err


@pytest.mark.slow
def test_sweep_writes_csv_and_plot_with_progress(tmp_path, capsys):
    assert sweep.main(['--out', str(tmp_path), '--fmin', '2', '--fmax', '3', '--n', '3',
                       '--cycles', '6', '--measure', '2']) == 0
    rows = list(csv.DictReader(open(tmp_path / 'sweep.csv')))
    assert [float(r['frequency_hz']) for r in rows] == [2.0, 2.5, 3.0]
    assert all(float(r['q2_range_deg']) >= 0 for r in rows)
    assert (tmp_path / 'sweep.png').stat().st_size > 5000
    assert '100.0 %' in capsys.readouterr().err
