"""Tunable parameters changed at run time through the nodes' SetParameters services, and the
one clock of each node, as real processes.

Each test node is started with its defaults; a probe (an rclpy node of the test) calls
``/<node>/set_parameters`` as ``ros2 param set`` does, and checks that the value is applied
live (the node's output changes), that a refused value names itself and the range and leaves
the node running on the old one, and that structural parameters are read-only.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from batwing_common import limits
from batwing_testing import NAMESPACE, GraphProbe, wait_until
from batwing_common.topics import ANALYSIS_LOWPASS_RIG, FLAP_COMMAND, MOTOR_CURRENTS, full
from batwing_common.stamps import stamp_s

pytestmark = [pytest.mark.ros, pytest.mark.slow]   # a module of node processes (~30 s)


class Probe(GraphProbe):
    """GraphProbe with a parameter client and a record of messages (with their arrival time
    on the probe's own ROS clock)."""

    def __init__(self, domain_id: int, topics: dict[str, tuple[type, object]]) -> None:
        super().__init__(domain_id, 'params_probe')
        self.got: dict[str, list[tuple[float, object]]] = {k: [] for k in topics}
        clock = self.node.get_clock()
        self.subs = {name: self.node.create_subscription(
            msg_type, name, lambda m, n=name: self._on(n, clock, m), qos)
            for name, (msg_type, qos) in topics.items()}
        self._clients: dict[str, object] = {}
        self.spin_in_thread()

    def _on(self, name: str, clock, msg: object) -> None:
        with self.lock:
            self.got[name].append((clock.now().nanoseconds * 1e-9, msg))

    def messages(self, name: str) -> list:
        with self.lock:
            return list(self.got[name])

    def set(self, node: str, **values: object):
        """SetParameters on ``node``: the results, one per value."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self._client(SetParameters, f'{NAMESPACE}/{node}/set_parameters')
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                for k, v in values.items()])
        future = client.call_async(req)
        wait_until(future.done, 10.0, what=f'{node} set_parameters reply')
        return future.result().results

    def get(self, node: str, name: str) -> object:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        client = self._client(GetParameters, f'{NAMESPACE}/{node}/get_parameters')
        future = client.call_async(GetParameters.Request(names=[name]))
        wait_until(future.done, 10.0, what=f'{node} get_parameters reply')
        return parameter_value_to_python(future.result().values[0])

    def describe(self, node: str, name: str):
        from rcl_interfaces.srv import DescribeParameters
        client = self._client(DescribeParameters, f'{NAMESPACE}/{node}/describe_parameters')
        future = client.call_async(DescribeParameters.Request(names=[name]))
        wait_until(future.done, 10.0, what=f'{node} describe_parameters reply')
        return future.result().descriptors[0]

    def _client(self, srv: type, name: str):
        if name not in self._clients:
            client = self.node.create_client(srv, name)
            assert client.wait_for_service(timeout_sec=60.0), f'{name} missing'
            self._clients[name] = client
        return self._clients[name]


def _refused(result, *fragments: str) -> bool:
    return not result.successful and all(f in result.reason for f in fragments)


# ------------------------------------------------------------------------------ analysis
def test_analysis_cutoff_is_retuned_live_exactly_as_the_library_does(start_node, domain_id):
    from batwing_common.filters import StreamingLowPass, design_lowpass
    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents

    proc = start_node('batwing_analysis', 'analysis_node')
    out = full(ANALYSIS_LOWPASS_RIG)
    probe = Probe(domain_id, {out: (MotorCurrents, SAMPLES)})
    try:
        pub = probe.node.create_publisher(MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
        proc.wait_for_output(r'analysing', timeout_s=60.0)
        wait_until(lambda: pub.get_subscription_count() >= 1, 30.0, what='analysis listens')
        # and the way back: every low-pass sample from the first one is asserted below, so the
        # probe's reader must be matched with the analysis' writer before anything is sent (a
        # fresh-clone run once lost seq 0's, sent before that match)
        wait_until(lambda: probe.subs[out].get_publisher_count() >= 1, 30.0,
                   what="the probe matched with analysis' low-pass publisher")

        def send(first: int, n: int, value: float) -> None:
            for i in range(first, first + n):
                m = MotorCurrents()
                m.header.stamp.sec, m.header.stamp.nanosec = 100 + i // 500, (i % 500) * 2_000_000
                m.seq = i
                m.upstroke_raw_a = m.downstroke_raw_a = value
                m.flap_phase_rad = math.nan
                pub.publish(m)

        def seen(seq: int) -> bool:
            return any(m.seq >= seq for _, m in probe.messages(out))
        send(0, 200, 0.5)
        wait_until(lambda: seen(199), 20.0, what='the low-pass of the first 200 samples')

        desc = probe.describe('analysis_node', 'cutoff_hz')
        assert not desc.read_only and desc.floating_point_range[0].to_value == 50000.0
        assert probe.describe('analysis_node', 'sample_rate_hz').read_only
        (ok,) = probe.set('analysis_node', cutoff_hz=2.0)
        assert ok.successful, ok.reason
        (bad,) = probe.set('analysis_node', cutoff_hz=300.0)      # above Nyquist (250 Hz)
        assert _refused(bad, '300.0', '250.0'), bad
        (ro,) = probe.set('analysis_node', sample_rate_hz=1000.0)
        assert _refused(ro, 'read-only'), ro
        (rule,) = probe.set('analysis_node', relative_prominence=0.0)
        assert _refused(rule, 'restart'), rule
        (prom,) = probe.set('analysis_node', current_prominence_a=0.3)
        assert prom.successful, prom.reason
        assert probe.get('analysis_node', 'current_prominence_a') == 0.3
        assert probe.get('analysis_node', 'cutoff_hz') == 2.0

        send(200, 200, 1.5)
        wait_until(lambda: seen(399), 20.0, what='the low-pass of the step')
        ref = StreamingLowPass(design_lowpass(20.0, 500.0, 4))
        want = list(ref.process(np.full(200, 0.5)))
        ref.retune(design_lowpass(2.0, 500.0, 4))
        want += list(ref.process(np.full(200, 1.5)))
        got = {m.seq: m for _, m in probe.messages(out)}
        assert set(range(400)) <= set(got)
        for i in range(400):
            assert got[i].upstroke_filtered_a == pytest.approx(want[i], abs=1e-9), i
        assert got[399].filter_cutoff_hz == 2.0
        assert got[250].upstroke_filtered_a < 0.6          # 20 Hz: at 1.5 by then
        assert proc.alive()
    finally:
        probe.close()


# ------------------------------------------------------------------------------ sim
def test_sim_joint_damping_is_tunable_and_structure_is_read_only(start_node, domain_id):
    from diagnostic_msgs.msg import DiagnosticArray

    proc = start_node('batwing_sim', 'sim_node', params={'diagnostics_period_s': 0.2})
    probe = Probe(domain_id, {'/diagnostics': (DiagnosticArray, 10)})
    try:
        def damping() -> str | None:
            for _, arr in reversed(probe.messages('/diagnostics')):
                for st in arr.status:
                    for kv in st.values:
                        if kv.key == 'joint_damping_n_m_s':
                            return kv.value
            return None
        wait_until(lambda: damping() == '0.002', 60.0, what='sim diagnostics')
        (ok,) = probe.set('sim_node', joint_damping_n_m_s=0.01)
        assert ok.successful, ok.reason
        wait_until(lambda: damping() == '0.01', 10.0, what='the new damping in the twin')
        (whole,) = probe.set('sim_node', joint_damping_n_m_s=0)     # an int, as `ros2 param set`
        assert whole.successful, whole.reason
        wait_until(lambda: damping() == '0.0', 10.0, what='no damping')
        (back,) = probe.set('sim_node', joint_damping_n_m_s=-1.0)   # the file's value
        assert back.successful, back.reason
        wait_until(lambda: damping() == '0.002', 10.0, what='the file\'s damping again')
        (bad,) = probe.set('sim_node', joint_damping_n_m_s=50.0)
        assert _refused(bad, '50.0', '10.0'), bad
        (ro,) = probe.set('sim_node', publish_rate_hz=1000.0)
        assert _refused(ro, 'read-only'), ro
        assert probe.get('sim_node', 'joint_damping_n_m_s') == -1.0
        assert proc.alive()
    finally:
        probe.close()


# ------------------------------------------------------------------------------ driver
def test_driver_lowpass_and_flap_limits_are_tunable_and_stamps_follow_the_node_clock(
        start_node, domain_id):
    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents

    proc = start_node('batwing_driver', 'driver_node', params={'sample_rate_hz': 500})
    samples = full(MOTOR_CURRENTS)
    probe = Probe(domain_id, {samples: (MotorCurrents, SAMPLES)})
    probe.subscribe_diagnostics(lambda name: name == 'batwing_driver: rig link')
    try:
        probe.wait_status(lambda s: s.link_state == s.LINK_UP, 120.0, 'driver link UP')
        wait_until(lambda: len(probe.messages(samples)) > 50, 10.0, what='samples')
        # the device time mapped onto the node clock: behind the probe's clock at arrival
        # by the transport only, never ahead (both on the host's ROS system time)
        for arrived, m in probe.messages(samples)[-50:]:
            stamp = stamp_s(m.header.stamp)
            assert -0.001 <= arrived - stamp < 2.0, (arrived, stamp)
        st = probe.latest()
        assert abs(time.time() - (stamp_s(st.header.stamp))) < 2.0

        (ok,) = probe.set('driver_node', lowpass_cutoff_hz=5.0)
        assert ok.successful, ok.reason
        n = len(probe.messages(samples))
        wait_until(lambda: any(m.filter_cutoff_hz == 5.0 for _, m in probe.messages(samples)[n:]),
                   5.0, what='samples filtered at the new cutoff')
        (bad,) = probe.set('driver_node', lowpass_cutoff_hz=300.0)
        assert _refused(bad, '300.0', 'Nyquist'), bad
        (ro,) = probe.set('driver_node', baud=115200)
        assert _refused(ro, 'read-only'), ro

        (lower,) = probe.set('driver_node', max_frequency_hz=3.0)
        assert lower.successful, lower.reason
        probe.wait_diag(lambda d: float(d.get('max_frequency_hz', 0)) == 3.0 and
                        float(d.get('lowpass_cutoff_hz', 0)) == 5.0, 5.0, 'the limits in force')
        rejected = probe.latest().rejected_commands
        probe.command(True, 4.0, 1.0)
        probe.wait_status(lambda s: s.rejected_commands > rejected, 5.0, '4 Hz refused')
        assert probe.latest().commanded_frequency_hz == 0.0
        probe.command(True, 2.0, 1.0)
        probe.wait_status(lambda s: s.commanded_frequency_hz == 2.0, 5.0, '2 Hz accepted')
        (below,) = probe.set('driver_node', max_frequency_hz=1.0)
        assert _refused(below, 'below the commanded 2.0 Hz'), below
        above = limits.MAX_FREQUENCY_HZ + 1.0                  # the start-up value: the default
        (raised,) = probe.set('driver_node', max_frequency_hz=above)
        assert _refused(raised, str(above), f'start-up value {limits.MAX_FREQUENCY_HZ}'), raised
        (duty,) = probe.set('driver_node', max_duty=0.9)
        assert duty.successful, duty.reason
        assert probe.get('driver_node', 'max_frequency_hz') == 3.0
        probe.command(False, 0.0, 0.0)
        probe.wait_status(lambda s: not s.motors_enabled, 5.0, 'motors stopped')
        assert proc.alive()
    finally:
        probe.close()


# ------------------------------------------------------------------------------ profile
def test_flap_profile_runs_on_its_node_clock(start_node, domain_id):
    """With use_sim_time the profile's 5 s step comes 5 s of /clock after the first one,
    however fast /clock runs (here twice real time); on the monotonic clock it came 5 wall
    seconds (10 s of /clock) later."""
    from batwing_common.qos import COMMANDS
    from batwing_msgs.msg import FlapCommand
    from rosgraph_msgs.msg import Clock

    proc = start_node('batwing_bringup', 'flap_profile', params={
        'use_sim_time': True, 't_s': [0.0, 5.0], 'frequency_hz': [1.0, 2.0],
        'ramp_s': [0.0, 0.0], 'wait_for_nodes': [''], 'wait_for_rig_link': False,
        'resend_period_s': 0.0, 'period_s': 0.02})
    probe = Probe(domain_id, {full(FLAP_COMMAND): (FlapCommand, COMMANDS)})
    pub = probe.node.create_publisher(Clock, '/clock', 10)
    stop = threading.Event()

    def run_clock() -> None:
        t_ns = 100 * 1_000_000_000
        msg = Clock()
        while not stop.is_set():
            msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
            pub.publish(msg)
            t_ns += 20_000_000          # 20 ms of /clock every 10 ms
            stop.wait(0.01)
    try:
        wait_until(lambda: pub.get_subscription_count() >= 1, 30.0, what='flap_profile')
        clock = threading.Thread(target=run_clock, daemon=True)
        clock.start()

        def stamps() -> dict[float, float]:
            return {m.frequency_hz: stamp_s(m.header.stamp)
                    for _, m in probe.messages(full(FLAP_COMMAND))}
        wait_until(lambda: 2.0 in stamps(), 30.0, what='the second step')
        s = stamps()
        assert s[1.0] >= 100.0
        # one timer period and /clock step late at most, plus 1 s of scheduling slack
        assert 5.0 - 0.03 <= s[2.0] - s[1.0] <= 5.0 + 2.0, s
        assert proc.alive()
    finally:
        stop.set()
        probe.close()


# ------------------------------------------------------------------------------ batwing-param
def test_batwing_param_describes_gets_and_sets_like_ros2_param(start_node, node_env):
    import subprocess

    from batwing_testing import executable

    proc = start_node('batwing_sim', 'sim_node')

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(executable('batwing_bringup', 'batwing-param')), *args],
                              env=node_env, capture_output=True, text=True, timeout=60)
    wait_until(lambda: run('get', 'sim_node', 'dt_s').returncode == 0, 60.0,
               what='sim_node answering batwing-param')
    out = run('describe', 'sim_node', 'joint_damping_n_m_s')
    assert out.returncode == 0, out.stderr
    assert 'Range: [-1.0, 10.0]' in out.stdout and 'Read only: false' in out.stdout
    assert 'Read only: true' in run('describe', 'sim_node', 'publish_rate_hz').stdout
    assert 'joint_damping_n_m_s' in run('list', 'sim_node').stdout.split()
    ok = run('set', 'sim_node', 'joint_damping_n_m_s', '0.004')
    assert ok.returncode == 0, ok.stderr
    assert run('get', 'sim_node', 'joint_damping_n_m_s').stdout.strip() == '0.004'
    bad = run('set', 'sim_node', 'joint_damping_n_m_s', '50')
    assert bad.returncode == 1 and 'refused' in bad.stderr and '50' in bad.stderr, bad
    ro = run('set', 'sim_node', 'publish_rate_hz', '100.0')
    assert ro.returncode == 1 and 'read-only' in ro.stderr, ro
    assert run('get', 'sim_node', 'no_such_parameter').returncode == 2
    gone = run('--timeout', '0.5', 'get', 'no_such_node', 'x')
    assert gone.returncode == 2 and "'no_such_node' not found" in gone.stderr, gone
    assert proc.alive()
