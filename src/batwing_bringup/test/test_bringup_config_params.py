"""Every shipped params file agrees with the ParamSpecs of the node it configures.

One source for each default: the node's ParamSpec. A value in a package's ``config/*.yaml``
must be a parameter the node declares, inside its spec's range (type, choices, limits), and,
unless it is listed below as a deliberate setting of that file, equal to the spec's default
(a YAML that repeats a default must not drift from it: analysis.yaml once said 0.05 A where
the code said 0.02 A).
"""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import yaml

from batwing_common.params_file import node_parameters, section_key

ROOT = Path(__file__).resolve().parents[3]

#: params-file section (node name) -> (module, attribute) of its ParamSpecs
NODE_SPECS = {
    'analysis_node': ('batwing_analysis.node', 'SPECS'),
    'driver_node': ('batwing_driver.config', 'PARAMS'),
    'sim_node': ('batwing_sim.node_params', 'SPECS'),
    'wing_tf_node': ('batwing_sim.tf_node', 'SPECS'),
    'flap_profile': ('batwing_bringup.profile_node', 'SPECS'),
    'recorder_node': ('batwing_bringup.recorder_node', 'SPECS'),
    'foxglove_node': ('batwing_bringup.foxglove_node', 'SPECS'),
    'player_node': ('batwing_bringup.player_node', 'SPECS'),
}
#: sections that are not a node's parameters, and who reads them
NOT_NODES = {'batwing_run': 'batwing-run itself (batwing_bringup.graph.JobConfig)'}
#: YAML files that are not ROS params files, and who reads (and checks) them
OTHER_FORMATS = {'plant.yaml': 'batwing_rig (PLANT.md)',
                 'table1.yaml': 'batwing_sim.params.load_params'}
#: (file, node, parameter): values a file sets on purpose, different from the default
DELIBERATE = {
    ('main_job.yaml', 'flap_profile', 'frequency_hz'): 'the main job\'s profile',
    ('identification.yaml', 'flap_profile', 't_s'): 'the identification staircase',
    ('identification.yaml', 'flap_profile', 'frequency_hz'): 'the identification staircase',
    ('identification.yaml', 'flap_profile', 'ramp_s'): 'the identification staircase',
    ('identification.yaml', 'flap_profile', 'stop_after_s'): 'the identification staircase',
}

CONFIGS = sorted(ROOT.glob('src/*/config/**/*.yaml'))


def _specs(node: str) -> dict:
    module, attr = NODE_SPECS[node]
    return {s.name: s for s in getattr(importlib.import_module(module), attr)}


def test_the_shipped_configs_are_found():
    names = {p.name for p in CONFIGS}
    assert {'analysis.yaml', 'driver.yaml', 'sim.yaml', 'main_job.yaml'} <= names


@pytest.mark.parametrize('path', CONFIGS, ids=[str(p.relative_to(ROOT)) for p in CONFIGS])
def test_every_config_value_is_in_range_and_a_repeated_default_equals_it(path):
    if path.name in OTHER_FORMATS:
        return
    doc = yaml.safe_load(path.read_text()) or {}
    problems = []
    for key, body in doc.items():
        # the node this section configures, in any of params_file.KEY_FORMS ('/**/driver_node')
        node = next((n for n in NODE_SPECS if section_key({key: body}, n) == key), key)
        if node in NOT_NODES:
            continue
        assert node in NODE_SPECS, f'{path.name}: section {node!r} configures no known node'
        specs = _specs(node)
        for name, value in (body or {}).get('ros__parameters', {}).items():
            spec = specs.get(name)
            if spec is None:
                problems.append(f'{node}.{name}: not a parameter of {node}')
                continue
            try:
                checked = spec.check(value)
            except ValueError as exc:
                problems.append(f'{node}.{name}: {exc}')
                continue
            if checked != spec.default and (path.name, node, name) not in DELIBERATE:
                problems.append(f'{node}.{name}: {value!r} repeats the default '
                                f'{spec.default!r} wrongly (set it equal, drop it, or list '
                                f'it as deliberate in this test)')
    assert not problems, f'{path.relative_to(ROOT)}:\n' + '\n'.join(problems)


def test_the_deliberate_settings_still_exist_and_differ():
    for (name, node, param), why in DELIBERATE.items():
        (path,) = [p for p in CONFIGS if p.name == name]
        value = node_parameters(yaml.safe_load(path.read_text()), node)[param]
        assert _specs(node)[param].check(value) != _specs(node)[param].default, (name, why)
