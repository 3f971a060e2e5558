"""run_node's garbage-collector switch ($BATWING_GC): parsing, effect, and a real node run."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from batwing_common.node_main import EXIT_BAD_PARAMETER, GC_ENV, gc_mode, run_node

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


@pytest.mark.parametrize('value, mode', [(None, 'freeze'), ('', 'freeze'), ('freeze', 'freeze'),
                                         (' Default ', 'default')])
def test_gc_mode_values(value, mode):
    env = {} if value is None else {GC_ENV: value}
    assert gc_mode(env) == mode


def test_gc_mode_refuses_unknown_value():
    with pytest.raises(ValueError, match=r"BATWING_GC='disable'.*freeze, default"):
        gc_mode({GC_ENV: 'disable'})


def test_bad_gc_mode_exits_2_before_building_the_node(monkeypatch, capsys):
    monkeypatch.setitem(os.environ, GC_ENV, 'sometimes')
    built = []
    assert run_node(lambda: built.append(1)) == EXIT_BAD_PARAMETER
    assert built == []
    assert "BATWING_GC='sometimes'" in capsys.readouterr().err


@pytest.mark.ros
def test_node_runs_with_its_construction_frozen(node_env):
    res = _run_child(node_env, None)
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith('frozen='))
    frozen = int(line.split()[0].split('=')[1])
    assert frozen > 1000, line      # rclpy alone is thousands of objects
    assert 'enabled=True' in line   # young collections still run
    assert 'closed' in res.stdout


@pytest.mark.ros
def test_default_mode_leaves_the_collector_alone(node_env):
    res = _run_child(node_env, 'default')
    assert res.returncode == 0, res.stderr
    assert 'frozen=0 enabled=True' in res.stdout
    assert 'closed' in res.stdout
