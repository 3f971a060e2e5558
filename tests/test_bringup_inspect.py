"""batwing-topic (list, info, echo, hz) against a real publisher process over DDS."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap

import pytest

from batwing_testing import executable, new_domain_id, ros_env, stop_process
from batwing_common.topics import full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DOMAIN_ID = new_domain_id()     # the module's graph
RATE_HZ = 200.0

PUBLISHER = textwrap.dedent(f'''
    import rclpy
    from rclpy.node import Node
    from rclpy.executors import ExternalShutdownException
    from batwing_msgs.msg import MotorCurrents
    from batwing_common.qos import SAMPLES
    rclpy.init()
    from batwing_common.topics import full
    node = Node('inspect_publisher')
    pub = node.create_publisher(MotorCurrents, full('test/currents'), SAMPLES)
    state = {{'seq': 0}}
    def tick():
        pub.publish(MotorCurrents(seq=state['seq'], upstroke_raw_a=1.25))
        state['seq'] += 1
    node.create_timer(1.0 / {RATE_HZ}, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


@pytest.fixture(scope='module')
def env():
    env = ros_env(DOMAIN_ID)
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER], env=env, start_new_session=True)
    try:
        yield env
    finally:
        stop_process(pub)


def _run(env, *args: str) -> str:
    out = subprocess.run([str(executable('batwing_bringup', 'batwing-topic')), *args], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_list_info_echo_hz(env) -> None:
    echoed = _run(env, 'echo', full('test/currents'), '-n', '2')  # waits for the topic
    assert echoed.count('---') == 2
    assert 'upstroke_raw_a: 1.25' in echoed and 'frame_id:' in echoed
    listed = _run(env, 'list', '-t', '--wait', '3.0')  # discovery takes about a second
    assert f"{full('test/currents')} [batwing_msgs/msg/MotorCurrents]" in listed
    info = _run(env, 'info', full('test/currents'))
    assert 'Type: batwing_msgs/msg/MotorCurrents' in info
    assert re.search(r'Publisher count: 1\n  /inspect_publisher: reliable, volatile', info)
    hz = _run(env, 'hz', full('test/currents'), '-n', '3', '-w', '1.0')
    rates = [float(r) for r in re.findall(r'average rate: ([0-9.]+) Hz', hz)]
    assert len(rates) >= 2
    # the publisher's 200 Hz timer itself slips when the machine is loaded: a loose band
    assert rates[-1] == pytest.approx(RATE_HZ, rel=0.25)


def test_unknown_topic_is_reported(env) -> None:
    out = subprocess.run([str(executable('batwing_bringup', 'batwing-topic')), 'echo',
                          '/nope', '--wait', '1'], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode != 0 and 'topic /nope not seen' in out.stderr
