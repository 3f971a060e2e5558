"""The measured twin is the same whatever the load: ``batwing-run`` recorded beside two busy
processes, then ``batwing-twin-replay`` on its bag (issue #21 section 3).

Two ``while True: pass`` hogs (one per core of the 2-core CI machine, normal priority, as
bench/graph_timing.py's ``--hogs 2``) run for the whole main job. The replay of the bag's rig
samples, offline, must equal the recorded /batwing/sim/* to 1e-9 in every field of every paired
sample, every recorded measured twin sample must have its replayed one, and every rig sample
from the twin's first on must have its recorded twin sample (the last ones included) or be
one that sim_node itself counted as dropped.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from batwing_testing import executable, new_domain_id, ros_env
from batwing_common.topics import SIM_AERO_WRENCH, SIM_JOINT_STATES, SIM_MOTOR_CURRENTS, SIM_TIP, \
    SIM_WING_STATE, full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DOMAIN_ID = new_domain_id()
DURATION_S = 15.0
HOGS = 2


@pytest.fixture(scope='module')
def loaded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('replay-load')
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(HOGS)]
    try:
        load_before = os.getloadavg()[0]
        proc = subprocess.run(
            [str(executable('batwing_bringup', 'batwing-run')), '--duration', str(DURATION_S),
             '--out', str(out)], env=ros_env(DOMAIN_ID), capture_output=True, text=True,
            timeout=DURATION_S + 240, cwd=out)
        alive = [h.poll() is None for h in hogs]
        load_after = os.getloadavg()[0]
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(timeout=10)
    run_dirs = sorted(p for p in out.iterdir() if p.is_dir())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert all(alive), 'a hog died during the run'
    print(f'load average {load_before:.2f} before, {load_after:.2f} at the end of the run')
    return run_dirs[-1]


@pytest.fixture(scope='module')
def replay(loaded_run, tmp_path_factory):
    out = tmp_path_factory.mktemp('replayed') / 'r'
    proc = subprocess.run([str(executable('batwing_bringup', 'batwing-twin-replay')),
                           str(loaded_run / 'bag'), '--out', str(out)],
                          env=ros_env(DOMAIN_ID), capture_output=True, text=True, timeout=300)
    return proc, out


def test_replay_of_a_loaded_run_equals_the_recorded_twin(replay):
    proc, out = replay
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'sim_node parameters: recorded in the bag' in proc.stdout
    doc = json.loads((out / 'replay.json').read_text())
    c = doc['comparison']
    assert doc['equal'] and doc['tolerance'] == 1e-9
    assert c['recorded_without_replayed'] == 0
    assert c['paired'] > DURATION_S * 500 * 0.5
    topics = c['topics']
    assert sorted(topics) == [full(SIM_AERO_WRENCH), full(SIM_JOINT_STATES),
                              full(SIM_MOTOR_CURRENTS), full(SIM_TIP),
                              full(SIM_WING_STATE)]
    for topic, d in topics.items():
        assert d['paired'] == c['paired'], topic
        assert d['max_abs_difference'], topic
        worst = {f: v for f, v in d['max_abs_difference'].items() if not v <= 1e-9}
        assert not worst, f'{topic}: {worst}'
        assert not d['mismatched_fields'], topic


def test_every_rig_sample_has_its_twin_sample_or_the_live_twin_says_why(loaded_run, replay):
    """From the rig sample the twin started on, every rig sample with a crank angle has its
    recorded twin sample, the last ones included (batwing-run stops the driver before sim_node,
    which takes what is queued for it before it exits), except the ones sim_node dropped and
    counted itself (``measured_dropped_overlap`` in its final /diagnostics): those it took
    while its command schedule had published a later stamp, at its start or on the return
    from a fallback. Without a fallback they are one run at the start."""
    from batwing_analysis.replay import read_drive
    proc, out = replay
    doc = json.loads((out / 'replay.json').read_text())
    drive = read_drive(loaded_run / 'bag')
    rig = [r for r in drive.rig[doc['start_index']:] if math.isfinite(r.phase_rad)]
    c, live = doc['comparison'], doc['live_counters']
    runs = c['replayed_without_recorded_runs']
    said = (f"{c['paired']} of {len(rig)} rig samples have a twin sample; replayed without a "
            f"recorded one (first seq, last, n): {runs}; {doc['live_record']}; the live "
            f"twin's counters: {live}\n{proc.stdout}")
    assert c['paired'] + doc['skipped_rig_samples'] + c['replayed_without_recorded'] == \
        len(rig), said
    assert c['replayed_without_recorded'] == int(live['measured_dropped_overlap']), said
    if live['command_fallbacks'] == '0':
        assert all(r[0] == rig[0].seq for r in runs), said


def test_the_replayed_bag_reads_with_our_reader(replay):
    from batwing_analysis.bagio import read_bag
    _, out = replay
    data = read_bag(out / 'bag')
    doc = json.loads((out / 'replay.json').read_text())
    assert len(data.currents['twin']) == doc['counters']['samples_out']
