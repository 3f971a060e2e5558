"""run_node's garbage-collector switch ($BATWING_GC): parsing and refusal (its effect on a real
node run: tests/test_node_main_gc.py)."""

from __future__ import annotations

import os

import pytest

from batwing_common.node_main import EXIT_BAD_PARAMETER, GC_ENV, gc_mode, run_node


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
