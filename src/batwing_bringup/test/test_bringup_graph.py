"""batwing_bringup.graph: the main job's ROS-free parts (domain, refusal, verdicts, output)."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import pytest

from batwing_bringup import graph
from batwing_common.topics import MOTOR_CURRENTS, RIG_STATUS, full
from batwing_common.link_state import LinkState


def test_default_domain_differs_per_user_and_stays_in_range() -> None:
    ids = [graph.default_domain_id(uid) for uid in [0, *range(1000, 1101)]]
    assert ids[0] == 42                               # root: the domain run.sh used to set
    assert len(set(ids[1:])) == len(ids[1:])          # 101 consecutive users: no two share one
    assert all(0 <= i <= graph.DOMAIN_ID_MAX for i in ids)
    assert graph.default_domain_id(1000) != graph.default_domain_id(0)


@pytest.mark.parametrize('text', ['x', '-1', '233', '1.5', ''])
def test_bad_domain_ids_are_refused_naming_the_value(text: str) -> None:
    with pytest.raises(graph.JobError, match=rf"--domain='{text}'.*0\.\.232"):
        graph.parse_domain_id(text, '--domain')


def test_good_domain_ids() -> None:
    assert graph.parse_domain_id('0', 'x') == 0 and graph.parse_domain_id('232', 'x') == 232


def test_other_graph_ignores_this_job_and_strangers() -> None:
    assert graph.other_graph(['batwing_run', 'test_probe', '_batwing_topic']) == []
    assert graph.other_graph(['batwing_run', 'driver_node', 'sim_node']) == \
        ['driver_node', 'sim_node']
    # another job still starting: its own batwing_run node is all there is
    assert graph.other_graph(['batwing_run', 'batwing_run']) == ['batwing_run']


def test_refusal_is_one_line_naming_the_domain_and_how_to_pick_another() -> None:
    text = graph.refusal(42, ['driver_node', 'recorder_node'])
    assert '\n' not in text
    assert 'ROS_DOMAIN_ID=42 (driver_node, recorder_node)' in text
    assert 'ROS_DOMAIN_ID=43 ./run.sh' in text and '--domain 43' in text
    assert 'ROS_DOMAIN_ID=0 ' in graph.refusal(graph.DOMAIN_ID_MAX, ['sim_node'])


def test_link_problem_only_when_the_link_never_came_up() -> None:
    assert graph.link_problem('/dev/ttyACM0', True, None) is None
    text = graph.link_problem('/dev/ttyACM9', False, SimpleNamespace(
        link_state=LinkState.DOWN,
        last_error='cannot open /dev/ttyACM9: No such file or directory'))
    assert text.startswith('the rig link never came up on /dev/ttyACM9 (link DOWN: cannot')
    assert 'no RigStatus' in graph.link_problem(None, False, None)


def test_recorder_problem_only_at_error() -> None:
    assert graph.recorder_problem(None, '') is None
    assert graph.recorder_problem(1, 'slow') is None
    assert graph.recorder_problem(2, 'write failed: ENOSPC') == \
        'recorder_node reports ERROR: write failed: ENOSPC'


def test_make_run_dir_numbers_taken_names_and_names_bad_paths(tmp_path: Path) -> None:
    first = graph.make_run_dir(tmp_path / 'runs', 'stamp')
    second = graph.make_run_dir(tmp_path / 'runs', 'stamp')
    assert first.name == 'stamp' and second.name == 'stamp.1' and (second / 'logs').is_dir()
    a_file = tmp_path / 'f'
    a_file.write_text('')
    for bad in (a_file, a_file / 'sub'):
        with pytest.raises(graph.JobError, match=rf'--out {bad}: cannot create .*not a direc'):
            graph.make_run_dir(bad, 'stamp')


def test_write_files_reports_instead_of_raising(tmp_path: Path) -> None:
    assert graph.write_files(tmp_path / 'r', {'a.txt': 'x'}) == []
    assert (tmp_path / 'r' / 'a.txt').read_text() == 'x'
    blocker = tmp_path / 'blocker'
    blocker.write_text('')
    failed = graph.write_files(blocker, {'a.txt': 'x', 'b.json': '{}'})
    assert len(failed) == 1 and 'could not write' in failed[0] and 'a.txt, b.json' in failed[0]
    (tmp_path / 'r' / 'b.json').mkdir()            # a name taken by a folder: that file fails
    failed = graph.write_files(tmp_path / 'r', {'a.txt': 'y', 'b.json': '{}'})
    assert failed == [f'could not write {tmp_path / "r" / "b.json"} (Is a directory)']


def test_format_summary_lists_problems_and_notes() -> None:
    doc = {'status': 'with problems', 'run_dir': '/r', 'ran_s': 1.0, 'duration_s': 5.0,
           'stop_s': 0.1, 'nodes': [{'name': 'driver_node', 'returncode': 0, 'killed': False}],
           'stopped_by': 'SIGHUP', 'notes': ['no offline report: no rig data'],
           'problems': ['the rig link never came up on /dev/x (link DOWN)']}
    text = graph.format_summary(doc)
    assert 'stopped early by SIGHUP' in text and 'note: no offline report' in text
    assert [ln for ln in text.splitlines() if 'PROBLEM' in ln] == \
        ['  PROBLEM: the rig link never came up on /dev/x (link DOWN)']


def test_with_viewer_adds_the_viewer_nodes_before_the_profile() -> None:
    from batwing_bringup.graph import JobConfig, NodeSpec
    nodes = tuple(NodeSpec('p', n, n) for n in ('recorder_node', 'driver_node', 'flap_profile'))
    viewer = (NodeSpec('s', 'wing_tf_node', 'wing_tf_node'),
              NodeSpec('b', 'foxglove_node', 'foxglove_node'))
    cfg = JobConfig(nodes=nodes, viewer_nodes=viewer)
    assert [n.name for n in cfg.with_viewer().nodes] == [
        'recorder_node', 'driver_node', 'wing_tf_node', 'foxglove_node', 'flap_profile']
    assert cfg.with_viewer().with_viewer() == cfg.with_viewer()
    assert JobConfig(nodes=nodes).with_viewer().nodes == nodes


def test_a_remote_driver_is_expected_once_not_another_graph() -> None:
    from batwing_bringup.graph import other_graph
    allowed = frozenset({'driver_node'})
    assert other_graph(['batwing_run', 'driver_node'], allowed=allowed) == []
    assert other_graph(['batwing_run', 'driver_node']) == ['driver_node']
    # two drivers on the domain: one is somebody else's
    assert other_graph(['batwing_run', 'driver_node', 'driver_node'],
                       allowed=allowed) == ['driver_node']
    assert other_graph(['batwing_run', 'driver_node', 'sim_node'],
                       allowed=allowed) == ['sim_node']


def test_once_started_this_jobs_nodes_are_its_own_and_a_second_of_a_name_is_another_graph():
    from batwing_bringup.graph import other_graph
    started = frozenset({'recorder_node', 'driver_node', 'flap_profile'})
    mine = ['batwing_run', 'recorder_node', 'driver_node', 'flap_profile']
    assert other_graph(mine, started=started) == []
    assert other_graph(mine[:2], started=started) == []           # not all discovered yet
    assert other_graph(mine + ['driver_node'], started=started) == ['driver_node']
    assert other_graph(mine + ['sim_node'], started=started) == ['sim_node']
    assert other_graph(mine + ['batwing_run'], started=started) == ['batwing_run']
    # the same names before this job started them: another graph's
    assert other_graph(mine) == ['driver_node', 'flap_profile', 'recorder_node']


def test_a_domain_is_alone_only_on_this_host_with_none_of_its_rtps_ports_held():
    """domain_alone: LOCALHOST discovery, no static peers, and no socket (but this process's
    own) on the domain's 250 RTPS ports; a socket this test binds there is seen."""
    import socket

    from batwing_bringup.graph import RTPS_DOMAIN_GAIN, RTPS_PORT_BASE, domain_alone, \
        own_socket_inodes, udp_ports_bound
    local = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    free = next(d for d in range(60, 100) if not any(
        RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * d <= port < RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * (d + 1)
        for port in udp_ports_bound()))
    assert domain_alone(free, local)
    assert not domain_alone(free, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert not domain_alone(free, {})                 # the default range is SUBNET
    assert not domain_alone(free, dict(local, ROS_STATIC_PEERS='192.168.1.7'))
    port = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * free + 10 + 2 * 7     # participant 7's
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', port))
        assert port in udp_ports_bound()
        assert port not in udp_ports_bound(own_socket_inodes())    # our own: not another's
        inode = os.fstat(sock.fileno()).st_ino
        assert inode in own_socket_inodes()
        assert domain_alone(free, local)             # only this process holds it
        assert not domain_alone(free, local, own=frozenset())     # as if another's
        assert domain_alone(free, local, own=frozenset({inode}))
    assert domain_alone(free, local, own=frozenset())     # closed: free again


def test_rig_samples_recorded_counts_the_bags_rig_samples(tmp_path: Path) -> None:
    import yaml
    from batwing_bringup.graph import rig_samples_recorded
    assert rig_samples_recorded(tmp_path) == 0                 # no metadata.yaml
    (tmp_path / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'topics_with_message_count': [
            {'topic_metadata': {'name': full(MOTOR_CURRENTS)}, 'message_count': 1226},
            {'topic_metadata': {'name': full(RIG_STATUS)}, 'message_count': 24}]}}))
    assert rig_samples_recorded(tmp_path) == 1226
    (tmp_path / 'metadata.yaml').write_text('not: [yaml')
    assert rig_samples_recorded(tmp_path) == 0


def test_the_dds_profile_is_batwings_unless_the_user_chose_one(tmp_path):
    """batwing-run points its nodes at share/batwing_bringup/config/fastdds.xml when nobody set
    a Fast DDS profile; a user's own profile stays; another RMW gets none."""
    share = graph.find_share('batwing_bringup')
    assert share is not None and (share / 'config' / 'fastdds.xml').is_file()
    env: dict[str, str] = {}
    assert graph.dds_profile_default(env) == share / 'config' / 'fastdds.xml'
    assert env[graph.DDS_PROFILE_VAR] == str(share / 'config' / 'fastdds.xml')
    own = {graph.DDS_PROFILE_VAR: str(tmp_path / 'mine.xml')}
    assert graph.dds_profile_default(own) == tmp_path / 'mine.xml'
    assert own == {graph.DDS_PROFILE_VAR: str(tmp_path / 'mine.xml')}
    cyclone = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert graph.dds_profile_default(cyclone) is None
    assert graph.DDS_PROFILE_VAR not in cyclone
