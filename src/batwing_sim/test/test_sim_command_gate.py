"""CommandGate: the twin checks flap commands by the driver's rules and follows the rig's
stop latch (ROS-free; sim_node's wiring of it is tests/test_sim_stop_rules.py)."""

from __future__ import annotations

import math

from batwing_common.flap_rules import FlapLimits

from batwing_sim.command_gate import CommandGate
from batwing_common.topics import ARM, full

LIMITS = FlapLimits(max_frequency_hz=6.0, max_ramp_rate_hz_per_s=10.0)


def test_the_twin_refuses_what_the_driver_refuses():
    gate = CommandGate(LIMITS)
    for ramp in (0.0, 100.0, 5e-324):                  # each accepted by the twin before
        assert gate.decide(True, 3.5, ramp, 0.0).refused is not None, ramp
    d = gate.decide(True, 3.5, 0.5, 0.0)               # 7 Hz/s
    assert d.refused is None and (d.enable, d.frequency_hz, d.ramp_s) == (True, 3.5, 0.5)


def test_a_malformed_stop_stops_the_twin_and_says_what_it_ignored():
    gate = CommandGate(LIMITS)
    d = gate.decide(False, math.nan, math.nan, 3.5)
    assert d.refused is None and (d.enable, d.frequency_hz, d.ramp_s) == (False, 0.0, 0.0)
    assert 'ignored' in d.note and 'frequency_hz nan' in d.note and 'ramp_s nan' in d.note
    d = gate.decide(False, 0.0, 1.5, 3.5)
    assert (d.enable, d.ramp_s, d.note) == (False, 1.5, '')


def test_the_rig_latch_refuses_enabling_until_cleared_and_never_restarts():
    gate = CommandGate(LIMITS)
    assert gate.rig_latch(False, '') is None                          # nothing changed
    line = gate.rig_latch(True, 'motors stopped: link lost')
    assert line is not None and 'latched (motors stopped: link lost)' in line and gate.latched
    assert gate.rig_latch(True, 'again') is None
    d = gate.decide(True, 2.0, 0.5, 0.0)
    assert d.refused is not None and full(ARM) in d.refused and gate.refused_while_latched
    assert gate.decide(False, 0.0, 0.0, 0.0).refused is None          # stops still pass
    line = gate.rig_latch(False, '')
    assert line is not None and 'stays stopped' in line and not gate.latched
    assert gate.decide(True, 2.0, 0.5, 0.0).refused is None
