"""recorder_node's selection, run metadata and status values, without a node."""

from __future__ import annotations

from datetime import datetime
import json
from types import SimpleNamespace

import pytest

from batwing_bringup.recorder_meta import (TopicSelection, firmware_entries, parameters_entry,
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
