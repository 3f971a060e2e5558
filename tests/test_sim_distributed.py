"""Wings on dask: a LocalCluster of 2 workers and a separately started scheduler + worker over
TCP give exactly the single-process results; results stream to a file a re-run resumes."""

import json
import os
import socket
import subprocess
import sys

import pytest

from batwing_sim import distributed, efficiency
from batwing_sim.params import load_params
from batwing_testing import wait_until

pytestmark = pytest.mark.slow     # a dask cluster: CONTRIBUTING's slow marker

FREQS = (1.5, 3.0, 5.0)
VARIANTS = ('folding', 'held_extended', 'leading_edge_network')


def _compute(tmp_path, name, **kw):
    with distributed.Evaluator(str(tmp_path / f'{name}.jsonl'), batch_size=2, progress=False,
                               **kw) as ev:
        data = efficiency.compute(load_params(), FREQS, ev, steps=80, settle=4,
                                  variants=VARIANTS)
        return data, ev.tasks_run, ev.dashboard_link


@pytest.fixture(scope='module')
def single(tmp_path_factory):
    return _compute(tmp_path_factory.mktemp('single'), 'single', workers=0)[0]


def test_local_cluster_of_two_workers_equals_one_process(single, tmp_path):
    data, tasks, link = _compute(tmp_path, 'local', workers=2)
    assert tasks == 5                       # 9 wings in batches of 2
    assert link and '127.0.0.1' in link
    assert data == single                   # exactly: floats round-trip through JSON
    # a re-run with the same file runs nothing and reads the same numbers back
    again, tasks_again, _ = _compute(tmp_path, 'local', workers=0)
    assert tasks_again == 0 and again == single


def test_resume_after_an_interrupted_run(single, tmp_path):
    path = tmp_path / 'cut.jsonl'
    _compute(tmp_path, 'cut', workers=0)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text(''.join(lines[:4]) + lines[4][:20])   # killed while writing line 5
    data, tasks, _ = _compute(tmp_path, 'cut', workers=0)
    assert tasks == 3 and data == single    # 5 wings left: 3 batches
    held = distributed.read_results(str(path))
    assert len(held) == 9 and len(path.read_text().splitlines()) == 10   # + the cut line
    assert all(json.loads(line) for line in path.read_text().splitlines()[5:])


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _wait_port(port, proc, deadline_s):
    def listening() -> bool:
        if proc.poll() is not None:
            raise RuntimeError(f'dask process exited with {proc.returncode}')
        with socket.socket() as s:
            return s.connect_ex(('127.0.0.1', port)) == 0
    wait_until(listening, deadline_s, interval_s=0.1, what=f'a listener on 127.0.0.1:{port}')


def test_separate_scheduler_and_worker_over_tcp(single, tmp_path):
    dask = os.path.join(os.path.dirname(sys.executable), 'dask')
    port, dash = _free_port(), _free_port()
    addr = f'tcp://127.0.0.1:{port}'
    procs = []
    try:
        procs.append(subprocess.Popen(
            [dask, 'scheduler', '--host', '127.0.0.1', '--port', str(port),
             '--dashboard-address', f'127.0.0.1:{dash}'],
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / 'scheduler.log', 'w')))
        _wait_port(port, procs[0], 60)
        procs.append(subprocess.Popen(
            [dask, 'worker', addr, '--host', '127.0.0.1', '--nthreads', '1', '--nworkers', '1',
             '--no-dashboard', '--no-nanny'],
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / 'worker.log', 'w')))
        from distributed import Client
        with Client(addr, timeout=30) as c:
            c.wait_for_workers(1, timeout=60)
        data, tasks, link = _compute(tmp_path, 'tcp', scheduler=addr)
        assert tasks == 5 and data == single
        assert str(dash) in link
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
