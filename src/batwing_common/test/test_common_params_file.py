"""batwing_common.params_file: a node's section under every key form rcl accepts for it."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from batwing_common.params_file import node_parameters, section_key
from batwing_common.topics import full

CONFIGS = sorted(p for p in (Path(__file__).resolve().parents[2]).glob('*/config/*.yaml')
                 if 'ros__parameters' in p.read_text())


@pytest.mark.parametrize('key', ['/**/sim_node', 'sim_node', '/sim_node', full('sim_node')])
def test_every_key_form_is_found(key) -> None:
    doc = {key: {'ros__parameters': {'publish_rate_hz': 500.0}}, 'other': {}}
    assert section_key(doc, 'sim_node') == key
    assert node_parameters(doc, 'sim_node') == {'publish_rate_hz': 500.0}


def test_the_wildcard_form_wins_and_the_dict_is_the_documents_own() -> None:
    doc = {'sim_node': {'ros__parameters': {'a': 1}}, '/**/sim_node': {'ros__parameters': {}}}
    node_parameters(doc, 'sim_node')['b'] = 2
    assert doc['/**/sim_node']['ros__parameters'] == {'b': 2}


def test_no_section_is_empty() -> None:
    assert node_parameters({}, 'x') == {} and section_key({'x': {'y': 1}}, 'x') is None
    assert node_parameters({'/**/x': {'ros__parameters': None}}, 'x') == {}


def test_installed_node_sections_apply_in_any_namespace() -> None:
    """Every node section of the packages' config files is keyed /**/<node> (a bare <node>
    is rcl's /<node>: it would not reach the graph's nodes in /batwing)."""
    assert len(CONFIGS) >= 6
    for path in CONFIGS:
        doc = yaml.safe_load(path.read_text())
        for key, section in doc.items():
            if isinstance(section, dict) and 'ros__parameters' in section and \
                    key != 'batwing_run':        # read by batwing-run only, never by rcl
                assert key.startswith('/**/'), f'{path}: section {key!r}'
