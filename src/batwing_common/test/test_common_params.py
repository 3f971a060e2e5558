"""Typed, ranged parameter declaration: accepted values, refused values and their messages."""

from __future__ import annotations

import math

import pytest
import rclpy
from rclpy.parameter import Parameter

from batwing_common.params import ParameterError, ParamSpec, declare_parameters

SPECS = [
    ParamSpec('rate_hz', 500.0, 'publish rate', min=1.0, max=2000.0),
    ParamSpec('order', 2, 'filter order', min=1, max=8),
    ParamSpec('port', '', 'device path'),
    ParamSpec('storage', 'mcap', 'bag storage', choices=('mcap', 'sqlite3')),
    ParamSpec('enabled', True, 'switch'),
    ParamSpec('gains', [1.0, 2.0], 'gains', min=0.0, max=10.0),
]


@pytest.fixture
def make_node(domain_id):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    nodes = []

    def make(**overrides):
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        node = rclpy.create_node('params_under_test', context=context,
                                 parameter_overrides=params)
        nodes.append(node)
        return node
    yield make
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)


def test_defaults_are_declared_with_types_descriptions_and_ranges(make_node):
    node = make_node()
    values = declare_parameters(node, SPECS)
    assert values == {'rate_hz': 500.0, 'order': 2, 'port': '', 'storage': 'mcap',
                      'enabled': True, 'gains': [1.0, 2.0]}
    desc = node.describe_parameter('rate_hz')
    assert desc.description == 'publish rate'
    assert desc.type == Parameter.Type.DOUBLE.value
    assert (desc.floating_point_range[0].from_value,
            desc.floating_point_range[0].to_value) == (1.0, 2000.0)
    assert node.describe_parameter('order').integer_range[0].to_value == 8


def test_overrides_within_range_are_returned(make_node):
    node = make_node(rate_hz=1000.0, order=4, storage='sqlite3', gains=[0.5, 9.5])
    values = declare_parameters(node, SPECS)
    assert values['rate_hz'] == 1000.0 and values['order'] == 4
    assert values['storage'] == 'sqlite3' and values['gains'] == [0.5, 9.5]


@pytest.mark.parametrize('overrides,name,fragment', [
    ({'rate_hz': -5.0}, 'rate_hz', '[1.0, 2000.0]'),
    ({'rate_hz': 'fast'}, 'rate_hz', 'float'),
    ({'order': 9}, 'order', '[1, 8]'),
    ({'storage': 'csv'}, 'storage', "['mcap', 'sqlite3']"),
    ({'gains': [1.0, 11.0]}, 'gains', '[0.0, 10.0]'),
    ({'enabled': 1}, 'enabled', 'bool'),
])
def test_refused_values_name_parameter_value_and_range(make_node, overrides, name, fragment):
    node = make_node(**overrides)
    with pytest.raises(ParameterError) as info:
        declare_parameters(node, SPECS)
    message = str(info.value)
    assert f"'{name}'" in message and fragment in message
    assert repr(overrides[name]) in message


def test_non_finite_float_is_refused():
    spec = ParamSpec('cutoff_hz', 10.0, 'cutoff')
    with pytest.raises(ParameterError, match='finite'):
        spec.check(math.nan)
    assert spec.check(3) == 3.0  # an integer is accepted for a float parameter
