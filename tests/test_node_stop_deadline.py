"""run_node bounds a node's stop: STOP_DEADLINE_S after the first SIGTERM a process whose stop
is stuck writes every thread's stack to its stderr and exits with status 1; once run_node has
returned, the interpreter's exit has EXIT_DEADLINE_S more.

Why it matters: batwing-run killed by SIGKILL sends each node SIGTERM through the lifeline and
nobody escalates after that. A driver stuck in its stop would keep its port and send heartbeats,
so the firmware's watchdog would never stop the motors (test_main_job_faults once found a
process of a killed job still alive after 10 s). A child interpreter runs a node through
run_node; the test sends SIGTERM once the node spins (or while it is being built).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import pytest

from batwing_testing import wait_until
from batwing_common.node_main import EXIT_DEADLINE_S, STOP_DEADLINE_S

pytestmark = [pytest.mark.ros, pytest.mark.slow]

_CHILD = textwrap.dedent('''
    import sys, threading
    from rclpy.node import Node
    from batwing_common.node_main import run_node

    WHERE = sys.argv[1]

    def stuck_at_exit():
        threading.Event().wait()

    class Stuck(Node):
        def __init__(self):
            super().__init__('stuck_probe')
            print('built', flush=True)
            if WHERE == 'construction':
                self.stuck_in_construction()
            if WHERE == 'exit':      # not a daemon: the interpreter's exit waits for it
                threading.Thread(target=stuck_at_exit, name='stuck_at_exit').start()
            self.create_timer(0.01, self.tick)
            self.said = False

        def stuck_in_construction(self):
            threading.Event().wait()

        def tick(self):
            if not self.said:
                self.said = True
                print('spinning', flush=True)

        def close(self):
            print('closing', flush=True)
            if WHERE == 'close':
                self.stuck_in_close()

        def stuck_in_close(self):
            threading.Event().wait()

    raise SystemExit(run_node(Stuck))
''')


@pytest.mark.parametrize('where, ready, frame, deadline_s', [
    ('close', 'spinning', 'stuck_in_close', STOP_DEADLINE_S),
    ('construction', 'built', 'stuck_in_construction', STOP_DEADLINE_S),
    # run_node returned (the node closed at once), the interpreter's exit waits on a thread
    ('exit', 'spinning', 'stuck_at_exit', EXIT_DEADLINE_S),
])
def test_a_stop_stuck_ends_the_process_with_its_stacks_after_the_deadline(node_env, where,
                                                                           ready, frame,
                                                                           deadline_s):
    proc = subprocess.Popen([sys.executable, '-c', _CHILD, where], env=node_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines: list[str] = []
        wait_until(lambda: lines.append(proc.stdout.readline()) or ready in lines[-1]
                   or proc.poll() is not None, 60.0, what=f'the child to print {ready!r}')
        assert proc.poll() is None, f'the child ended before the signal: {lines}'
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=STOP_DEADLINE_S + 30.0)
        took = time.monotonic() - t0
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(f'\nstuck in {where}: exit {rc} {took:.2f} s after SIGTERM')
    assert rc == 1, (rc, err[-2000:])
    # not before the deadline (a stop that takes 1-4 s is a stop, not a hang) ...
    assert took >= deadline_s - 0.05, took
    # ... and the log says where it was stuck
    assert f'Timeout (0:00:0{int(deadline_s)})!' in err, err[-2000:]
    assert f'in {frame}' in err, err[-2000:]
