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


def _wait(predicate, timeout_s: float, what: str = 'the message taken') -> None:
    wait_until(predicate, timeout_s, interval_s=0.01, what=what)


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


def _publish_when_subscribed(pub, values, msg_type):
    _wait(lambda: pub.get_subscription_count() >= 1, 5.0)
    for v in values:
        pub.publish(msg_type(data=v))


def test_a_pass_of_its_own_gets_every_queue_and_takes_in_batches(context):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt32

    from batwing_common.drain import DrainedSubscriptions
    passes: list[dict] = []

    def on_pass(queues):
        got = {key: [m.data for m, _info in take.batch(100)] for take, key in queues}
        if any(got.values()):
            passes.append(got)
        return sum(len(v) for v in got.values())
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    drain = DrainedSubscriptions(context, 'pin_pass', on_pass=on_pass, period_s=0.05)
    pub_node = Node('pin_pass_pub', context=context)
    try:
        drain.add('a', UInt32, 'pass_a', qos, raw=False)   # deserialized by rclpy
        drain.add('b', UInt32, 'pass_b', qos, raw=False)
        pub_a = pub_node.create_publisher(UInt32, 'pass_a', qos)
        pub_b = pub_node.create_publisher(UInt32, 'pass_b', qos)
        _publish_when_subscribed(pub_b, [7], UInt32)
        _publish_when_subscribed(pub_a, range(250), UInt32)
        drain.start()
        _wait(lambda: drain.taken == 251, 10.0)
    finally:
        drain.close()
        pub_node.destroy_node()
    a = [v for p in passes for v in p.get('a', [])]
    assert a == list(range(250)) and [v for p in passes for v in p.get('b', [])] == [7]
    assert max(len(p.get('a', [])) for p in passes) == 100      # batch(100): 100 a pass


def test_on_error_true_keeps_the_drain_going(context):
    from rclpy.node import Node
    from std_msgs.msg import UInt32

    from batwing_common.drain import DrainedSubscriptions
    errors: list[BaseException] = []
    seen: list[int] = []

    def on_message(key, data, info):
        seen.append(len(data))
        if len(seen) == 1:
            raise ValueError('the first message is bad')
    drain = DrainedSubscriptions(context, 'pin_on_error', on_message,
                                 on_error=lambda exc: errors.append(exc) or True).start()
    pub_node = Node('pin_on_error_pub', context=context)
    try:
        drain.add('a', UInt32, 'on_error_a', 10)
        pub = pub_node.create_publisher(UInt32, 'on_error_a', 10)
        _publish_when_subscribed(pub, [1, 2, 3], UInt32)
        _wait(lambda: len(seen) == 3, 5.0)
        assert drain.alive() and drain.error is None
        assert [str(e) for e in errors] == ['the first message is bad']
    finally:
        drain.close()
        pub_node.destroy_node()


def test_beside_a_node_hidden_in_its_namespace_with_its_remapping_not_its_name(domain_id):
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import UInt32

    from batwing_common.drain import DrainedSubscriptions
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, args=[
        '--ros-args', '-r', '__ns:=/pin', '-r', '__node:=renamed', '-r', 'in:=remapped'])
    try:
        owner = Node('owner', context=ctx)
        drain = DrainedSubscriptions.beside(owner, lambda *a: None)
        try:
            assert owner.get_name() == 'renamed'
            assert (drain.node.get_name(), drain.node.get_namespace()) == ('_renamed_drain',
                                                                            '/pin')
            assert drain.add('k', UInt32, 'in', 10) == '/pin/remapped'
            assert drain.add('k', UInt32, '/pin/in', 10, resolve=False) == '/pin/in'
        finally:
            drain.close()
            owner.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_within_a_spun_node_the_executor_never_runs_the_drained_subscriptions(context):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import UInt32

    from batwing_common.drain import DrainedSubscriptions
    owner = Node('pin_within', context=context)
    got: list[int] = []
    drain = DrainedSubscriptions.within(owner, lambda key, msg, info: got.append(msg.data))
    pub_node = Node('pin_within_pub', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(owner)
    try:
        assert drain.add('k', UInt32, 'within_in', 10, raw=False) == '/within_in'
        assert [s.topic_name for s in owner.subscriptions] == ['/within_in']   # the owner's
        pub = pub_node.create_publisher(UInt32, 'within_in', 10)
        _publish_when_subscribed(pub, [5, 6], UInt32)
        for _ in range(20):        # the never-run callback would raise AssertionError
            executor.spin_once(timeout_sec=0.01)
        drain.start()
        _wait(lambda: got == [5, 6], 5.0)
    finally:
        drain.close()
        assert owner.handle is not None          # close() leaves the owner alone
        executor.shutdown()
        pub_node.destroy_node()
        owner.destroy_node()


def test_a_pass_that_outlasts_the_stop_is_reported_and_not_waited_for_twice(context):
    """stop() says False while the thread is still in its pass; close() then does not wait
    for it again (a recorder stuck in one pass once used up its 10 s stop budget that way)."""
    from batwing_common.drain import DrainedSubscriptions
    release = threading.Event()
    entered = threading.Event()

    def on_pass(queues):
        entered.set()
        release.wait(10.0)
        return 0
    drain = DrainedSubscriptions(context, 'pin_slow_pass', on_pass=on_pass).start()
    try:
        _wait(entered.is_set, 10.0)
        assert drain.stop(timeout_s=0.2) is False and drain.alive()
        started = time.monotonic()
        drain.close()
        assert time.monotonic() - started < 1.0      # close() waits 0.1 s, not another stop
        assert drain.node is None
    finally:
        release.set()
    _wait(lambda: not drain._thread.is_alive(), 10.0)
    assert drain.stop(timeout_s=0.0) is True
