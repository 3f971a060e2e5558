"""Every logging call site of flap_profile, player_node, recorder_node (and its metadata
collector) and foxglove_node, reached once by a real process (issue #24 §2; tests/log_sites.py).

Each node runs with its log lines naming their call sites (:func:`log_sites.site_env`) and is
taken through its paths: the profile waits out a rig link that never comes, is latched and
released by RigStatus; the player plays a bag of older definitions and a damaged one; the
recorder and foxglove_node run in an overlay missing tf2_msgs' share directory (a type they
cannot describe) and meet a topic of two types; defensive ``except`` paths that only a failure
of our own code or of rclpy reaches (a drain pass that raises, a parameter service future that
fails) are reached by injecting that failure (:func:`log_sites.patched_main`). The full disk's
line is asserted by tests/test_bringup_recorder.py (``ELSEWHERE``).
"""

from __future__ import annotations

import re
import subprocess

import log_sites
import pytest

from batwing_common.topics import RIG_STATUS, full
from batwing_testing import NAMESPACE, ROOT, executable, wait_until

pytestmark = pytest.mark.ros

PROFILE = 'batwing_bringup/batwing_bringup/profile_node.py'
PLAYER = 'batwing_bringup/batwing_bringup/player_node.py'
RECORDER = 'batwing_bringup/batwing_bringup/recorder_node.py'
META = 'batwing_bringup/batwing_bringup/recorder_meta.py'
FOXGLOVE = 'batwing_bringup/batwing_bringup/foxglove_node.py'
#: the modules whose every site this file reaches (tests/test_log_sites.py checks it)
COVERS = (PROFILE, PLAYER, RECORDER, META, FOXGLOVE)
#: (module, function, severity) -> (the test that reaches it, the words it asserts)
ELSEWHERE = {
    (RECORDER, 'RecorderNode._on_write_error', 'ERROR'): (
        'tests/test_bringup_recorder.py::test_full_disk_is_reported_and_the_bag_kept',
        'write failed'),
}
LEGACY_BAG = ROOT / 'tests' / 'data' / 'legacy_source_in_frame_id'


@pytest.mark.slow
def test_flap_profile_reaches_each_logging_site(start_node, rclpy_node, node_env):
    from batwing_msgs.msg import RigStatus

    from batwing_common.qos import STATUS
    pub = rclpy_node.create_publisher(RigStatus, f'{NAMESPACE}/rig_status', STATUS)
    proc = start_node('batwing_bringup', 'flap_profile', env=log_sites.site_env(node_env),
                      params={'t_s': [0.0, 2.5], 'frequency_hz': [2.0, 3.0],
                              'ramp_s': [0.5, 0.5], 'wait_for_nodes': [''],
                              'wait_for_rig_link': True, 'wait_timeout_s': 0.3,
                              'resend_period_s': 0.0})
    proc.wait_for_output(r't=0\.\d\d s: flap at 2\.0 Hz', 20.0)
    wait_until(lambda: pub.get_subscription_count() > 0, 20.0, what='profile subscribed')
    pub.publish(RigStatus(stop_latched=True))   # link not up: the profile started without it
    proc.wait_for_output(r'flap at 3\.0 Hz not sent \(stop latched\)', 20.0)
    pub.publish(RigStatus(stop_latched=False))
    proc.wait_for_output(r'latch cleared', 20.0)
    assert proc.stop() == 0
    seen = log_sites.assert_reached([PROFILE], [proc.output()])
    log_sites.find(seen, PROFILE, r'^starting the profile after 0\.\d s without +rig link$',
                   'WARN')
    log_sites.find(seen, PROFILE, r'^profile started after 0\.\d s: \[\(0\.0, 2\.0\), '
                   r'\(2\.5, 3\.0\)\]', 'INFO')
    log_sites.find(seen, PROFILE, r'^t=0\.\d\d s: flap at 2\.0 Hz \(ramp 0\.5 s\)$', 'INFO')
    log_sites.find(seen, PROFILE, r'^driver stop latched \(RigStatus\.stop_latched\)', 'WARN')
    log_sites.find(seen, PROFILE, r'^t=2\.\d\d s: flap at 3\.0 Hz not sent', 'INFO')
    log_sites.find(seen, PROFILE, r'^driver stop latch cleared', 'INFO')


@pytest.mark.slow
def test_player_node_reaches_each_logging_site(tmp_path, node_env):
    from test_bringup_player_damaged import _damaged_bag

    outputs = []
    for bag, topic, code in ((LEGACY_BAG, full(RIG_STATUS), 0),
                             (_damaged_bag(tmp_path), '/chatter', 1)):
        run = subprocess.run([str(executable('batwing_bringup', 'player_node')), str(bag),
                              '--delay', '0', '--rate', '50', '--topics', topic],
                             env=log_sites.site_env(node_env), capture_output=True, text=True,
                             timeout=60)
        outputs.append(run.stdout + run.stderr)
        assert run.returncode == code, outputs[-1][-3000:]
    seen = log_sites.assert_reached([PLAYER], outputs)
    legacy, damaged = (log_sites.reached([o]) for o in outputs)
    bag = re.escape(str(LEGACY_BAG))
    log_sites.find(legacy, PLAYER, rf'^playing {bag}: 1 topics at rate 50\.0$', 'INFO')
    log_sites.find(legacy, PLAYER, r"^recorded with older definitions, rewritten in the "
                   r"installed ones: \['/batwing/rig_status'\]$", 'INFO')
    log_sites.find(legacy, PLAYER, r'^played \d+ messages$', 'INFO')
    log_sites.find(damaged, PLAYER, r"^playback stopped after \d+ messages: .*[Cc]hecksum.*"
                   r"batwing-bag-recover", 'ERROR')
    assert seen


#: the recorder with faults of its own code injected: once the flag file exists every drain
#: pass raises (the thread's "drain failed", then the stop's "final drain stopped"); the first
#: ListParameters and GetParameters calls of the metadata collector fail, and its next
#: ListParameters call is never answered (its timeout)
_RECORDER_FAULTS = '''
import os
import rclpy.client
from rclpy.task import Future
from batwing_bringup import recorder_node as rn
FLAG = os.environ['BATWING_TEST_FAULT_FLAG']
_drain_pass = rn.drain_pass
def drain_pass(*args, **kwargs):
    if os.path.exists(FLAG):
        raise RuntimeError('injected: a drain pass failed')
    return _drain_pass(*args, **kwargs)
rn.drain_pass = drain_pass
_call_async = rclpy.client.Client.call_async
_failed = []
def call_async(self, request):
    kind = type(request).__name__
    if kind in ('ListParameters_Request', 'GetParameters_Request') and kind not in _failed:
        _failed.append(kind)
        future = Future()
        future.set_exception(RuntimeError(f'injected: {kind} failed'))
        return future
    if kind == 'ListParameters_Request' and 'unanswered' not in _failed:
        _failed.append('unanswered')
        return Future()         # never answered: the collector's timeout
    return _call_async(self, request)
rclpy.client.Client.call_async = call_async
'''


@pytest.fixture
def publishers(rclpy_node, domain_id):
    """/batwing/chatter (String), /batwing/mixed of two types (String here, Int32 from a
    second participant: one participant refuses a second type), /batwing/tfx (TFMessage)."""
    import rclpy
    from std_msgs.msg import Int32, String
    from tf2_msgs.msg import TFMessage

    from batwing_common.qos import SAMPLES
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    other = rclpy.create_node('log_sites_other_type', context=context)
    node = rclpy_node
    pubs = [(node.create_publisher(String, f'{NAMESPACE}/chatter', SAMPLES), String(data='x')),
            (node.create_publisher(String, f'{NAMESPACE}/mixed', SAMPLES), String(data='y')),
            (other.create_publisher(Int32, f'{NAMESPACE}/mixed', SAMPLES), Int32(data=1)),
            (node.create_publisher(TFMessage, f'{NAMESPACE}/tfx', SAMPLES), TFMessage())]
    ex, th = log_sites.spin(node)
    try:
        yield pubs
    finally:
        ex.shutdown(timeout_sec=1.0)
        th.join(2.0)
        other.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.slow
def test_recorder_node_reaches_each_logging_site(rclpy_node, publishers, node_env, tmp_path):
    pubs = publishers
    flag = tmp_path / 'fail-now'
    env = log_sites.site_env(log_sites.without_packages(node_env, 'tf2_msgs'))
    env['BATWING_TEST_FAULT_FLAG'] = str(flag)
    probe = rclpy_node.get_fully_qualified_name()
    proc = log_sites.script_node(
        'recorder_node', log_sites.patched_main('batwing_bringup.recorder_node',
                                                _RECORDER_FAULTS),
        env, tmp_path / 'logs',
        params={'output': str(tmp_path / 'bag'), 'metadata_nodes': [probe],
                'metadata_files': [str(tmp_path / 'missing.yaml')],
                'metadata_timeout_s': 1.0, 'graph_scan_period_s': 0.2})
    awaited = ('recording /batwing/chatter', 'not recording', 'several types',
               'no answer in', f'parameters of {probe} recorded')
    with proc:
        proc.wait_for_output(r'recording to ', 30.0)

        def missing():
            for pub, msg in pubs:
                pub.publish(msg)
            out = proc.output()
            return [w for w in awaited if w not in out]
        try:
            wait_until(lambda: not missing(), 30.0, interval_s=0.1,
                       what='the recorder saw each topic and recorded the parameters')
        except TimeoutError as exc:
            raise AssertionError(f'{exc}; never said: {missing()}\n{proc.output()[-3000:]}') \
                from None
        flag.touch()        # the injected drain failure: the node fails (exit 3)
        wait_until(lambda: not proc.alive(), 20.0, what='recorder_node exited')
        code = proc.proc.returncode
        out = proc.output()
    assert code == 3, out[-3000:]
    seen = log_sites.assert_reached([RECORDER, META], [out], elsewhere=ELSEWHERE)
    tmp = re.escape(str(tmp_path))
    log_sites.find(seen, RECORDER, rf'^metadata file {tmp}/missing\.yaml not read: \[Errno 2\]',
                   'WARN')
    log_sites.find(seen, RECORDER, rf'^recording to {tmp}/bag \(mcap\)$', 'INFO')
    log_sites.find(seen, RECORDER, r'^recording /batwing/chatter \[std_msgs/msg/String\]$',
                   'INFO')
    log_sites.find(seen, RECORDER, r"^/batwing/mixed has several types \['std_msgs/msg/"
                   r"(Int32|String)', 'std_msgs/msg/(Int32|String)'\]; recording std_msgs",
                   'WARN')
    log_sites.find(seen, RECORDER, r'^not recording /batwing/tfx: no definition file '
                   r'tf2_msgs/msg/TFMessage\.msg under ', 'ERROR')
    log_sites.find(seen, RECORDER, r"^drain failed: RuntimeError\('injected: a drain pass "
                   r"failed'\)$", 'ERROR')
    log_sites.find(seen, RECORDER, r'^final drain stopped: injected: a drain pass failed$',
                   'WARN')
    log_sites.find(seen, META, rf'^parameters of {re.escape(probe)} not listed: injected: '
                   r'ListParameters_Request failed$', 'WARN')
    log_sites.find(seen, META, rf'^parameters of {re.escape(probe)} not read: injected: '
                   r'GetParameters_Request failed$', 'WARN')
    log_sites.find(seen, META, rf'^parameters of {re.escape(probe)} recorded \(\d+\)$', 'INFO')
    log_sites.find(seen, META, rf'^parameters of {re.escape(probe)}: no answer in 1\.\d s; '
                   r'asking again$', 'WARN')


@pytest.mark.slow
def test_foxglove_node_reaches_each_logging_site(start_node, publishers, node_env):
    pubs = publishers
    env = log_sites.site_env(log_sites.without_packages(node_env, 'tf2_msgs', 'batwing_sim'))
    proc = start_node('batwing_bringup', 'foxglove_node', env=env,
                      params={'port': 0, 'graph_scan_period_s': 0.2})
    proc.wait_for_output(r'Foxglove WebSocket server at ', 30.0)

    def all_seen():
        for pub, msg in pubs:
            pub.publish(msg)
        out = proc.output()
        return 'serving /batwing/chatter' in out and 'not serving /batwing/tfx' in out
    wait_until(all_seen, 30.0, interval_s=0.1, what='foxglove_node saw each topic')
    assert proc.stop() == 0
    seen = log_sites.assert_reached([FOXGLOVE], [proc.output()])
    log_sites.find(seen, FOXGLOVE, r'^Foxglove WebSocket server at ws://127\.0\.0\.1:\d+ ',
                   'INFO')
    log_sites.find(seen, FOXGLOVE, r'^no URDF found \(batwing_sim not installed\?\): no '
                   r'/robot_description$', 'WARN')
    log_sites.find(seen, FOXGLOVE, r'^serving /batwing/chatter \[std_msgs/msg/String\]$',
                   'INFO')
    log_sites.find(seen, FOXGLOVE, r'^not serving /batwing/tfx: no definition file '
                   r'tf2_msgs/msg/TFMessage\.msg under ', 'ERROR')
