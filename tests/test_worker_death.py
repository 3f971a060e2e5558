"""Issue #24 §2, the rule for every node: a work thread that ends unexpectedly gives ERROR on
/diagnostics with the real cause, and the node exits non-zero (``exit_code`` =
``EXIT_WORKER_DIED``, 3, which run_node returns; sim_node's in tests/test_sim_node.py).

Each real node is built in this process on a context of the test's own (its DDS, its threads,
its rig process where it has one) and one of its work threads meets an exception its code
never raises (injected); the test hears the ERROR on /diagnostics over DDS. Before: the
driver's reader, the recorder's and the analysis' drain threads died quietly (the node stayed
up, OK, exit 0), foxglove_node reported ERROR and exited 0, an executor callback's exception
left run_node as a traceback (exit 1, no /diagnostics), the player's failure had no
/diagnostics.
"""

from __future__ import annotations

import os
import subprocess
import threading

import pytest

from batwing_testing import executable, ros_env, wait_until
from batwing_common.topics import NAMESPACE, full

pytestmark = [pytest.mark.ros]
NS = NAMESPACE


@pytest.fixture
def graph(domain_id):
    """(context, add): nodes added are spun in a thread; an ERROR listener's messages in
    ``errors`` (status name -> messages)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    listen_ctx = rclpy.context.Context()      # the listener outlives the failing node's context
    rclpy.init(context=listen_ctx, domain_id=domain_id)
    listener = rclpy.create_node('error_listener', context=listen_ctx)
    errors: dict[str, list[str]] = {}
    lock = threading.Lock()

    def on_diag(msg):
        with lock:
            for st in msg.status:
                errors.setdefault(f'seen:{st.name}', [])   # its publisher matched
                if st.level == b'\x02':
                    errors.setdefault(st.name, []).append(st.message)
    listener.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ex = SingleThreadedExecutor(context=ctx)
    lex = SingleThreadedExecutor(context=listen_ctx)
    lex.add_node(listener)
    nodes = []
    stop = threading.Event()

    def spin(executor, c):
        while not stop.is_set() and c.ok():
            try:
                executor.spin_once(timeout_sec=0.01)
            except ExternalShutdownException:
                return
    threads = [threading.Thread(target=spin, args=(ex, ctx), daemon=True),
               threading.Thread(target=spin, args=(lex, listen_ctx), daemon=True)]
    for th in threads:
        th.start()

    def add(node):
        nodes.append(node)
        ex.add_node(node)
        return node
    try:
        yield ctx, add, errors, listener
    finally:
        stop.set()
        for th in threads:
            th.join(2.0)
        for node in nodes:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        listener.destroy_node()
        ctx.try_shutdown()
        listen_ctx.try_shutdown()


def _matched(errors, status):
    """The node's /diagnostics heard once (a failure right at start-up would have nobody to
    tell: the publisher not matched yet)."""
    wait_until(lambda: f'seen:{status}' in errors, 20.0, what=f'{status!r} on /diagnostics')


def _failed(node, ctx, errors, status, cause, timeout_s=20.0):
    from batwing_common.node_main import EXIT_WORKER_DIED
    wait_until(lambda: getattr(node, 'exit_code', 0) == EXIT_WORKER_DIED, timeout_s,
               what=f'{node.get_name()} failing')
    assert cause in node.worker_error, node.worker_error
    assert not ctx.ok()                 # shut down: run_node returns exit_code
    wait_until(lambda: any(cause in m for m in errors.get(status, [])), 10.0,
               what=f'ERROR {cause!r} on /diagnostics from {status!r}')


@pytest.mark.slow
def test_driver_reader_thread_death(graph):
    from batwing_driver.node import DriverNode
    ctx, add, errors, _ = graph
    node = add(DriverNode(context=ctx, namespace=NS))
    link = node.link
    wait_until(lambda: link.is_up(), 60.0, what='the link up')

    def broken_step():      # a BaseException: the loop contains every Exception as a fault
        raise SystemExit('injected: the reader met a BaseException')
    _matched(errors, 'batwing_driver: rig link')
    link._step = broken_step
    _failed(node, ctx, errors, 'batwing_driver: rig link', 'serial reader thread stopped')
    assert 'injected: the reader met a BaseException' in node.worker_error


@pytest.mark.slow
def test_recorder_drain_thread_death(graph, tmp_path):
    from rclpy.parameter import Parameter

    from batwing_bringup.recorder_node import RecorderNode
    ctx, add, errors, _ = graph
    node = add(RecorderNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'bag'))]))

    def broken(_queues):
        raise RuntimeError('injected: the pass failed')
    _matched(errors, 'recorder_node')
    node._drain._on_pass = broken
    _failed(node, ctx, errors, 'recorder_node', 'drain thread stopped')
    assert 'injected: the pass failed' in node.worker_error


@pytest.mark.slow
def test_analysis_intake_thread_death(graph):
    from batwing_analysis.node import AnalysisNode
    ctx, add, errors, _ = graph
    node = add(AnalysisNode(context=ctx, namespace=NS))

    def broken(_queues):
        raise SystemExit('injected: a BaseException in the pass')
    _matched(errors, 'analysis_node: rig')
    node._drain._on_pass = broken
    _failed(node, ctx, errors, 'analysis_node: rig', 'drain thread stopped')


@pytest.mark.slow
def test_foxglove_relay_thread_death(graph):
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from batwing_bringup.foxglove_node import FoxgloveNode
    ctx, add, errors, listener = graph
    node = add(FoxgloveNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter('port', value=0), Parameter('host', value='127.0.0.1')]))

    def broken(*_args):
        raise RuntimeError('injected: the websocket send failed')
    _matched(errors, 'foxglove_node')
    node._relay.send = broken
    pub = listener.create_publisher(String, full('chatter'), 10)
    wait_until(lambda: pub.get_subscription_count() > 0, 20.0, what='foxglove_node serving')
    wait_until(lambda: pub.publish(String(data='x')) or node.exit_code, 20.0, interval_s=0.1,
               what='the relay failing')
    _failed(node, ctx, errors, 'foxglove_node', 'drain thread stopped')


def _run_node_with(factory, domain_id, monkeypatch) -> tuple[int, dict]:
    """run_node(factory) in this process on the test's domain; (its status, ERRORs heard)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from batwing_common.node_main import run_node
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    listener = rclpy.create_node('error_listener', context=ctx)
    errors: dict[str, list[str]] = {}
    listener.create_subscription(DiagnosticArray, '/diagnostics', lambda m: [
        errors.setdefault(s.name, []).append(s.message) for s in m.status
        if s.level == b'\x02'], 50)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(listener)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.01)
                                          for _ in iter(stop.is_set, True)], daemon=True)
    th.start()
    try:
        code = run_node(factory, ['node', '--ros-args', '-r', f'__ns:={NS}'])
        wait_until(lambda: errors, 10.0, what='an ERROR on /diagnostics')
    finally:
        stop.set()
        th.join(2.0)
        listener.destroy_node()
        ctx.try_shutdown()
    return code, errors


@pytest.mark.slow
def test_wing_tf_node_callback_failure(domain_id, monkeypatch):
    """An executor callback that raises (wing_tf_node has no thread but the executor's): ERROR
    on /diagnostics with the cause, status 3 (it used to leave run_node as a traceback)."""
    from sensor_msgs.msg import JointState

    from batwing_sim.tf_node import WingTfNode

    def broken(self, _msg):
        raise RuntimeError('injected: the transform failed')
    monkeypatch.setattr(WingTfNode, '_on_joints', broken)

    def factory():
        node = WingTfNode()
        # a joint state from the node itself, once it runs: the callback fails
        pub = node.create_publisher(JointState, 'sim/joint_states', 10)
        node.create_timer(0.5, lambda: pub.publish(JointState()))
        return node
    code, errors = _run_node_with(factory, domain_id, monkeypatch)
    assert code == 3
    assert any('executor callback stopped' in m and 'injected' in m
               for m in errors.get('wing_tf_node', [])), errors


def test_flap_profile_callback_failure(domain_id, monkeypatch):
    from batwing_bringup.profile_node import FlapProfileNode

    def broken(self):
        raise RuntimeError('injected: the profile tick failed')
    monkeypatch.setattr(FlapProfileNode, '_tick', broken)
    code, errors = _run_node_with(FlapProfileNode, domain_id, monkeypatch)
    assert code == 3
    assert any('injected: the profile tick failed' in m
               for m in errors.get('flap_profile', [])), errors


@pytest.mark.slow
def test_player_failure_is_an_error_on_diagnostics(tmp_path, domain_id):
    """player_node on a damaged bag (a real process): exit 1 (as before) and now ERROR on
    /diagnostics with the cause."""
    from test_bringup_player_damaged import _damaged_bag
    bag = _damaged_bag(tmp_path)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('error_listener', context=ctx)
    errors = []
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: errors.extend(
        s.message for s in m.status if s.level == b'\x02' and s.name == 'player_node'), 10)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.01)
                                          for _ in iter(stop.is_set, True)], daemon=True)
    th.start()
    try:
        proc = subprocess.run([str(executable('batwing_bringup', 'player_node')), str(bag),
                               '--delay', '2', '--rate', '50'],
                              env=ros_env(domain_id), capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 1, proc.stdout + proc.stderr
        wait_until(lambda: errors, 10.0, what='the ERROR on /diagnostics')
        assert 'playback stopped after' in errors[0]
    finally:
        stop.set()
        th.join(2.0)
        node.destroy_node()
        ctx.try_shutdown()
