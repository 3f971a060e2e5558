"""Each node runs as its own installed process, is seen in the graph, and stops cleanly.

The installed executables are started exactly as ``ros2 run <package> <executable> --ros-args
-r __ns:=/batwing`` would start them (install/<package>/lib/<package>/<executable>, in the
namespace the launch file and batwing-run set): their relative names are the graph's full
names, /diagnostics stays global, and a remap moves one topic.
"""

from __future__ import annotations

import re
import signal
import time

import pytest

from batwing_testing import wait_until
from batwing_common.topics import ANALYSIS_RETURN_MAP, ARM, FLAP_COMMAND, MOTOR_CURRENTS, \
    NAMESPACE, RIG_STATUS, SIM_AERO_WRENCH, SIM_JOINT_STATES, SIM_MOTOR_CURRENTS, SIM_TIP, STOP, \
    full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# node name -> (package, executable, published (topic, type), subscribed (topic, type),
#               services (name, type))
NODES = {
    'sim_node': ('batwing_sim', 'sim_node', [
        (full(SIM_JOINT_STATES), 'sensor_msgs/msg/JointState'),
        (full(SIM_AERO_WRENCH), 'geometry_msgs/msg/WrenchStamped'),
        (full(SIM_TIP), 'geometry_msgs/msg/PointStamped'),
        (full(SIM_MOTOR_CURRENTS), 'batwing_msgs/msg/MotorCurrents'),
        ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
    ], [(full(FLAP_COMMAND), 'batwing_msgs/msg/FlapCommand')], []),
    'driver_node': ('batwing_driver', 'driver_node', [
        (full(MOTOR_CURRENTS), 'batwing_msgs/msg/MotorCurrents'),
        (full(RIG_STATUS), 'batwing_msgs/msg/RigStatus'),
        ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
    ], [(full(FLAP_COMMAND), 'batwing_msgs/msg/FlapCommand')], [
        (full(STOP), 'std_srvs/srv/Trigger'), (full(ARM), 'std_srvs/srv/Trigger'),
    ]),
    'analysis_node': ('batwing_analysis', 'analysis_node', [
        (full(ANALYSIS_RETURN_MAP), 'batwing_msgs/msg/ReturnMap'),
    ], [
        (full(MOTOR_CURRENTS), 'batwing_msgs/msg/MotorCurrents'),
        (full(SIM_MOTOR_CURRENTS), 'batwing_msgs/msg/MotorCurrents'),
    ], []),
}

# a parameter each node must refuse: (name, value as given on the command line)
BAD_PARAMETERS = {
    'sim_node': [('publish_rate_hz', '-5.0'), ('publish_rate_hz', 'fast')],
    'driver_node': [('sample_rate_hz', '-1'), ('lowpass_cutoff_hz', 'nan')],
    'analysis_node': [('cutoff_hz', '-3.0')],
}


def _topics(pairs):
    return {(name, t) for name, types in pairs for t in types}


@pytest.mark.parametrize('node_name', sorted(NODES))
def test_node_is_seen_in_the_graph_and_exits_cleanly_on_sigint(node_name, start_node,
                                                               rclpy_node):
    package, exe, published, subscribed, services = NODES[node_name]
    proc = start_node(package, exe)

    def seen():
        assert proc.alive(), f'{exe} died:\n{proc.output()[-3000:]}'
        return (node_name, NAMESPACE) in rclpy_node.get_node_names_and_namespaces()
    wait_until(seen, 20.0, what=f'{node_name} in the graph')

    def graph():
        return (_topics(rclpy_node.get_publisher_names_and_types_by_node(node_name, NAMESPACE)),
                _topics(rclpy_node.get_subscriber_names_and_types_by_node(node_name, NAMESPACE)),
                _topics(rclpy_node.get_service_names_and_types_by_node(node_name, NAMESPACE)))

    def has_topics():
        assert proc.alive(), f'{exe} died:\n{proc.output()[-3000:]}'
        pubs, subs, srvs = graph()
        return set(published) <= pubs and set(subscribed) <= subs and set(services) <= srvs
    try:
        wait_until(has_topics, 10.0, what=f'the topics of {node_name}')
    except TimeoutError:
        pubs, subs, srvs = graph()
        pytest.fail(f'{node_name} publishes {pubs}, subscribes {subs} and serves {srvs}; '
                    f'expected at least {published}, {subscribed} and {services}')

    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    code = proc.proc.wait(timeout=10)
    elapsed = time.monotonic() - t0
    assert code == 0, f'{exe} exited {code} on SIGINT:\n{proc.output()[-3000:]}'
    assert elapsed < 2.0, f'{exe} took {elapsed:.2f} s to exit after SIGINT'


@pytest.mark.parametrize('node_name,param,value', [
    (node, p, v) for node, cases in sorted(BAD_PARAMETERS.items()) for p, v in cases])
def test_bad_parameter_is_refused_with_one_line(node_name, param, value, start_node):
    package, exe, *_ = NODES[node_name]
    proc = start_node(package, exe, ros_args=('-p', f'{param}:={value}'))
    code = proc.proc.wait(timeout=20)
    out = proc.output()
    assert code != 0, f'{exe} accepted {param}:={value}:\n{out[-2000:]}'
    lines = [line for line in out.splitlines() if f"'{param}'" in line]
    assert len(lines) == 1, f'expected one line naming {param!r}, got:\n{out[-2000:]}'
    assert value.lower() in lines[0].lower() and 'allowed' in lines[0], lines[0]
    assert 'Traceback' not in out, out[-2000:]


def test_a_remap_moves_one_topic_of_analysis_node(start_node, rclpy_node) -> None:
    """Topic names are not parameters: ``-r motor_currents:=...`` moves the rig input (the
    old ``rig_topic``), the other names stay in the namespace."""
    proc = start_node('batwing_analysis', 'analysis_node',
                      ros_args=('-r', 'motor_currents:=/lab/rig_currents'))

    def subscribed():
        assert proc.alive(), f'analysis_node died:\n{proc.output()[-3000:]}'
        if ('analysis_node', NAMESPACE) not in rclpy_node.get_node_names_and_namespaces():
            return set()
        return {name for name, _ in rclpy_node.get_subscriber_names_and_types_by_node(
            'analysis_node', NAMESPACE)}
    wait_until(lambda: {'/lab/rig_currents', full(SIM_MOTOR_CURRENTS)} <= subscribed(),
               20.0, what='analysis_node subscribed to the remapped topic')
    assert full(MOTOR_CURRENTS) not in subscribed()
    proc.wait_for_output(r'analysing /lab/rig_currents \(rig\) and '
                         + re.escape(full(SIM_MOTOR_CURRENTS)) + r' \(twin\)', 10.0)
