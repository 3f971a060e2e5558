"""batwing-run's --profile, --plant-set and --twin-params (job_options, build_children)."""

from __future__ import annotations

from pathlib import Path

import pytest

from batwing_bringup import main_job
from batwing_bringup.profile import FlapProfile, profile_file_length_s


def _args(*argv: str):
    return main_job.parse_args(list(argv))


def test_the_identification_profile_is_installed_and_a_staircase_in_the_twins_band():
    path, env = main_job.job_options(_args('--profile', 'identification'))
    assert path is not None and path.name == 'identification.yaml' and env == ''
    import yaml
    from batwing_common.params_file import node_parameters
    p = node_parameters(yaml.safe_load(path.read_text()), 'flap_profile')
    prof = FlapProfile.from_lists(p['t_s'], p['frequency_hz'], p['ramp_s'],
                                  p['stop_after_s'], p['stop_ramp_s'])
    f = [s.frequency_hz for s in prof.steps]
    assert f == sorted(f) and len(f) >= 4 and 1.75 <= f[0] and f[-1] <= 2.75
    dwell = [b.t_s - a.t_s for a, b in zip(prof.steps, prof.all_steps()[1:])]
    for step, d in zip(prof.steps, dwell):       # ramp + batwing-fit's settling + 4 cycles
        settle = max(1.5, 10.0 / step.frequency_hz) * (2 if step is prof.steps[0] else 1)
        assert d >= step.ramp_s + settle + 4.0 / step.frequency_hz, step
    assert prof.steps[0].t_s >= 2.0                    # motors-off samples first
    assert 50.0 <= profile_file_length_s(path) <= 60.0
    assert main_job.job_options(_args())[0] is None   # --profile default: main_job.yaml's


def test_an_unknown_profile_or_plant_key_is_a_usage_error_in_one_line(capsys):
    with pytest.raises(main_job.JobError, match="'nope' unknown; known: .*identification"):
        main_job.job_options(_args('--profile', 'nope'))
    with pytest.raises(main_job.JobError, match='motor.nope: unknown key; known keys: .*'
                       'motor.efficiency'):
        main_job.job_options(_args('--plant-set', 'motor.nope=1'))
    assert main_job.main(['--plant-set', 'motor.efficiency=2', '--out', '/nonexistent']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'motor.efficiency' in err[0]


def test_plant_sets_go_to_the_environment_and_files_to_the_nodes(tmp_path):
    args = _args('--plant-set', 'c_v_n_m_s=3e-3', '--plant-set', 'motor.efficiency=0.5',
                 '--profile', 'identification', '--twin-params', __file__)
    path, env = main_job.job_options(args)
    assert env == 'c_v_n_m_s=3e-3;motor.efficiency=0.5'
    cfg = main_job.JobConfig.load(None)
    children = {c.spec.name: c.cmd for c in main_job.build_children(
        cfg, tmp_path, None, profile_file=path, twin_params=Path(__file__))}
    prof = children['flap_profile']
    assert prof[prof.index('--params-file', prof.index('--params-file') + 1) + 1] == str(path)
    sim = children['sim_node']
    assert f'params_file:={__file__}' in sim and 'joint_damping_n_m_s:=-1.0' in sim
    assert not any('plant' in a for a in children['driver_node'])   # never a node parameter
