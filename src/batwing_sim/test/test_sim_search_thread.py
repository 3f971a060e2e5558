"""orbit_follow.SearchThread: the orbit follower's background search thread. It runs jobs in
turn behind Futures like ThreadPoolExecutor(1), and the interpreter's exit does not wait for
the job under way (a fresh interpreter, the process marker)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time

import pytest

from batwing_sim.orbit_follow import SearchThread
from batwing_testing import wait_until

pytestmark = pytest.mark.process   # a fresh interpreter that exits with a job under way


def test_jobs_run_in_turn_and_their_results_and_errors_come_back():
    worker = SearchThread('t_search')
    order = []
    jobs = [worker.submit(lambda i=i: order.append(i) or i * i) for i in range(5)]
    assert [j.result(timeout=10) for j in jobs] == [0, 1, 4, 9, 16]
    assert order == [0, 1, 2, 3, 4]
    bad = worker.submit(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        bad.result(timeout=10)
    worker.shutdown(wait=True)
    assert not worker.thread.is_alive()
    with pytest.raises(RuntimeError, match='shut down'):
        worker.submit(lambda: None)


def test_shutdown_cancels_the_queued_jobs_and_leaves_the_running_one():
    worker = SearchThread('t_search')
    release = threading.Event()
    running = worker.submit(release.wait, 10.0)
    queued = [worker.submit(lambda: 'never') for _ in range(3)]
    wait_until(running.running, 10.0, what='the first job running')
    worker.shutdown(wait=False, cancel_futures=True)
    assert all(j.cancelled() for j in queued)
    release.set()
    assert running.result(timeout=10) is True
    worker.thread.join(10)
    assert not worker.thread.is_alive()


def test_the_interpreter_exits_while_a_search_is_under_way():
    """ThreadPoolExecutor's worker is joined at the interpreter's exit: a stopping sim_node
    waited for the rest of a search. This one is a daemon: the process ends at once."""
    child = textwrap.dedent('''
        import threading
        from batwing_sim.orbit_follow import SearchThread
        w = SearchThread('t_search')
        started = threading.Event()
        w.submit(lambda: (started.set(), threading.Event().wait(60)))
        started.wait(10)
        w.shutdown(wait=False, cancel_futures=True)
        print('exiting', flush=True)
    ''')
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, '-c', child], capture_output=True, text=True,
                         timeout=60)
    took = time.monotonic() - t0
    assert out.returncode == 0 and 'exiting' in out.stdout, out.stderr[-2000:]
    assert took < 30.0, took         # the job would hold it for 60 s
