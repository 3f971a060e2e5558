"""batwing_common.lifeline: a child ends with its parent, the start-up race included."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest

from batwing_testing import wait_until

pytestmark = [pytest.mark.process,  # a child that dies with its parent
              pytest.mark.skipif(not sys.platform.startswith('linux'),
                                reason='PR_SET_PDEATHSIG is Linux only')]

# A parent that starts a sleeping child (tied to it with preexec_fn, or not), prints the
# child's pid and then waits to be killed.
PARENT = '''
import subprocess, sys, time
from batwing_common import lifeline
tie = sys.argv[1] == 'tie'
child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],
                         preexec_fn=lifeline.preexec() if tie else None)
print(child.pid, flush=True)
time.sleep(60)
'''


def _alive(pid: int) -> bool:
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def _gone_within(pid: int, timeout_s: float) -> bool:
    try:
        wait_until(lambda: not _alive(pid), timeout_s, what=f'pid {pid} gone')
    except TimeoutError:
        return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize('tie', [True, False])
def test_a_child_started_with_preexec_dies_with_its_sigkilled_parent(tie: bool) -> None:
    parent = subprocess.Popen([sys.executable, '-c', PARENT, 'tie' if tie else 'free'],
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        assert _alive(child)
        parent.kill()
        parent.wait(5)
        # tied: the kernel sends SIGTERM at once; free: the child sleeps on (the old defect)
        assert _gone_within(child, 2.0) is tie
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
        parent.stdout.close()


def test_tie_to_parent_in_process_arms_the_signal() -> None:
    code = ('import signal; from batwing_common import lifeline\n'
            'assert lifeline.death_signal() == 0\n'
            'assert lifeline.tie_to_parent(signal.SIGUSR1)\n'
            'print(lifeline.death_signal())\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) == signal.SIGUSR1


def test_a_parent_gone_before_arming_sends_the_signal_at_once() -> None:
    """The race: the expected parent is not the current one (it died and the child was
    re-parented before prctl), so the kernel would never signal: the child signals itself."""
    code = ('import os, signal, time; from batwing_common import lifeline\n'
            'lifeline.tie_to_parent(signal.SIGTERM, parent_pid=os.getppid() + 10**6)\n'
            'time.sleep(10)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == -signal.SIGTERM, out


def test_preexec_takes_the_parent_pid_before_the_fork() -> None:
    from batwing_common import lifeline
    arm = lifeline.preexec()
    assert arm.__closure__ is not None
    assert os.getpid() in [c.cell_contents for c in arm.__closure__]
