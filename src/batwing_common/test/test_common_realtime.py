"""batwing_common.realtime: refused privileges give a report to log, never an exception."""

from __future__ import annotations

import json
import os
from pathlib import Path
import resource
import subprocess
import sys
import textwrap
import threading

import pytest

from batwing_common import realtime
from batwing_common.realtime import enter_realtime, switch_interval_s

pytestmark = pytest.mark.process   # scheduling policies of a fresh process

MODULE = Path(realtime.__file__)
FIFO = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK


@pytest.fixture(autouse=True)
def _restore_switch_interval():
    before = sys.getswitchinterval()
    yield
    sys.setswitchinterval(before)


def _refuse_fifo(pid: int, policy: int, param: os.sched_param) -> None:
    raise PermissionError(1, 'Operation not permitted')


def _refuse_lock() -> None:
    raise OSError(12, 'Cannot allocate memory')


def test_refused_privileges_give_one_warning_line_and_the_thread_runs_on():
    rep = enter_realtime(20, 'test reader thread', setscheduler=_refuse_fifo,
                         lock_memory=_refuse_lock)
    assert rep.refused and not rep.scheduled and not rep.memory_locked
    assert '\n' not in rep.message
    assert 'SCHED_FIFO 20 refused (Operation not permitted' in rep.message
    assert 'memory not locked (Cannot allocate memory' in rep.message
    assert rep.message.endswith('running on with normal scheduling')


def test_granted_privileges_set_fifo_and_the_switch_interval():
    calls = []
    rep = enter_realtime(30, 'test thread', setscheduler=lambda *a: calls.append(a),
                         lock_memory=lambda: None, switch_interval=3e-4, others='none')
    assert not rep.refused and rep.scheduled and rep.memory_locked
    assert calls == [(0, FIFO, os.sched_param(30))]
    assert sys.getswitchinterval() == pytest.approx(3e-4)
    assert rep.message == ('test thread at SCHED_FIFO priority 30, memory locked, GIL switch '
                           'interval 0.3 ms')


def test_the_other_threads_go_one_priority_below():
    # the executor holds the GIL, the DDS threads the publish locks (no priority inheritance)
    calls = []
    me = threading.get_native_id()
    threads = {me: (os.SCHED_OTHER, 0), 1001: (os.SCHED_OTHER, 0), 1002: (os.SCHED_FIFO, 50),
               1003: (os.SCHED_FIFO, 5), 1004: (os.SCHED_FIFO, 29)}   # 1003: under chrt -f 5
    rep = enter_realtime(30, 'paced thread', setscheduler=lambda *a: calls.append(a),
                         lock_memory=lambda: None, list_threads=lambda: threads, others='all')
    assert calls == [(0, FIFO, os.sched_param(30)),
                     (1001, FIFO, os.sched_param(29)),
                     (1003, FIFO, os.sched_param(29))]
    assert (rep.others, rep.others_priority) == (2, 29)
    assert '2 other threads (executor, DDS) at SCHED_FIFO 29' in rep.message
    calls.clear()   # 'main': the main thread only, never the caller itself
    rep = enter_realtime(1, 'x', setscheduler=lambda *a: calls.append(a),
                         lock_memory=lambda: None, others='main')
    assert calls == [(0, FIFO, os.sched_param(1))]   # the caller is the main thread
    assert rep.others == 0


def test_priority_zero_changes_nothing():
    before = sys.getswitchinterval()
    rep = enter_realtime(0, 'idle thread', setscheduler=_refuse_fifo, lock_memory=_refuse_lock)
    assert not rep.refused and not rep.scheduled and rep.message == ''
    assert sys.getswitchinterval() == before


def test_bad_values_are_named():
    with pytest.raises(ValueError, match='realtime priority 100'):
        enter_realtime(100, 'x')
    with pytest.raises(ValueError, match="BATWING_SWITCH_INTERVAL_S='5ms'"):
        switch_interval_s({realtime.SWITCH_INTERVAL_ENV: '5ms'})
    assert switch_interval_s({}) == realtime.SWITCH_INTERVAL_S
    assert switch_interval_s({realtime.SWITCH_INTERVAL_ENV: '0.005'}) == 0.005


def _unprivileged() -> None:   # preexec_fn: no rtprio, no memlock
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (1 << 16, 1 << 16))


def test_real_refusal_in_an_unprivileged_process():
    # The real calls (sched_setscheduler, mlockall) in a process without the privileges
    code = textwrap.dedent('''
        import json, os, threading
        from batwing_common import realtime as rt
        rt._libc()
        if os.getuid() == 0:       # root: become nobody, which drops CAP_SYS_NICE, CAP_IPC_LOCK
            os.setgid(65534)
            os.setuid(65534)
        out = {}
        def body():
            r = rt.enter_realtime(10, 'probe thread', 'bw_probe')
            out.update(refused=r.refused, scheduled=r.scheduled, locked=r.memory_locked,
                       message=r.message, policy=os.sched_getscheduler(0),
                       name=open(f'/proc/self/task/{threading.get_native_id()}/comm').read())
        t = threading.Thread(target=body)
        t.start()
        t.join()
        print(json.dumps(out))
    ''')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60, preexec_fn=_unprivileged, cwd='/',
                          env=dict(os.environ, PYTHONPATH=str(MODULE.parents[1])))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out['refused'] and not out['scheduled'] and not out['locked']
    assert out['policy'] == os.SCHED_OTHER
    assert out['name'].strip() == 'bw_probe'
    assert 'SCHED_FIFO 10 refused' in out['message'] and 'memory not locked' in out['message']


def _fifo_permitted() -> bool:
    code = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', code], capture_output=True).returncode == 0


@pytest.mark.skipif(not _fifo_permitted(), reason='SCHED_FIFO not permitted here')
def test_a_process_started_by_real_time_threads_runs_at_normal_priority():
    # the main thread too is real-time then (one below); a child it starts is not
    code = textwrap.dedent('''
        import os, subprocess, sys, threading
        from batwing_common import realtime as rt
        t = threading.Thread(target=lambda: rt.enter_realtime(10, 'paced', others='all'))
        t.start()
        t.join()
        child = subprocess.run([sys.executable, '-c',
                                'import os; print(os.sched_getscheduler(0))'],
                               capture_output=True, text=True).stdout.strip()
        print(os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK, child)
    ''')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, PYTHONPATH=str(MODULE.parents[1])))
    assert proc.returncode == 0, proc.stderr
    main, child = proc.stdout.split()
    assert int(main) == os.SCHED_FIFO and int(child) == os.SCHED_OTHER
