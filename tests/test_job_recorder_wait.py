"""batwing-run activates the driver only once the recorder records the rig's and the twin's
sample topics (batwing_bringup.job_lifecycle.wait_recorded), so that the bag has their first
samples: under load the recorder once saw those topics 3 s after their publishers came, and the
bag missed the first second of the flap and of the twin.

The recorder's subscriptions belong to its hidden drain node ``_recorder_node_drain`` in
/batwing; here a node of that name in the test's context stands for it, and the graph is the
real one, as batwing-run's node sees it.
"""

from __future__ import annotations

import threading

import pytest

from batwing_bringup.job_lifecycle import recorded_first, unrecorded, wait_recorded
from batwing_common.qos import SAMPLES
from batwing_common.topics import MOTOR_CURRENTS, NAMESPACE, SIM_MOTOR_CURRENTS, SIM_TIP, full

pytestmark = pytest.mark.ros


@pytest.mark.slow
def test_the_driver_waits_for_the_recorders_subscriptions_and_no_one_elses(rclpy_node):
    import rclpy
    from batwing_msgs.msg import MotorCurrents
    topics = [full(MOTOR_CURRENTS), full(SIM_MOTOR_CURRENTS)]
    said: list[str] = []
    stop = threading.Event()
    assert unrecorded(rclpy_node, topics, 'recorder_node', NAMESPACE) == topics
    # a subscriber that is not the recorder (analysis_node, a probe) does not count
    other = rclpy.create_node('analysis_node', namespace=NAMESPACE, context=rclpy_node.context)
    drain = rclpy.create_node('_recorder_node_drain', namespace=NAMESPACE,
                              context=rclpy_node.context)
    try:
        other.create_subscription(MotorCurrents, full(MOTOR_CURRENTS), lambda m: None, SAMPLES)
        drain.create_subscription(MotorCurrents, full(MOTOR_CURRENTS), lambda m: None, SAMPLES)
        assert not wait_recorded(rclpy_node, topics, stop, said.append, namespace=NAMESPACE,
                                 timeout_s=0.5)
        assert said == [f'  the recorder does not record {full(SIM_MOTOR_CURRENTS)} after 0.5 '
                        f's: activating the driver anyway (the bag misses their start)']
        drain.create_subscription(MotorCurrents, full(SIM_MOTOR_CURRENTS), lambda m: None,
                                  SAMPLES)
        assert wait_recorded(rclpy_node, topics, stop, said.append, namespace=NAMESPACE,
                             timeout_s=10.0)
        assert len(said) == 1
        stop.set()                     # a stop ends the wait at once, not recorded
        assert not wait_recorded(rclpy_node, [full(SIM_TIP)], stop, said.append,
                                 namespace=NAMESPACE, timeout_s=10.0)
        assert len(said) == 1
    finally:
        other.destroy_node()
        drain.destroy_node()


def test_the_topics_are_the_rigs_and_with_sim_node_the_twins():
    assert recorded_first({'driver_node', 'recorder_node'}) == [full(MOTOR_CURRENTS)]
    with_twin = recorded_first({'driver_node', 'recorder_node', 'sim_node'})
    assert with_twin[0] == full(MOTOR_CURRENTS) and full(SIM_MOTOR_CURRENTS) in with_twin
    assert all(t.startswith(f'{NAMESPACE}/sim/') for t in with_twin[1:])
