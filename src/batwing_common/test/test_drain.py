"""DrainedSubscriptions, and the rclpy behaviour it relies on (Jazzy, rclpy 7.1), pinned.

``Subscription.handle.take_message(msg_type, raw=True)`` on a subscription of a node that is
never spun returns ``(bytes, info)`` with the serialized message and rclpy's message-info dict,
and ``None`` when nothing is waiting. If a later rclpy changes that, these tests say so.
"""

from __future__ import annotations

import os
import threading
import time

import pytest

pytestmark = pytest.mark.ros


@pytest.fixture
def context(domain_id):
    import rclpy
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.shutdown(context=ctx)


def _wait(predicate, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.01)


def test_take_message_raw_returns_bytes_and_info_or_none(context):
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String
    node = Node('pin_take_message', context=context)
    try:
        sub = node.create_subscription(String, 'pin_topic', lambda _m: None, 10, raw=True)
        pub = node.create_publisher(String, 'pin_topic', 10)
        with sub.handle:
            assert sub.handle.take_message(sub.msg_type, True) is None
        _wait(lambda: pub.get_subscription_count() == 1, 5.0)
        pub.publish(String(data='hello'))
        taken = []

        def take():
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, True)
            if got is not None:
                taken.append(got)
            return bool(taken)
        _wait(take, 5.0)
        data, info = taken[0]
        assert isinstance(data, bytes)
        assert deserialize_message(data, String).data == 'hello'
        assert isinstance(info['received_timestamp'], int)
        assert abs(info['received_timestamp'] - time.time_ns()) < 60e9
        assert 'source_timestamp' in info
    finally:
        node.destroy_node()


def test_drained_subscriptions_deliver_every_message_in_order(context):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import UInt32

    from batwing_common.drain import DrainedSubscriptions
    got: list[tuple[str, int]] = []
    lock = threading.Lock()

    def on_message(key, data, info):
        with lock:
            got.append((key, deserialize_message(data, UInt32).data))
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    drain = DrainedSubscriptions(context, 'pin_drain', on_message).start()
    pub_node = Node('pin_drain_pub', context=context)
    try:
        drain.add('a', UInt32, 'drain_a', qos)
        drain.add('b', UInt32, 'drain_b', qos)
        pub_a = pub_node.create_publisher(UInt32, 'drain_a', qos)
        pub_b = pub_node.create_publisher(UInt32, 'drain_b', qos)
        _wait(lambda: pub_a.get_subscription_count() == pub_b.get_subscription_count() == 1, 5.0)
        for i in range(2000):
            pub_a.publish(UInt32(data=i))
            pub_b.publish(UInt32(data=10_000 + i))
        _wait(lambda: drain.taken == 4000, 10.0)
        assert drain.alive() and drain.error is None
    finally:
        drain.close()
        pub_node.destroy_node()
    assert [v for k, v in got if k == 'a'] == list(range(2000))
    assert [v for k, v in got if k == 'b'] == list(range(10_000, 12_000))
    assert not drain.alive()
    drain.close()  # idempotent


def test_a_failing_callback_stops_the_drain_and_is_kept(context):
    from rclpy.node import Node
    from std_msgs.msg import UInt32

    from batwing_common.drain import DrainedSubscriptions

    def on_message(key, data, info):
        raise OSError(28, 'No space left on device')
    drain = DrainedSubscriptions(context, 'pin_drain_fail', on_message).start()
    pub_node = Node('pin_drain_fail_pub', context=context)
    try:
        drain.add('a', UInt32, 'drain_fail', 10)
        pub = pub_node.create_publisher(UInt32, 'drain_fail', 10)
        _wait(lambda: pub.get_subscription_count() == 1, 5.0)
        pub.publish(UInt32(data=1))
        _wait(lambda: not drain.alive(), 5.0)
        assert isinstance(drain.error, OSError) and drain.error.errno == 28
    finally:
        drain.close()
        pub_node.destroy_node()
