"""batwing_common.kworkers: the kernel's unbound workers (they move tty bytes) at SCHED_FIFO.

Against this machine's own kernel threads where permitted (root here: raised, then put back in
the test), against a made-up /proc for the listing, and in an unprivileged child for the
refusal.
"""

from __future__ import annotations

import ctypes
import json
import os
from pathlib import Path
import resource
import subprocess
import sys

import pytest

from batwing_common.kworkers import KworkerBoost, unbound_kworkers

pytestmark = pytest.mark.process   # a fresh process

_PR_CAPBSET_DROP, _CAP_SYS_NICE = 24, 23


def _fake_proc(root: Path, comms: dict[int, str], children: bool = True) -> str:
    for pid, comm in comms.items():
        (root / str(pid)).mkdir(parents=True)
        (root / str(pid) / 'comm').write_text(comm + '\n')
    if children:
        task = root / '2' / 'task' / '2'
        task.mkdir(parents=True)
        (task / 'children').write_text(' '.join(str(p) for p in comms if p != 2) + ' ')
    return str(root)


def test_the_listing_takes_kthreadd_children_named_kworker_u(tmp_path):
    comms = {2: 'kthreadd', 10: 'kworker/0:0H-kblockd', 11: 'kworker/u8:3-events_unbound',
             12: 'ksoftirqd/0', 13: 'kworker/u9:0'}
    proc = _fake_proc(tmp_path / 'a', comms)
    assert unbound_kworkers(proc) == [11, 13]
    # a user process named like one is not a kernel thread: not a child of kthreadd
    (tmp_path / 'a' / '99').mkdir()
    (tmp_path / 'a' / '99' / 'comm').write_text('kworker/u1:1\n')
    assert unbound_kworkers(proc) == [11, 13]
    # without /proc/2/task/2/children (no CONFIG_PROC_CHILDREN) every process is looked at
    assert unbound_kworkers(_fake_proc(tmp_path / 'b', comms, children=False)) == [11, 13]


def test_this_kernel_has_unbound_workers():
    pids = unbound_kworkers()
    assert pids, 'no kworker/u* among the children of kthreadd'
    assert all(Path(f'/proc/{p}/comm').read_text().startswith('kworker/u') for p in pids)


def test_a_priority_outside_1_99_is_refused():
    for bad in (0, -1, 100):
        with pytest.raises(ValueError, match='expected 1..99'):
            KworkerBoost(bad)


def _policy(pid: int) -> tuple[int, int]:
    return os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority


def _root() -> bool:
    try:
        pid = unbound_kworkers()[0]
        os.sched_setscheduler(pid, *((os.sched_getscheduler(pid),
                                      os.sched_param(os.sched_getparam(pid).sched_priority))))
        return True
    except (OSError, IndexError):
        return False


@pytest.mark.skipif(not _root(), reason='changing kernel threads\' scheduling not permitted')
def test_raised_then_put_back():
    before = {p: _policy(p) for p in unbound_kworkers()}
    if any(pol == os.SCHED_FIFO for pol, _ in before.values()):
        pytest.skip(f'kworkers already at SCHED_FIFO (a tuned machine, or a driver killed '
                    f'without restoring them): {before}')
    boost = KworkerBoost(7)
    try:
        report = boost.apply()
        assert not report.refused and report.raised >= 1 and report.total >= report.raised
        now = {p: _policy(p) for p in unbound_kworkers()}
        assert all(v == (os.SCHED_FIFO, 7) for v in now.values()), now
        assert report.message.startswith(f'{report.total} kernel tty workers')
        again = boost.apply()           # idempotent: nothing new to raise
        assert again.raised == 0 and again.total >= len(now) - 1
        assert boost.last is again and again.status == f'{again.total} at 7'
    finally:
        n = boost.restore()
    assert n >= report.raised - 1       # one may have retired meanwhile
    after = {p: _policy(p) for p in unbound_kworkers()}
    assert all(pol == os.SCHED_OTHER for pol, _ in after.values()), after


@pytest.mark.skipif(not _root(), reason='changing kernel threads\' scheduling not permitted')
def test_a_worker_someone_else_raised_higher_is_counted_and_left_alone():
    other = unbound_kworkers()[0]
    boost = KworkerBoost(7)
    try:
        os.sched_setscheduler(other, os.SCHED_FIFO, os.sched_param(50))   # e.g. a tuning script
        report = boost.apply()
        assert other not in boost.raised and report.total >= report.raised + 1
        boost.restore()
        assert _policy(other) == (os.SCHED_FIFO, 50)
    finally:
        boost.restore()
        os.sched_setscheduler(other, os.SCHED_OTHER, os.sched_param(0))


_CHILD = '''
import json, os
from batwing_common.kworkers import KworkerBoost, unbound_kworkers
before = {p: os.sched_getscheduler(p) for p in unbound_kworkers()}
r = KworkerBoost(9).apply()
after = {p: os.sched_getscheduler(p) for p in unbound_kworkers()}
print(json.dumps({'refused': r.refused, 'raised': r.raised, 'message': r.message,
                  'status': r.status,
                  'changed': [p for p in after if before.get(p, after[p]) != after[p]]}))
'''


def _unprivileged() -> None:
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    ctypes.CDLL(None, use_errno=True).prctl(_PR_CAPBSET_DROP, _CAP_SYS_NICE, 0, 0, 0)


def test_refused_says_so_in_one_line_and_changes_nothing():
    out = subprocess.run([sys.executable, '-c', _CHILD], capture_output=True, text=True,
                         preexec_fn=_unprivileged, timeout=60, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r['refused'] and r['raised'] == 0 and r['changed'] == [], r
    assert 'not raised to SCHED_FIFO 9' in r['message'] and 'normal priority' in r['message']
    assert r['status'].endswith('at 9 (refused)')
