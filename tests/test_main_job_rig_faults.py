"""batwing-run when the rig itself fails, as real processes (issue #24 §3: a run that says what
happened). The twin and the live analysis are skipped; the rig, the driver, the recorder and
the profile run.

- the hardware-free rig killed (SIGKILL) under driver_node: the driver does not restart it
  (DRIVER.md), it fails (ERROR on /diagnostics naming the rig's exit, status 3), the job stops
  at once with PROBLEM lines naming it and the stretch without rig data; it used to log
  "hardware-free rig exited with -9" every 11 s, stay DOWN, and end "batwing-run complete";
- the rig frozen (SIGSTOP) 2 s while flapping, then a board reset: the job runs to its end and
  reports the latch, the link loss, the stretch without rig data (with its length) and the rig
  restart in the progress line, the summary and summary.json; it used to end "complete".
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import signal
import time

import pytest

from batwing_testing import hold, wait_until
import test_main_job_faults as faults

LIGHT, _descendants, _motors_on, _start = (faults.LIGHT, faults._descendants,
                                           faults._motors_on, faults._start)
jobs, rig = faults.jobs, faults.rig       # the fixtures

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _summary(run_root: Path) -> dict:
    (run,) = list(run_root.iterdir())
    return json.loads((run / 'report' / 'summary.json').read_text())


def _bag_diagnostics(bag: Path) -> list:
    from batwing_analysis.bagio import deserialize, open_reader, typestore
    reader = open_reader(bag)
    try:
        store = typestore(reader.connections)
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        return [deserialize(store, raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    finally:
        reader.close()


def test_a_killed_hardware_free_rig_fails_the_driver_and_the_run_says_so(jobs, node_env,
                                                                         tmp_path):
    runs = tmp_path / 'runs'
    job = _start(jobs, ['--duration', '60', '--out', str(runs), *LIGHT], node_env, tmp_path)
    job.wait_for(r'graph ready after', 120.0)
    driver = job.child_pids()['driver_node']
    (rig_pid,) = _descendants(driver)
    job.wait_for(r't +3\.\d/60 s', 30.0)          # flapping a few seconds
    os.kill(rig_pid, signal.SIGKILL)
    t_kill = time.monotonic()
    rc = job.wait(60.0)
    out = job.stdout()
    assert rc == 1, out[-3000:]
    assert time.monotonic() - t_kill < 30.0, 'the job ran on without its rig'
    assert 'batwing-run with problems' in out and 'batwing-run complete' not in out
    assert re.search(r'PROBLEM: driver_node exited early with 3', out), out[-3000:]
    assert 'the hardware-free rig exited with -9 (killed by SIGKILL)' in out, out[-3000:]
    # the rig's data stop to the end of the run: "rig link lost" when the driver's status said
    # the link was down before it exited, "no rig data" once no data came for long enough;
    # usually both, in one parallel CI run the driver exited 0.5 s after its status: only the
    # first
    assert re.search(r'PROBLEM: (?:no rig data|rig link lost) for \d+\.\d s from '
                     r't = \d+\.\d s to the end', out), out[-3000:]
    doc = _summary(runs)
    nodes = {n['name']: n['returncode'] for n in doc['nodes']}
    assert nodes['driver_node'] == 3
    assert doc['status'] == 'with problems'
    ends = {e['kind'] for e in doc['rig_events']['events'] if e.get('until_end')}
    assert ends and ends <= {'no_rig_data', 'link_lost'}, doc['rig_events']
    # the driver's /diagnostics: ERROR naming the rig's exit; the rig's wing events on it
    diags = [st for arr in _bag_diagnostics(Path(doc['run_dir']) / 'bag') for st in arr.status
             if st.name == 'batwing_driver: rig link']
    assert diags and all({'wing_resets', 'wing_domain_exits'} <= {kv.key for kv in st.values}
                         for st in diags)
    assert {kv.value for st in diags for kv in st.values if kv.key == 'wing_resets'} == {'0'}
    errors = [st.message for st in diags if st.level == 2]      # ERROR
    assert any('hardware-free rig exited with -9' in m for m in errors), errors


def test_a_frozen_rig_and_a_board_reset_are_each_reported(jobs, rig, node_env, tmp_path):
    runs = tmp_path / 'runs'
    job = _start(jobs, ['--port', rig.port, '--duration', '14', '--out', str(runs), *LIGHT],
                 node_env, tmp_path)
    job.wait_for(r'graph ready after', 90.0)
    wait_until(lambda: _motors_on(rig), 15.0, what='the rig flapping (motors on)')
    hold(1.0, 'a second of flapping before the fault')
    os.kill(rig.pid, signal.SIGSTOP)
    hold(2.0, 'the rig frozen: longer than the watchdog and the link timeout')
    os.kill(rig.pid, signal.SIGCONT)
    job.wait_for(r'STOP LATCHED', 15.0)            # the progress line says it
    hold(1.0, 'a second latched before the board reset')
    rig.command('reset')
    rc = job.wait(60.0)
    out = job.stdout()
    assert rc == 1, out[-3000:]
    assert 'batwing-run with problems' in out, out[-3000:]
    m = re.search(r'PROBLEM: no rig data for (\d+\.\d) s from t = \d+\.\d s \(', out)
    assert m and 1.7 <= float(m.group(1)) <= 4.0, out[-3000:]
    m = re.search(r'PROBLEM: rig link lost for (\d+\.\d) s from', out)
    assert m and 0.3 < float(m.group(1)) <= 4.0, out[-3000:]
    assert re.search(r'PROBLEM: motor stop latched at t = \d+\.\d s: motors stopped', out)
    assert re.search(r'PROBLEM: rig restarted \(board reset\) at t = \d+\.\d s', out)
    ev = _summary(runs)['rig_events']
    assert ev['counts']['latch'] >= 1 and ev['counts']['link_lost'] == 1
    assert ev['counts']['no_rig_data'] >= 1 and ev['counts']['rig_restart'] == 1
    assert 1.7 <= ev['no_rig_data_s'] <= 6.0
    assert all(e['line'] in out for e in ev['events'])
