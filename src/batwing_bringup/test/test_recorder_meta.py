"""recorder_node's selection, run metadata and status values, without a node (the parameter
collector with a stand-in for the node whose requests the test answers by hand)."""

from __future__ import annotations

from datetime import datetime
import json
from types import SimpleNamespace

import pytest

from batwing_bringup.recorder_meta import (ParameterCollector, SeveralTypes, TopicSelection,
                                           firmware_entries, parameters_entry,
                                           start_metadata, status_values)
from batwing_common.params import ParameterError
from batwing_common.topics import MOTOR_CURRENTS, SIM_JOINT_STATES, full


def _sel(topics=('',), regex=r'^/batwing/.*|^/diagnostics$', exclude=''):
    return TopicSelection.from_params({'topics': list(topics), 'topic_regex': regex,
                                       'exclude_regex': exclude})


def test_the_regex_selects_unless_topics_are_named_and_exclude_always_wins():
    sel = _sel(exclude='joint')
    assert sel(full(MOTOR_CURRENTS)) and sel('/diagnostics')
    assert not sel('/rosout') and not sel(full(SIM_JOINT_STATES))
    named = _sel(topics=['/rosout', ''])
    assert named('/rosout') and not named(full(MOTOR_CURRENTS))


@pytest.mark.parametrize('name', ['topic_regex', 'exclude_regex'])
def test_a_bad_regular_expression_names_its_parameter(name):
    kw = {'regex': '(' if name == 'topic_regex' else 'x', 'exclude': '(' if
          name == 'exclude_regex' else ''}
    with pytest.raises(ParameterError, match=name):
        _sel(**kw)


def test_start_metadata_holds_parameters_revision_time_and_files(tmp_path):
    f = tmp_path / 'driver.yaml'
    f.write_text('driver_node: {}\n')
    p = {'output': 'x', 'metadata_files': [str(f), '', str(tmp_path / 'gone.yaml')]}
    meta, warnings = start_metadata(p, tmp_path,
                                    now=lambda: datetime(2026, 1, 2, 12))
    assert json.loads(meta['batwing.recorder']) == p
    assert meta['batwing.git_revision'] == ''            # tmp_path: no repository
    assert meta['batwing.started'].startswith('2026-01-0')
    assert meta['batwing.config.driver.yaml'] == 'driver_node: {}\n'
    assert len(warnings) == 1 and 'gone.yaml not read' in warnings[0]


def test_firmware_entries_only_once_the_firmware_is_named():
    status = SimpleNamespace(firmware_version='', protocol_version=3, port='/dev/pts/4',
                             hardware_free=True)
    assert firmware_entries(status) is None
    status.firmware_version = 'bw-1.2'
    assert firmware_entries(status) == {
        'batwing.firmware_version': 'bw-1.2', 'batwing.protocol_version': '3',
        'batwing.rig_port': '/dev/pts/4', 'batwing.hardware_free': 'true'}


def test_parameters_entry_and_status_values():
    assert parameters_entry('/sim_node', {'b': 1, 'a': [1.0]}) == {
        'batwing.parameters.sim_node': '{"a": [1.0], "b": 1}'}
    assert status_values(written=10, rate_msg_per_s=2.345, files=1, late=0,
                         topics=['/b', '/a']) == [
        ('messages', '10'), ('rate_msg_per_s', '2.3'), ('files', '1'),
        ('late_restamped', '0'), ('topics', '/a,/b')]
    class WriteError(RuntimeError):
        outcome = 'the bag is closed as of its last flush'
    values = dict(status_values(written=0, rate_msg_per_s=0.0, files=1, late=0, topics=[],
                                error=WriteError('write failed: ENOSPC')))
    assert values['write_error'] == 'write failed: ENOSPC'
    assert values['bag_state'] == 'the bag is closed as of its last flush'


def test_several_types_said_once_per_set_also_when_the_second_type_comes_later():
    watch = SeveralTypes()
    graph = [('/a', ['std_msgs/msg/String']),
             ('/b', ['std_msgs/msg/String', 'std_msgs/msg/Int32'])]
    assert watch.new(graph) == []                        # nothing recorded yet: nothing to say
    watch.recording('/a', 'std_msgs/msg/String')
    watch.recording('/b', 'std_msgs/msg/String')
    assert watch.new(graph) == [('/b', ['std_msgs/msg/String', 'std_msgs/msg/Int32'],
                                 'std_msgs/msg/String')]
    assert watch.new(graph) == []                        # said once
    later = [('/a', ['std_msgs/msg/String', 'std_msgs/msg/UInt8']), graph[1]]
    assert watch.new(later) == [('/a', ['std_msgs/msg/String', 'std_msgs/msg/UInt8'],
                                 'std_msgs/msg/String')]
    third = [('/b', ['std_msgs/msg/String', 'std_msgs/msg/Int32', 'std_msgs/msg/Bool'])]
    assert [n for n, _, _ in watch.new(third)] == ['/b']  # a new set of types: said again


class _Client:
    """A parameter client whose calls the test answers (or not) by hand."""

    def __init__(self, name):
        from rclpy.task import Future
        self.name, self.calls, self.destroyed, self._future = name, [], False, Future

    def service_is_ready(self):
        return not self.destroyed

    def call_async(self, request):
        future = self._future()
        self.calls.append((request, future))
        return future


class _Node:
    def __init__(self):
        self.clients, self.lines = [], []
        self.get_logger = lambda: SimpleNamespace(
            warning=lambda m: self.lines.append(('WARN', m)),
            info=lambda m: self.lines.append(('INFO', m)))

    def create_client(self, _type, name):
        self.clients.append(_Client(name))
        return self.clients[-1]

    def destroy_client(self, client):
        client.destroyed = True


def test_an_unanswered_parameter_request_is_said_and_asked_again_and_the_late_answer_dropped():
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import GetParameters, ListParameters
    now = [0.0]
    node, notes = _Node(), []
    collector = ParameterCollector(node, ['/sim_node', ''], notes.append, timeout_s=2.0,
                                   clock=lambda: now[0])
    collector.poll()
    first_list = node.clients[0]
    assert [c.name for c in node.clients] == ['/sim_node/list_parameters',
                                              '/sim_node/get_parameters']
    assert len(first_list.calls) == 1
    now[0] = 1.9
    collector.poll()                                     # within the timeout: not asked again
    assert len(first_list.calls) == 1 and node.lines == []
    now[0] = 2.5
    collector.poll()
    assert node.lines == [('WARN', 'parameters of /sim_node: no answer in 2.5 s; asking again')]
    assert first_list.destroyed and node.clients[1].destroyed
    second_list, second_get = node.clients[2:]
    assert len(second_list.calls) == 1
    # the abandoned request's answer arrives late: dropped, nothing asked on its behalf
    first_list.calls[0][1].set_result(ListParameters.Response())
    assert node.clients[1].calls == [] and notes == []
    answer = ListParameters.Response()
    answer.result.names = ['rate_hz']
    second_list.calls[0][1].set_result(answer)
    (request, future), = second_get.calls
    assert list(request.names) == ['rate_hz']
    future.set_result(GetParameters.Response(values=[ParameterValue(type=3, double_value=500.0)]))
    assert notes == [{'batwing.parameters.sim_node': '{"rate_hz": 500.0}'}]
    assert collector.pending == [] and second_list.destroyed and second_get.destroyed
    assert node.lines[-1] == ('INFO', 'parameters of /sim_node recorded (1)')
