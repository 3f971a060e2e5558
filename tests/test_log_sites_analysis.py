"""Every logging call site of analysis_node, wing_tf_node and of batwing_common.params'
run-time parameter callback, reached once by a real process (issue #24 §2; tests/log_sites.py).

Each node runs with rclpy's console output naming every line's call site
(:func:`log_sites.site_env`) and is taken through each of its paths once: start-up, a live
retune, a malformed sample (analysis); start-up and joint states that miss the URDF's joints
(wing_tf). The test then asserts the words of each line and that no site of the node's modules
was left unreached: a site added without a path here fails.
"""

from __future__ import annotations

import subprocess
import sys

import log_sites
import pytest

from batwing_testing import NAMESPACE, wait_until

pytestmark = pytest.mark.ros

ANALYSIS = 'batwing_analysis/batwing_analysis/node.py'
PARAMS = 'batwing_common/batwing_common/params.py'
TF = 'batwing_sim/batwing_sim/tf_node.py'
#: the modules whose every site this file reaches (tests/test_log_sites.py checks it)
COVERS = (ANALYSIS, PARAMS, TF)
ELSEWHERE: dict = {}


def _set(node, target: str, **values: object):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = node.create_client(SetParameters, f'{NAMESPACE}/{target}/set_parameters')
    assert client.wait_for_service(timeout_sec=30.0), f'{target}/set_parameters missing'
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
    wait_until(future.done, 10.0, what=f'{target} set_parameters reply')
    return future.result().results


@pytest.mark.slow
def test_analysis_node_reaches_each_logging_site(start_node, rclpy_node, node_env):
    from batwing_msgs.msg import MotorCurrents

    from batwing_common.qos import SAMPLES
    pub = rclpy_node.create_publisher(MotorCurrents, f'{NAMESPACE}/motor_currents', SAMPLES)
    ex, th = log_sites.spin(rclpy_node)
    try:
        proc = start_node('batwing_analysis', 'analysis_node', env=log_sites.site_env(node_env))
        proc.wait_for_output(r'analysing ', 30.0)
        results = _set(rclpy_node, 'analysis_node', cutoff_hz=40.0)
        assert results[0].successful, results[0].reason
        proc.wait_for_output(r'retuned: ', 10.0)
        wait_until(lambda: pub.get_subscription_count() > 0, 20.0,
                   what='analysis_node subscribed to motor_currents')

        def failed():
            pub.publish(b'\x00\x01\x00\x00' + b'\x07' * 6)     # CDR of no MotorCurrents
            return 'analysis step failed' in proc.output()
        wait_until(failed, 20.0, interval_s=0.1, what='the malformed sample refused')
        assert proc.alive(), proc.output()[-3000:]      # a bad sample is counted, not fatal
    finally:
        ex.shutdown(timeout_sec=1.0)
        th.join(2.0)
    assert proc.stop() == 0
    seen = log_sites.assert_reached([ANALYSIS], [proc.output()])
    log_sites.find(seen, ANALYSIS, r'^analysing /batwing/motor_currents \(rig\) and '
                   r'/batwing/sim/motor_currents \(twin\)', 'INFO')
    log_sites.find(seen, ANALYSIS, r"^retuned: \{'cutoff_hz': 40\.0\}", 'INFO')
    log_sites.find(seen, ANALYSIS, r'^analysis step failed: CdrError: .*MotorCurrents', 'ERROR')


#: a node whose on_change has a bug (a TypeError, not a ValueError): declare_parameters refuses
#: the value with the cause and logs it, the node keeps running (batwing_common.params)
_BUGGY_ON_CHANGE = '''
import rclpy
from rclpy.parameter import Parameter
from batwing_common.params import ParamSpec, declare_parameters
rclpy.init()
node = rclpy.create_node('buggy_node')
def on_change(changes):
    raise TypeError('a bug in on_change: ' + repr(changes))
declare_parameters(node, [ParamSpec('gain', 1.0, 'a gain', 0.0, 10.0, read_only=False)],
                   on_change)
result = node.set_parameters([Parameter('gain', value=2.0)])[0]
print('RESULT', result.successful, result.reason, flush=True)
node.destroy_node()
rclpy.shutdown()
'''


@pytest.mark.slow
def test_a_bug_in_on_change_is_refused_with_its_cause_and_logged(node_env):
    out = subprocess.run([sys.executable, '-c', _BUGGY_ON_CHANGE], capture_output=True,
                         text=True, timeout=60, env=log_sites.site_env(node_env))
    assert out.returncode == 0, out.stderr[-3000:]
    assert "RESULT False gain not applied: TypeError: a bug in on_change: {'gain': 2.0}" in \
        out.stdout, out.stdout
    seen = log_sites.assert_reached([PARAMS], [out.stdout + out.stderr])
    log_sites.find(seen, PARAMS, r"^gain not applied: TypeError: a bug in on_change: "
                   r"\{'gain': 2\.0\}$", 'ERROR')


@pytest.mark.slow
def test_wing_tf_node_reaches_each_logging_site(start_node, rclpy_node, node_env):
    from sensor_msgs.msg import JointState

    from batwing_common.qos import SAMPLES
    pub = rclpy_node.create_publisher(JointState, f'{NAMESPACE}/sim/joint_states', SAMPLES)
    proc = start_node('batwing_sim', 'wing_tf_node', env=log_sites.site_env(node_env))
    proc.wait_for_output(r'/tf of batwing_wing', 30.0)
    wait_until(lambda: pub.get_subscription_count() > 0, 20.0, what='wing_tf_node subscribed')
    msg = JointState(name=['shoulder'], position=[0.1])     # not the URDF's moving joints
    msg.header.stamp.sec = 1

    def warned():
        pub.publish(msg)         # again until one is taken (the first may precede matching)
        return 'joint states without' in proc.output()
    wait_until(warned, 20.0, interval_s=0.1, what='the missing-joints warning')
    assert proc.stop() == 0
    seen = log_sites.assert_reached([TF], [proc.output()])
    log_sites.find(seen, TF, r'^/tf of batwing_wing \(\d joints\) from '
                   r'/batwing/sim/joint_states, .*\.urdf', 'INFO')
    log_sites.find(seen, TF, r"^joint states without \[.*'\]: no /tf \(the URDF names \[", 'WARN')
