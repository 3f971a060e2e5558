"""batwing-run's progress line and node list, from plain values (no ROS)."""

from __future__ import annotations

from types import SimpleNamespace

from batwing_bringup.job_progress import nodes_seen_text, progress_line
from batwing_common.link_state import LinkState


def _rig(**kw):
    base = dict(measured_frequency_hz=2.5, frames_received=1234, sample_rate_hz=500.0,
                link_state=LinkState.UP, hardware_free=True)
    return SimpleNamespace(**{**base, **kw})


def test_the_line_before_anything_is_heard():
    assert progress_line(0.0, 15.0, None, None, {}) == \
        't   0.0/15 s  f_cmd -  rig: no status yet'


def test_the_line_with_a_command_the_rig_and_the_recorder():
    cmd = SimpleNamespace(frequency_hz=2.5, enable=True)
    line = progress_line(3.25, 60.0, cmd, _rig(), {'messages': '900', 'rate_msg_per_s': '300'})
    assert line == ('t   3.2/60 s  f_cmd 2.50 Hz  f_meas 2.50 Hz  rig    1234 frames (500.0/s)'
                    '  link UP (hardware-free)  recorded 900 msgs (300/s)')


def test_a_stop_command_an_unknown_link_state_and_a_board():
    line = progress_line(1.0, 5.0, SimpleNamespace(frequency_hz=2.0, enable=False),
                         _rig(link_state=7, hardware_free=False), {})
    assert 'f_cmd stop' in line and line.endswith('link 7')


def test_the_nodes_not_on_the_domain_yet_are_marked():
    assert nodes_seen_text(['driver_node', 'sim_node'], ['batwing_run', 'sim_node']) == \
        'driver_node (not yet), sim_node'
    assert nodes_seen_text([], ['x']) == ''
