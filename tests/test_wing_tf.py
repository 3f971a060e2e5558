"""wing_tf_node as a real process: /tf and /tf_static of the twin's wing from its joint states.

The test publishes JointStates with known angles and composes the transforms it receives from
batwing_base to hand_tip; the result must be the model's hand tip at those angles (the model's
own kinematics, batwing_sim._generated), so the frames Foxglove and RViz draw are the twin's.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from batwing_testing import Pacer, hold, wait_until
from batwing_common.topics import SIM_JOINT_STATES, full

pytestmark = pytest.mark.ros


def _matrix(t) -> np.ndarray:
    x, y, z, w = (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
    return m


@pytest.mark.slow
def test_tf_of_the_wing_puts_the_tip_where_the_model_does(rclpy_node, start_node):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage

    from batwing_common.qos import SAMPLES
    from batwing_sim import _generated as gen
    from batwing_sim.model import JOINT_NAMES
    from batwing_sim.params import load_params

    lock = threading.Lock()
    tf: list = []
    static: list = []
    rclpy_node.create_subscription(TFMessage, '/tf', lambda m: tf.append(m), 100)
    rclpy_node.create_subscription(
        TFMessage, '/tf_static', lambda m: static.append(m),
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub = rclpy_node.create_publisher(JointState, full(SIM_JOINT_STATES), SAMPLES)
    ex = SingleThreadedExecutor(context=rclpy_node.context)
    ex.add_node(rclpy_node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        node = start_node('batwing_sim', 'wing_tf_node', params={'publish_rate_hz': 50.0})
        node.wait_for_output(r'/tf of batwing_wing', 20.0)
        wait_until(lambda: pub.get_subscription_count() > 0, 20.0, what='wing_tf_node subscribed')
        rng = np.random.default_rng(7)
        angles = {}
        for k in range(100):  # 100 joint states 2 ms apart: at 50 Hz, every 10th gets a /tf
            q = rng.uniform(-1.2, 1.2, 4)
            angles[k] = q
            msg = JointState(name=list(JOINT_NAMES), position=list(q))
            msg.header.stamp.sec, msg.header.stamp.nanosec = 100, 2_000_000 * k
            pub.publish(msg)
        wait_until(lambda: len(tf) >= 10 and static, 20.0, what='/tf and /tf_static')
    finally:
        ex.shutdown(timeout_sec=1.0)
        spinner.join(2.0)
    with lock:
        got, fixed = list(tf), static[-1]
    assert len(got) == 10  # the rate limit: stamps 0, 20, 40, ... ms
    tips = {t.child_frame_id: t for t in fixed.transforms}
    assert set(tips) == {'hand_tip'} and tips['hand_tip'].header.frame_id == 'hand'
    p = load_params()
    for msg in got:
        k = msg.transforms[0].header.stamp.nanosec // 2_000_000
        assert k % 10 == 0
        by_child = {t.child_frame_id: t for t in msg.transforms}
        assert {t.header.frame_id for t in msg.transforms} <= {'batwing_base', 'wing_frame',
                                                               'arm', 'forearm'}
        pose = np.eye(4)
        for child in ('wing_frame', 'arm', 'forearm', 'hand'):
            pose = pose @ _matrix(by_child[child].transform)
        pose = pose @ _matrix(tips['hand_tip'].transform)
        tip = np.array(gen.outputs(*angles[k], 0, 0, 0, 0, 0.0, p.vector())[8:11])
        np.testing.assert_allclose(pose[:3, 3], tip, atol=1e-9)


@pytest.mark.slow
def test_a_stop_while_joint_states_stream_is_a_clean_exit(rclpy_node, start_node):
    """Issue #24 §2: wing_tf_node exited 1 at shutdown with a traceback in ``take_message``
    ("Unable to convert call argument '0'") in 1 of 2 ``--viewer`` runs. The cause: the stop
    signal's handler raised KeyboardInterrupt in the main thread while the executor was inside
    rclpy's C++ ``take_message``, whose conversion of the message to Python ran the handler;
    pybind11 turned the interrupted conversion into that error, which no one caught.
    run_node's handler now only asks the spin to end (the wakeup fd wakes it). Here the node
    is stopped (SIGINT, as batwing-run stops it) while a 2 kHz stream of joint states keeps it
    taking messages, several times: every exit is 0, without a traceback."""
    from sensor_msgs.msg import JointState

    from batwing_common.qos import SAMPLES
    from batwing_sim.model import JOINT_NAMES

    pub = rclpy_node.create_publisher(JointState, full(SIM_JOINT_STATES), SAMPLES)
    running = threading.Event()
    running.set()

    def stream():
        k = 0
        pace = Pacer(100.0)         # bursts of 20: 2 kHz
        while running.is_set():
            msg = JointState(name=list(JOINT_NAMES), position=[0.1, 0.2, 0.3, 0.4])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 500_000, 10**9)
            pub.publish(msg)
            k += 1
            if k % 20 == 0:
                pace.tick()
    th = threading.Thread(target=stream, daemon=True)
    th.start()
    results = []
    try:
        for _ in range(6):
            node = start_node('batwing_sim', 'wing_tf_node', params={'publish_rate_hz': 2000.0})
            node.wait_for_output(r'/tf of batwing_wing', 20.0)
            wait_until(lambda: pub.get_subscription_count() > 0, 20.0,
                       what='wing_tf_node subscribed')
            hold(0.3, 'wing_tf_node taking the stream when it is stopped')
            code = node.stop(timeout_s=10.0)
            results.append((code, node.output()))
            wait_until(lambda: pub.get_subscription_count() == 0, 20.0,
                       what='wing_tf_node gone')
    finally:
        running.clear()
        th.join(2.0)
    for code, out in results:
        assert code == 0 and 'Traceback' not in out, out[-3000:]
