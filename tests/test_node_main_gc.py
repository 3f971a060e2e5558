"""run_node's garbage-collector switch ($BATWING_GC) in a real node run: a child interpreter
runs a probe node through run_node (the switch's parsing:
src/batwing_common/test/test_common_node_main.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from batwing_common.node_main import GC_ENV

pytestmark = pytest.mark.ros

# A node that reports the collector's state once it spins, then stops itself with SIGINT.
_CHILD = textwrap.dedent('''
    import gc, os, signal
    from rclpy.node import Node
    from batwing_common.node_main import run_node

    class Probe(Node):
        def __init__(self):
            super().__init__('gc_probe')
            self.create_timer(0.01, self.tick)
            self.done = False

        def tick(self):
            if not self.done:
                self.done = True
                print(f'frozen={gc.get_freeze_count()} enabled={gc.isenabled()}', flush=True)
                os.kill(os.getpid(), signal.SIGINT)

        def close(self):
            print('closed', flush=True)

    raise SystemExit(run_node(Probe))
''')


def _run_child(node_env: dict[str, str], value: str | None) -> subprocess.CompletedProcess:
    env = dict(node_env)
    env.pop(GC_ENV, None)
    if value is not None:
        env[GC_ENV] = value
    return subprocess.run([sys.executable, '-c', _CHILD], env=env, capture_output=True,
                          text=True, timeout=60)


@pytest.mark.ros
def test_node_runs_with_its_construction_frozen(node_env):
    res = _run_child(node_env, None)
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith('frozen='))
    frozen = int(line.split()[0].split('=')[1])
    assert frozen > 1000, line      # rclpy alone is thousands of objects
    assert 'enabled=True' in line   # young collections still run
    assert 'closed' in res.stdout


@pytest.mark.slow
@pytest.mark.ros
def test_default_mode_leaves_the_collector_alone(node_env):
    res = _run_child(node_env, 'default')
    assert res.returncode == 0, res.stderr
    assert 'frozen=0 enabled=True' in res.stdout
    assert 'closed' in res.stdout
