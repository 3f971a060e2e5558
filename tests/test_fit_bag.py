"""batwing-fit on a real bag: batwing-run (rig + driver + recorder + profile as processes) on
the virtual rig with its truth moved by --plant-set, then batwing-fit as a process.

Checks what only the real path shows: the truth reaches the rig through batwing-run's
environment and is nowhere in the bag (topics, metadata, custom_data); the bag holds what a
real rig's would; batwing-fit reads it, writes fit.json / params.yaml / figures, and moves c_v
toward the truth. The precise recovery tolerances are checked on library-made records
(src/batwing_fit/test/test_fit.py): on this shared 2-core machine the processes stall now and
then (watchdog stops, gaps), which the fit drops, so the tolerances here are loose. ~80 s.
"""

from __future__ import annotations

import json
import subprocess

import pytest
import yaml

from batwing_testing import executable, new_domain_id, ros_env
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, RIG_STATUS, full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# distinctive truth values: searched for in the bag afterwards
PLANT_SET = ['c_v_n_m_s=0.0031137', 'motor.efficiency=0.51731']
# what a real rig's recording holds: the driver's topics, the commands, /diagnostics, and the
# managed driver's lifecycle transitions (lifecycle_msgs/TransitionEvent: when it was
# configured and activated), none of which carries the virtual rig's truth
REAL_RIG_TOPICS = {full(MOTOR_CURRENTS), full(RIG_STATUS), full(FLAP_COMMAND),
                   '/diagnostics', full('driver_node/transition_event')}


DOMAIN_ID = new_domain_id()     # the module's graph


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    from batwing_bringup.main_job import find_share
    out = tmp_path_factory.mktemp('fitbag')
    doc = yaml.safe_load((find_share('batwing_bringup') / 'config' / 'main_job.yaml')
                         .read_text())
    from batwing_common.params_file import node_parameters
    prof = node_parameters(doc, 'flap_profile')
    # a long first dwell: on a loaded host the recorder has been seen to catch the currents
    # only ~12 s after the first command
    prof.update(t_s=[2.0, 22.0], frequency_hz=[2.0, 2.5], ramp_s=[1.0, 0.5],
                stop_after_s=32.0, stop_ramp_s=1.0)
    doc['batwing_run']['ros__parameters']['duration_s'] = 35.0
    cfg = out / 'main_job.yaml'
    cfg.write_text(yaml.safe_dump(doc))
    cmd = [str(executable('batwing_bringup', 'batwing-run')), '--config', str(cfg),
           '--out', str(out), '--skip', 'sim_node', 'analysis_node', '--no-report', '--quiet']
    for s in PLANT_SET:
        cmd += ['--plant-set', s]
    proc = subprocess.run(cmd, env=ros_env(DOMAIN_ID), capture_output=True, text=True,
                          timeout=200, cwd=out)
    run_dirs = sorted(p for p in out.iterdir() if p.is_dir() and (p / 'bag').is_dir())
    assert run_dirs, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc, run_dirs[-1]


def test_the_bag_holds_no_plant_truth(run):
    proc, run_dir = run
    bag = run_dir / 'bag'
    meta = (bag / 'metadata.yaml').read_text()
    info = yaml.safe_load(meta)['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name'] for t in info['topics_with_message_count']}
    assert topics <= REAL_RIG_TOPICS, topics
    assert {full(MOTOR_CURRENTS), full(FLAP_COMMAND)} <= topics
    text = meta + ''.join(str(v) for v in (info.get('custom_data') or {}).values())
    for s in PLANT_SET:
        value = s.split('=')[1]
        assert value not in text
    # driver_node's plant_set parameter is recorded (node parameters are), and it is empty:
    # batwing-run hands the truth over in the environment
    for line in text.split('plant_set')[1:]:
        assert line.lstrip('": \n').startswith('[""]'), line[:80]   # (YAML may wrap there)
    for f in bag.glob('*.mcap'):           # nor in the (uncompressed) metadata records
        raw = f.read_bytes()
        for s in PLANT_SET:
            assert s.split('=')[1].encode() not in raw


def test_batwing_fit_identifies_the_bag(run, tmp_path):
    _, run_dir = run
    out = tmp_path / 'fit'
    r = subprocess.run([str(executable('batwing_fit', 'batwing-fit')), str(run_dir / 'bag'),
                        '--out', str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert 'batwing-fit:' in r.stderr                 # progress on stderr
    doc = json.loads((out / 'fit.json').read_text())
    assert set(doc) >= {'parameters', 'residual_rms_a', 'frequencies_hz', 'correlations'}
    assert doc['residual_rms_a']['fitted'] < doc['residual_rms_a']['nominal']
    cv = doc['parameters']['c_v_n_m_s']
    assert cv['nominal'] == pytest.approx(2e-3)
    assert cv['value'] == pytest.approx(0.0031137, rel=0.2)    # nominal 0.002: 36 % off
    from batwing_sim.params import load_params
    p = load_params(str(out / 'params.yaml'))
    assert p.c_v_n_m_s == pytest.approx(cv['value'])
    for name in ('waveforms.png', 'residual.png', 'parameters.png'):
        assert (out / name).stat().st_size > 1000
