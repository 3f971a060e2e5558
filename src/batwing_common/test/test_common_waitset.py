"""SubscriptionWait (sim_node's measured drive blocks in it, issue #23), and the rclpy behaviour
it relies on (Jazzy, rclpy 7.1: ``_rclpy.WaitSet``), pinned: it returns False after its timeout
with nothing to take, True as soon as a message is there, at once rather than at the timeout."""

from __future__ import annotations

import os
import threading
import time

import pytest

from batwing_testing import wait_until

pytestmark = pytest.mark.ros


@pytest.fixture
def context(domain_id):
    import rclpy
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_wait_times_out_empty_and_wakes_on_a_message(context):
    from rclpy.node import Node
    from std_msgs.msg import String

    from batwing_common.qos import SAMPLES
    from batwing_common.waitset import SubscriptionWait
    node = Node('pin_waitset', context=context)
    pub = node.create_publisher(String, '/pin_waitset', SAMPLES)
    sub = node.create_subscription(String, '/pin_waitset', lambda m: None, SAMPLES, raw=True)
    waiter = SubscriptionWait(context, [sub])
    wait_until(lambda: pub.get_subscription_count() >= 1, 10.0, interval_s=0.01,
               what='the publisher matched')
    t0 = time.monotonic()
    assert waiter.wait(0.1) is False
    assert time.monotonic() - t0 >= 0.09
    threading.Timer(0.05, lambda: pub.publish(String(data='x'))).start()
    t0 = time.monotonic()
    assert waiter.wait(5.0) is True
    assert time.monotonic() - t0 < 2.0          # woken by the message, not the timeout
    with sub.handle:
        assert sub.handle.take_message(sub.msg_type, True) is not None
    node.destroy_node()
