"""The shipped Foxglove and PlotJuggler layouts name only real topics and fields, and the
Foxglove layout's panels draw from a reference bag."""

from __future__ import annotations

import json
from pathlib import Path
import xml.etree.ElementTree as ET

import pytest

from batwing_bringup.layouts import (foxglove_paths, LayoutError, MessagePath,
                                     parse_foxglove_path, parse_plotjuggler_series,
                                     plotjuggler_series, render_preview, resolve)
from batwing_bringup.msgdefs import MessageDefinitions
from batwing_common.topics import ANALYSIS_RETURN_MAP, SIM_TIP, SIM_WING_STATE, full

ROOT = Path(__file__).resolve().parents[3]
LAYOUTS = ROOT / 'src' / 'batwing_bringup' / 'layouts'
BAG = ROOT / 'bags' / 'ref_mid'
# the topics of a main-job graph with --viewer: the reference bag's, plus the viewer's own
EXTRA = {full(SIM_WING_STATE): 'batwing_msgs/msg/WingState',  # left out of the bags too
         '/robot_description': 'std_msgs/msg/String', '/tf': 'tf2_msgs/msg/TFMessage',
         '/tf_static': 'tf2_msgs/msg/TFMessage'}


@pytest.fixture(scope='module')
def topics() -> dict[str, str]:
    meta = (BAG / 'metadata.yaml').read_text()
    import yaml
    info = yaml.safe_load(meta)['rosbag2_bagfile_information']
    found = {t['topic_metadata']['name']: t['topic_metadata']['type']
             for t in info['topics_with_message_count']}
    from batwing_analysis.bagio import LOWPASS_TOPICS  # the reference bags leave these out
    lowpass = {t: 'batwing_msgs/msg/MotorCurrents' for t in LOWPASS_TOPICS.values()}
    return {**found, **lowpass, **EXTRA}


@pytest.fixture(scope='module')
def defs() -> MessageDefinitions:
    return MessageDefinitions([ROOT / 'src' / 'tf2_msgs' / '..'])


def test_message_paths_parse():
    p = parse_foxglove_path(full(ANALYSIS_RETURN_MAP) + '{signal=="rig/upstroke"}.peak_n1')
    assert p == MessagePath(full(ANALYSIS_RETURN_MAP), ('peak_n1',),
                            (('signal', 'rig/upstroke'),))
    assert parse_foxglove_path(f'{full(SIM_WING_STATE)}.q[2]').fields == ('q', '[2]')
    assert parse_plotjuggler_series(f'{full(SIM_TIP)}/point/y', [full(SIM_TIP),
                                    full('sim')]).fields == ('point', 'y')
    with pytest.raises(LayoutError, match='starts with a topic'):
        parse_foxglove_path('batwing.x')


def test_resolve_names_what_is_missing(defs):
    assert resolve(defs, 'batwing_msgs/msg/WingState',
                   parse_foxglove_path('/w.q[1]')) == 'float64'
    assert resolve(defs, 'geometry_msgs/msg/PointStamped',
                   parse_foxglove_path('/t.point.y')) == 'float64'
    assert resolve(defs, 'batwing_msgs/msg/MotorCurrents',
                   parse_foxglove_path('/m.header.stamp.sec')) == 'int32'
    with pytest.raises(LayoutError, match="no field 'upstroke_a'"):
        resolve(defs, 'batwing_msgs/msg/MotorCurrents', parse_foxglove_path('/m.upstroke_a'))
    with pytest.raises(LayoutError, match='not an array'):
        resolve(defs, 'batwing_msgs/msg/MotorCurrents', parse_foxglove_path('/m.seq[0]'))
    with pytest.raises(LayoutError, match='filter on'):
        resolve(defs, 'batwing_msgs/msg/MotorCurrents',
                parse_foxglove_path('/m{nope=="x"}.seq'))


def test_foxglove_layout_names_real_topics_and_fields(topics, defs):
    doc = json.loads((LAYOUTS / 'batwing.foxglove.json').read_text())
    paths = foxglove_paths(doc)
    assert len(paths) >= 15
    for panel, text in paths:
        p = parse_foxglove_path(text)
        assert p.topic in topics, f'{panel}: {text}: no topic {p.topic}'
        resolve(defs, topics[p.topic], p)
    # every panel of the layout tree is configured, every configured panel placed
    def leaves(n):
        return [n] if isinstance(n, str) else leaves(n['first']) + leaves(n['second'])
    assert sorted(leaves(doc['layout'])) == sorted(doc['configById'])


def test_plotjuggler_layout_names_real_topics_and_fields(topics, defs):
    root = ET.parse(LAYOUTS / 'batwing.plotjuggler.xml').getroot()
    series, streamed = plotjuggler_series(root)
    assert len(series) >= 15 and streamed
    for topic in streamed:
        assert topic in topics
    for text in series:
        p = parse_plotjuggler_series(text, list(topics))
        assert p.topic in streamed, f'{text}: its topic is not streamed'
        resolve(defs, topics[p.topic], p)


@pytest.mark.slow
def test_preview_draws_every_plot_panel_from_a_bag(tmp_path):
    doc = json.loads((LAYOUTS / 'batwing.foxglove.json').read_text())
    out = tmp_path / 'preview.png'
    panels = render_preview(doc, BAG, out)
    assert [p for p in panels if p.startswith('Plot')] == [
        p for p in doc['configById'] if p.startswith('Plot')] or \
        sorted(p for p in panels if p.startswith('Plot')) == sorted(
            p for p in doc['configById'] if p.startswith('Plot'))
    assert any(p.startswith('3D') for p in panels)
    assert out.stat().st_size > 20_000 and out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
