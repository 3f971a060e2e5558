"""batwing-analyze on a rig-only bag: the twin replayed from the rig's crank (batwing_analysis.
replay), said in the output and in analysis.json's ``twin_source``."""

from __future__ import annotations

import json
import math

import pytest

from batwing_analysis.offline import main
from batwing_analysis.synthetic import settling_currents, write_currents_bag


def _rig(duration_s: float = 6.0, flap_hz: float = 2.0, phase: bool = True) -> dict:
    s = settling_currents(duration_s, flap_hz=flap_hz)
    if phase:
        s['phase'] = (2 * math.pi * flap_hz * (s['t'] - s['t'][0])) % (2 * math.pi)
    return s


@pytest.mark.slow
def test_rig_only_bag_gets_a_replayed_twin(tmp_path, capsys):
    bag = write_currents_bag(tmp_path / 'rig_only', {'rig': _rig()})
    assert main([str(bag), '--no-figures', '--out', str(tmp_path / 'out')]) == 0
    out, err = capsys.readouterr()
    assert "twin: replayed from the bag's rig samples" in out
    assert 'sim.yaml defaults' in out          # the bag recorded no sim_node parameters
    assert 'sim/motor_currents' not in err     # not reported missing: it was replayed
    doc = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert doc['twin_source'] == 'replayed'
    assert doc['twin_replay']['sim_node_parameters'] == 'sim.yaml defaults'
    n = doc['sources']['rig']['samples']
    assert doc['sources']['twin']['samples'] == n       # one twin sample per rig sample
    assert doc['sources']['twin']['sequence_gaps'] == 0
    assert doc['signals']['twin/upstroke']['samples'] == n
    cmp = doc['comparison']
    assert cmp['upstroke']['cycles'] > 5
    # the twin flaps at the rig's 2 Hz crank (the synthetic rig's peaks are noisy: 1 %)
    assert doc['signals']['twin/upstroke']['figures']['mean_cycle_frequency_hz'] == \
        pytest.approx(2.0, rel=1e-3)
    assert doc['signals']['rig/upstroke']['figures']['mean_cycle_frequency_hz'] == \
        pytest.approx(2.0, rel=1e-2)


@pytest.mark.slow
def test_a_bag_with_its_twin_keeps_the_recorded_one(tmp_path):
    twin = settling_currents(6.0, flap_hz=2.0, seed=1)
    bag = write_currents_bag(tmp_path / 'both', {'rig': _rig(), 'twin': twin})
    assert main([str(bag), '--no-figures', '--out', str(tmp_path / 'out')]) == 0
    doc = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert doc['twin_source'] == 'recorded' and doc['twin_replay'] is None


def test_a_rig_without_crank_angle_has_no_twin_and_says_why(tmp_path, capsys):
    bag = write_currents_bag(tmp_path / 'no_phase', {'rig': _rig(phase=False)})
    assert main([str(bag), '--no-figures', '--out', str(tmp_path / 'out')]) == 0
    err = capsys.readouterr().err
    assert 'no twin to compare with' in err and 'crank angle' in err
    doc = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert doc['twin_source'] == 'none' and 'crank angle' in doc['twin_replay']['error']
    assert 'twin' not in doc['sources']
