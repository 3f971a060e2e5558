"""End to end: ``batwing-run`` for 15 s from the installed workspace, then its bag offline.

The main job runs the whole graph (hardware-free rig + driver_node, sim_node, analysis_node,
recorder_node, flap_profile) as separate processes; afterwards the bag is checked with no ROS
runtime: every node's topics present, sample streams at their configured rates (from the
sources' own stamps) without sequence gaps, the analysis output and the offline report present,
and the bag readable both by rosbags (with only the definitions embedded in it) and by the
``mcap`` reader with its ROS 2 decoder.
"""

from __future__ import annotations

import json
import re
import subprocess

import pytest
import yaml

from batwing_testing import executable, new_domain_id, ros_env
from batwing_common.topics import ANALYSIS_RETURN_MAP, FLAP_COMMAND, MOTOR_CURRENTS, RIG_STATUS, \
    SIM_AERO_WRENCH, SIM_JOINT_STATES, SIM_MOTOR_CURRENTS, SIM_TIP, SIM_WING_STATE, full
from batwing_common.stamps import stamp_s
from batwing_common.link_state import LinkState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DOMAIN_ID = new_domain_id()     # the module's graph
DURATION_S = 15.0

# topic -> (type, publishing node)
EXPECTED = {
    full(FLAP_COMMAND): ('batwing_msgs/msg/FlapCommand', 'flap_profile'),
    full(MOTOR_CURRENTS): ('batwing_msgs/msg/MotorCurrents', 'driver_node'),
    full(RIG_STATUS): ('batwing_msgs/msg/RigStatus', 'driver_node'),
    full(SIM_JOINT_STATES): ('sensor_msgs/msg/JointState', 'sim_node'),
    full(SIM_AERO_WRENCH): ('geometry_msgs/msg/WrenchStamped', 'sim_node'),
    full(SIM_TIP): ('geometry_msgs/msg/PointStamped', 'sim_node'),
    full(SIM_MOTOR_CURRENTS): ('batwing_msgs/msg/MotorCurrents', 'sim_node'),
    full(SIM_WING_STATE): ('batwing_msgs/msg/WingState', 'sim_node'),
    full(ANALYSIS_RETURN_MAP): ('batwing_msgs/msg/ReturnMap', 'analysis_node'),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', 'all nodes'),
}


def _param(package: str, node: str, name: str, default: float) -> float:
    from batwing_bringup.main_job import find_params_file
    path = find_params_file(package, node)
    if path is None:
        return default
    from batwing_common.params_file import node_parameters
    params = node_parameters(yaml.safe_load(path.read_text()) or {}, node)
    return float(params.get(name, default))


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp('e2e')
    cmd = [str(executable('batwing_bringup', 'batwing-run')), '--duration', str(DURATION_S),
           '--out', str(out)]
    proc = subprocess.run(cmd, env=ros_env(DOMAIN_ID), capture_output=True, text=True,
                          timeout=DURATION_S + 120, cwd=out)
    run_dirs = sorted(p for p in out.iterdir() if p.is_dir())
    return proc, (run_dirs[-1] if run_dirs else None)


@pytest.fixture(scope='module')
def bag_messages(run):
    """Every message of the bag, deserialized with the bag's embedded definitions only."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    _, run_dir = run
    store = get_typestore(Stores.EMPTY)
    msgs: dict[str, list] = {}
    with Reader(run_dir / 'bag') as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append((t, store.deserialize_cdr(raw, conn.msgtype)))
    return types, msgs


def test_main_job_completes_and_leaves_bag_and_report(run) -> None:
    proc, run_dir = run
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert 'batwing-run complete' in proc.stdout
    assert 'link UP' in proc.stdout  # progress lines showed the rig link
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()
    report = run_dir / 'report'
    assert (report / 'summary.txt').read_text().strip() in proc.stdout
    analysis = json.loads((report / 'analysis.json').read_text())
    assert analysis['signals'], 'offline analysis found no signal'
    assert list(report.glob('*.png')), 'no figures in the report'
    summary = json.loads((report / 'summary.json').read_text())
    assert summary['ran_s'] >= DURATION_S - 0.5
    assert all(n['returncode'] == 0 and not n['killed'] for n in summary['nodes'])
    # the run's one page (issue #25): written by the job, self-contained (no script, style
    # or image loaded from the network), naming the verdict the summary gives
    page = (report / 'index.html').read_text()
    assert 'Complete' in page and '<script' in page
    assert 'src="http' not in page and not re.search(r'<link[^>]+href="http', page)


def test_every_node_topic_present_with_its_type(bag_messages) -> None:
    types, msgs = bag_messages
    for topic, (msgtype, node) in EXPECTED.items():
        assert types.get(topic) == msgtype, f'{topic} of {node} missing or mistyped'
        assert msgs.get(topic), f'{topic} of {node} has no messages'
    diag_sources = {st.name for _, m in msgs['/diagnostics'] for st in m.status}
    assert any('recorder' in name for name in diag_sources)


@pytest.mark.parametrize(('topic', 'package', 'node', 'rate_param'), [
    (full(MOTOR_CURRENTS), 'batwing_driver', 'driver_node', 'sample_rate_hz'),
    (full(SIM_MOTOR_CURRENTS), 'batwing_sim', 'sim_node', 'publish_rate_hz'),
    (full(SIM_JOINT_STATES), 'batwing_sim', 'sim_node', 'publish_rate_hz'),
])
def test_sample_streams_at_their_rates_without_gaps(bag_messages, topic, package, node,
                                                    rate_param) -> None:
    _, msgs = bag_messages
    nominal = _param(package, node, rate_param, 500.0)
    stamps = [stamp_s(m.header.stamp) for _, m in msgs[topic]]
    assert len(stamps) > nominal * 4, f'{topic}: only {len(stamps)} messages'
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert rate == pytest.approx(nominal, rel=0.02), f'{topic} at {rate:.1f} Hz'
    if hasattr(msgs[topic][0][1], 'seq'):
        seqs = [m.seq for _, m in msgs[topic]]
        gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b != (a + 1) % 2**32]
        assert not gaps, f'{topic}: sequence gaps {gaps[:5]}'


def test_flap_profile_reached_the_rig(bag_messages) -> None:
    _, msgs = bag_messages
    commanded = {round(m.frequency_hz, 3) for _, m in msgs[full(FLAP_COMMAND)]}
    assert commanded >= {1.5, 2.5}
    status = [m for _, m in msgs[full(RIG_STATUS)]]
    assert any(s.link_state == LinkState.UP for s in status)
    assert max(s.measured_frequency_hz for s in status) > 2.0
    assert status[-1].firmware_version


def test_bag_metadata_and_custom_data(run) -> None:
    _, run_dir = run
    meta = yaml.safe_load((run_dir / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    custom = info['custom_data']
    for key in ('batwing.git_revision', 'batwing.firmware_version',
                'batwing.parameters.sim_node', 'batwing.parameters.analysis_node',
                'batwing.parameters.driver_node', 'batwing.config.main_job.yaml'):
        assert custom.get(key), f'custom_data lacks {key}'
    for t in info['topics_with_message_count']:
        assert t['topic_metadata']['offered_qos_profiles'], t['topic_metadata']['name']
        assert t['topic_metadata']['type_description_hash'].startswith('RIHS01_')


def test_bag_reads_with_the_mcap_reader(run, bag_messages) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    _, run_dir = run
    _, msgs = bag_messages
    counts: dict[str, int] = {}
    for path in sorted((run_dir / 'bag').glob('*.mcap')):
        with path.open('rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, decoded in reader.iter_decoded_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                assert decoded is not None
    assert counts == {k: len(v) for k, v in msgs.items()}
