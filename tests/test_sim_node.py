"""sim_node in-process over DDS: topics, names, rate, flap commands, use_sim_time, bad params.

Domain: the test's own (conftest.py's domain_id), discovery on localhost only.
"""

from __future__ import annotations

import time

from batwing_testing import Pacer, spun_graph, wait_until
import pytest
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, NAMESPACE, SIM_JOINT_STATES, \
    SIM_MOTOR_CURRENTS, SIM_WING_STATE, full
from batwing_common.stamps import stamp_ns, stamp_s

rclpy = pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros


def _wait(pred, timeout_s, what):
    wait_until(pred, timeout_s, interval_s=0.01, what=what)


@pytest.fixture()
def graph(domain_id):
    with spun_graph(domain_id) as (ctx, add):
        yield ctx, add


NS = NAMESPACE     # the namespace the launch file and batwing-run set (topics relative)


def _probe(ctx, add, name='sim_probe'):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents, WingState
    got = {'js': [], 'ws': [], 'mc': []}
    n = add(Node(name, context=ctx))
    n.create_subscription(JointState, full(SIM_JOINT_STATES),
                          lambda m: got['js'].append(m), SAMPLES)
    n.create_subscription(WingState, full(SIM_WING_STATE),
                          lambda m: got['ws'].append(m), SAMPLES)
    n.create_subscription(MotorCurrents, full(SIM_MOTOR_CURRENTS),
                          lambda m: got['mc'].append(m), SAMPLES)
    return n, got


def _t(stamp):
    return stamp_s(stamp)


@pytest.mark.slow
def test_topics_rate_names_and_flap_commands(graph):
    from rclpy.parameter import Parameter

    from batwing_common.qos import COMMANDS
    from batwing_msgs.msg import FlapCommand
    from batwing_sim.model import JOINT_NAMES
    from batwing_sim.node import SimNode
    ctx, add = graph
    probe, got = _probe(ctx, add)
    add(SimNode(context=ctx, namespace=NS,
                parameter_overrides=[Parameter('publish_rate_hz', value=200.0)]))
    _wait(lambda: len(got['js']) > 40 and len(got['mc']) > 40, 20.0, 'joint states')
    js = got['js'][-1]
    assert list(js.name) == list(JOINT_NAMES) and len(js.effort) == 4
    mc = got['mc'][-1]   # the source in its field, no frame: currents are not spatial
    assert (mc.source, mc.header.frame_id, js.header.frame_id) == ('twin', '', 'batwing_base')
    stamps = [_t(m.header.stamp) for m in got['js'][-30:]]
    periods = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(abs(d - 0.005) < 1e-6 for d in periods), periods
    seqs = [m.seq for m in got['mc'][-30:]]
    assert all(b == a + 1 for a, b in zip(seqs, seqs[1:]))
    pub = probe.create_publisher(FlapCommand, full(FLAP_COMMAND), COMMANDS)
    cmd = FlapCommand()
    cmd.enable, cmd.frequency_hz, cmd.ramp_s = True, 3.0, 0.5   # 6 Hz/s: the driver's rules
    _wait(lambda: pub.get_subscription_count() > 0, 10.0, 'command subscriber')
    pub.publish(cmd)
    _wait(lambda: got['ws'] and got['ws'][-1].frequency_hz == pytest.approx(3.0), 10.0,
          'frequency 3 Hz')
    n0 = len(got['ws'])
    _wait(lambda: len(got['ws']) > n0 + 80, 10.0, 'flapping samples')
    q1 = [m.q[0] for m in got['ws'][n0:]]
    assert max(q1) - min(q1) > 0.5                       # the shoulder sweeps
    assert all(m.constraint_residual < 1e-6 for m in got['ws'][n0:])
    cmd.enable, cmd.frequency_hz, cmd.ramp_s = False, 0.0, 0.1
    pub.publish(cmd)
    _wait(lambda: got['ws'][-1].frequency_hz == 0.0, 10.0, 'stopped')
    bad = FlapCommand()
    bad.enable, bad.frequency_hz, bad.ramp_s = True, float('nan'), 0.1
    pub.publish(bad)
    time_before = got['ws'][-1].header.stamp
    _wait(lambda: _t(got['ws'][-1].header.stamp) > _t(time_before) + 0.1, 10.0, 'still running')
    assert got['ws'][-1].frequency_hz == 0.0


@pytest.mark.slow
def test_paced_by_sim_time(graph):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from batwing_sim.node import SimNode
    ctx, add = graph
    probe, got = _probe(ctx, add, 'sim_probe_clock')
    clock_pub = probe.create_publisher(Clock, '/clock', 10)
    sim = add(SimNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter('publish_rate_hz', value=100.0), Parameter('use_sim_time', value=True),
        Parameter('drive', value='command')]))    # the schedule's pacing (no rig here)
    assert isinstance(sim, Node)
    _wait(lambda: clock_pub.get_subscription_count() > 0, 10.0, '/clock subscriber')
    t_ns = 100 * 10 ** 9
    m = Clock()
    m.clock.sec, m.clock.nanosec = divmod(t_ns, 10 ** 9)

    def on_sim_clock() -> bool:         # the node adopts the sim clock (it restarts there)
        clock_pub.publish(m)
        return sim.get_clock().now().nanoseconds == t_ns
    _wait(on_sim_clock, 10.0, 'the twin on the sim clock')
    got['js'].clear()
    start = t_ns
    pace = Pacer(100.0 / 3.0)           # 1 s of sim time in 10 ms steps, 3x slower than real
    for _ in range(100):
        t_ns += 10 ** 7
        m = Clock()
        m.clock.sec, m.clock.nanosec = divmod(t_ns, 10 ** 9)
        clock_pub.publish(m)
        pace.tick()
    _wait(lambda: got['js'] and _t(got['js'][-1].header.stamp) >= (t_ns - 10 ** 7) * 1e-9,
          10.0, 'samples up to the last sim time')
    stamps = [_t(x.header.stamp) for x in got['js']]
    inside = [s for s in stamps if start * 1e-9 < s <= t_ns * 1e-9]
    assert 95 <= len(inside) <= 101, len(inside)   # 100 Hz of sim time, not of wall time
    assert max(stamps) <= t_ns * 1e-9 + 1e-9       # never ahead of the sim clock


def test_bad_parameter_is_refused(graph):
    from rclpy.parameter import Parameter

    from batwing_common.params import ParameterError
    from batwing_sim.node import SimNode
    ctx, _ = graph
    with pytest.raises(ParameterError, match='publish_rate_hz'):
        SimNode(context=ctx, parameter_overrides=[Parameter('publish_rate_hz', value=-5.0)])
    with pytest.raises(ParameterError, match='params_file'):
        SimNode(context=ctx, parameter_overrides=[Parameter('params_file', value='/nope.yaml')])


def test_the_step_cannot_change_at_run_time(graph):
    """dt_s (and max_frequency_hz, which bounds it) are read-only: the range checked at
    start-up holds for the node's life."""
    from rclpy.parameter import Parameter

    from batwing_sim.node import SimNode
    ctx, add = graph
    sim = add(SimNode(context=ctx, namespace=NS))
    for name, value in (('dt_s', 0.05), ('max_frequency_hz', 50.0)):
        result = sim.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
    assert sim.get_parameter('dt_s').value == 0.0025


def test_the_rig_samples_come_from_the_namespaces_motor_currents(graph):
    """The measured drive's drained subscription (a node of its own) takes the rig's samples
    from motor_currents resolved in sim_node's namespace and remaps: /batwing/motor_currents
    in the graph, another name under ``-r motor_currents:=...``."""
    from rclpy.node import Node

    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents
    from batwing_sim.node import SimNode
    ctx, add = graph
    probe = add(Node('sim_rig_probe', context=ctx))
    sim = add(SimNode(context=ctx, namespace=NS))
    moved = add(SimNode(context=ctx, namespace='/other',
                        cli_args=['--ros-args', '-r', 'motor_currents:=/lab/rig']))
    pubs = {full(MOTOR_CURRENTS): probe.create_publisher(
        MotorCurrents, full(MOTOR_CURRENTS), SAMPLES),
        '/lab/rig': probe.create_publisher(MotorCurrents, '/lab/rig', SAMPLES)}
    _wait(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 10.0,
          'the drained subscriptions matched')
    msg = MotorCurrents(source=MotorCurrents.SOURCE_RIG)
    for _ in range(20):     # reliable, as recorded: every one of them
        pubs[full(MOTOR_CURRENTS)].publish(msg)
    _wait(lambda: sim.measured.n.samples_in == 20, 10.0, 'the rig samples drained')
    assert moved.measured.n.samples_in == 0
    pubs['/lab/rig'].publish(msg)
    _wait(lambda: moved.measured.n.samples_in == 1, 10.0, 'the remapped rig sample drained')
    assert sim.measured.n.samples_in == 20


@pytest.mark.slow
@pytest.mark.parametrize('lead_s', [0.0, 0.003])
def test_computed_ahead_a_sample_never_goes_out_before_its_time(graph, lead_s):
    # compute_lead_s: computed that long before its stamp, published at it; the DDS source
    # timestamp (taken at the publisher's write) is never before the stamp, and is not held
    # for the whole lead either (computed ahead, out at its time)
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import WingState
    from batwing_sim.node import SimNode
    ctx, add = graph
    probe = Node('lead_probe', context=ctx)     # not spun: the test takes the messages itself
    sub = probe.create_subscription(WingState, full(SIM_WING_STATE), lambda m: None,
                                    SAMPLES, raw=True)
    add(SimNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter('publish_rate_hz', value=200.0), Parameter('compute_lead_s', value=lead_s)]))
    from rclpy.serialization import deserialize_message
    early = []
    seen = []

    def take() -> bool:
        while True:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, True)
            if got is None:
                return len(seen) >= 200
            m = deserialize_message(got[0], WingState)
            stamp = stamp_ns(m.header.stamp)
            seen.append(got[1]['source_timestamp'] - stamp)
            if got[1]['source_timestamp'] < stamp:
                early.append(stamp - got[1]['source_timestamp'])
    try:
        _wait(take, 30.0, '200 wing states')
    finally:
        probe.destroy_node()
    assert early == [], f'{len(early)} of {len(seen)} published before their time'
    delays = sorted(seen)
    assert delays[len(delays) // 2] < 0.002e9     # at its time, not a lead late


@pytest.mark.slow
def test_without_rig_crank_angles_the_schedule_takes_over_and_hands_back(graph):
    """Measured drive: while a rig publisher is there the twin waits for its first sample;
    rig samples with a crank angle drive it (stamps and seqs of the rig); none for
    phase_timeout_s and the command schedule publishes on its own grid (one WARN, counted);
    angles again and the rig's crank drives it once more."""
    import math

    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents
    from batwing_sim.node import SimNode
    ctx, add = graph
    rig = add(Node('fake_rig_stream', context=ctx))
    pub = rig.create_publisher(MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
    _, got = _probe(ctx, add)
    sim = add(SimNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter('publish_rate_hz', value=200.0), Parameter('phase_timeout_s', value=0.3)]))
    _wait(lambda: pub.get_subscription_count() >= 1, 10.0, 'the twin subscribed the rig')
    sent: set[tuple[int, int]] = set()
    t0 = time.time_ns()

    def stream(first_seq: int, n: int, phase: float = 0.0) -> None:
        pace = Pacer(200.0)                    # the rig's sample rate
        for k in range(first_seq, first_seq + n):
            m = MotorCurrents(source=MotorCurrents.SOURCE_RIG, seq=k)
            ns = t0 + k * 5_000_000            # 200 Hz of rig time
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            m.device_time_s = k * 0.005
            m.flap_phase_rad = (phase + 2 * math.pi * 2.0 * k * 0.005) % (2 * math.pi)
            pub.publish(m)
            sent.add((k, ns))
            pace.tick()

    def paired() -> int:
        return sum((m.seq, stamp_ns(m.header.stamp)) in sent
                   for m in list(got['mc']))
    stream(0, 100)
    _wait(lambda: paired() == 100, 10.0, 'one twin sample per rig sample')
    assert sim.measured.n.samples_out == 100 and sim.drive.fallbacks == 0
    # a rig publisher was there from the start: the schedule waited for its first sample
    assert len(got['mc']) == 100
    before = len(got['mc'])
    _wait(lambda: sim.drive.fallbacks == 1, 5.0, 'the fallback to the schedule')
    _wait(lambda: len(got['mc']) > before + 20, 5.0, 'the schedule publishing again')
    assert paired() == 100     # those are the schedule's (own stamps)
    stream(400, 60)            # 1.5 s of rig time later: the measured wing restarts from rest
    _wait(lambda: paired() == 160, 10.0, 'the rig driving again')
    assert sim.measured.n.restarts == 1 and sim.drive.fallbacks == 1
    assert 'restarted from rest' in sim.measured.last_event


@pytest.mark.slow
def test_the_timing_trace_holds_one_ordered_row_per_measured_sample(graph, tmp_path, capfd):
    """timing_trace_path (batwing_sim.timing_trace): at close, one row per twin sample the rig
    drove, in the order arrival <= taken <= stepped < out, with the thread's CPU and its step's
    part of it; said in one line."""
    import math

    import numpy as np
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents
    from batwing_sim.node import SimNode
    from batwing_sim.timing_trace import summarize
    ctx, add = graph
    rig = add(Node('fake_rig_stream', context=ctx))
    pub = rig.create_publisher(MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
    path = tmp_path / 'twin_trace.npy'
    sim = add(SimNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter('publish_rate_hz', value=200.0),
        Parameter('timing_trace_path', value=str(path))]))
    _wait(lambda: pub.get_subscription_count() >= 1, 10.0, 'the twin subscribed the rig')
    t0 = time.time_ns()
    pace = Pacer(200.0)
    for k in range(300):
        m = MotorCurrents(source=MotorCurrents.SOURCE_RIG, seq=k, device_time_s=k * 0.005)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t0 + k * 5_000_000, 1_000_000_000)
        m.flap_phase_rad = (2 * math.pi * 2.0 * k * 0.005) % (2 * math.pi)
        pub.publish(m)
        pace.tick()
    _wait(lambda: sim.measured.n.samples_out == 300, 10.0, 'a twin sample per rig sample')
    sim.close()
    rows = np.load(path)
    assert rows.shape == (300, 6)
    received, taken, stepped, out, cpu, step_cpu = rows.T
    assert (received <= taken).all() and (taken <= stepped).all() and (stepped < out).all()
    assert (0 < step_cpu).all() and (step_cpu < cpu).all()
    assert (out - received).max() < 1e9          # each a sample's own time, not the run's
    assert summarize(rows, skip_s=0.0)['samples'] == 300
    assert f'timing trace of 300 samples written to {path}' in capfd.readouterr().err


def test_a_damping_the_twin_cannot_integrate_is_refused(graph):
    """joint_damping_n_m_s within its declared range but above what RK4 at dt_s integrates
    (max_stable_damping_n_m_s: 0.22 N m s/rad at 2.5 ms) is refused at start-up and at run
    time, with the reason; a value below it is taken."""
    from rclpy.parameter import Parameter

    from batwing_common.params import ParameterError
    from batwing_sim.node import SimNode
    ctx, add = graph
    with pytest.raises(ParameterError, match='integrates stably'):
        SimNode(context=ctx, namespace=NS,
                parameter_overrides=[Parameter('joint_damping_n_m_s', value=1.0)])
    sim = add(SimNode(context=ctx, namespace=NS))
    result = sim.set_parameters([Parameter('joint_damping_n_m_s', value=1.0)])[0]
    assert not result.successful and 'integrates stably' in result.reason
    assert sim.params.c_v_n_m_s == 0.002
    assert sim.set_parameters([Parameter('joint_damping_n_m_s', value=0.1)])[0].successful
    assert sim.params.c_v_n_m_s == 0.1 and sim.measured.params.c_v_n_m_s == 0.1


def test_a_work_thread_that_dies_is_an_error_and_the_node_exits_non_zero(graph):
    """The rule for every node's work thread: one that ends unexpectedly gives ERROR on
    /diagnostics with the real cause, and the node's exit status (run_node returns
    exit_code) is non-zero. Here the measured drive's thread meets an exception its engine
    never raises (injected), on the first rig sample."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from batwing_common.node_main import EXIT_WORKER_DIED
    from batwing_common.qos import SAMPLES
    from batwing_msgs.msg import MotorCurrents
    from batwing_sim.node import SimNode
    ctx, add = graph
    rig = add(Node('dying_rig_stream', context=ctx))
    pub = rig.create_publisher(MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
    errors = []
    rig.create_subscription(DiagnosticArray, '/diagnostics', lambda m: errors.extend(
        s.message for s in m.status if s.name.startswith('sim_node') and s.level == b'\x02'),
        10)
    sim = add(SimNode(context=ctx, namespace=NS))

    def broken(_rs, follow=True):
        raise RuntimeError('injected: the engine failed')
    sim.measured.step = broken
    _wait(lambda: pub.get_subscription_count() >= 1, 10.0, 'the twin subscribed the rig')
    m = MotorCurrents(source=MotorCurrents.SOURCE_RIG, seq=1, flap_phase_rad=0.5)
    pub.publish(m)
    _wait(lambda: sim.exit_code == EXIT_WORKER_DIED, 10.0, 'the node failing')
    assert 'rig-drive thread stopped' in sim.last_error and 'injected' in sim.last_error
    assert not ctx.ok()          # shut down: run_node returns exit_code


@pytest.mark.slow
def test_on_the_command_schedule_the_diagnostics_say_which_orbit_the_twin_is_on(graph):
    """3.5 Hz at the default c_v has two settled orbits (MODEL.md): sim_node's twin, started
    from rest on its command schedule with a 0.6 s ramp, says which it is on (the same as
    the model run offline from rest with that command: a ramped start need not reach the
    orbit a step start reaches, marked (rest)), and forgets it when the flap stops (#26 §4)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from batwing_common.qos import COMMANDS
    from batwing_msgs.msg import FlapCommand
    from batwing_sim.node import SimNode
    from batwing_sim.orbit_follow import CommandWatch
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    params = load_params()
    offline, watch = Twin(params, dt_s=0.0025), CommandWatch(params, 0.0025, background=False)
    offline.command(True, 3.5, 0.6, 0.0)
    for k in range(1, 500 * 12):
        watch.observe(offline, k / 500, offline.advance_to(k / 500))
    expected = watch.state.labels[watch.state.twin_orbit]
    ctx, add = graph
    probe = add(Node('orbit_probe', context=ctx))
    diag: dict[str, str] = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name == 'sim_node: twin':
                diag.clear()
                diag.update({kv.key: kv.value for kv in st.values})
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    add(SimNode(context=ctx, namespace=NS,
                parameter_overrides=[Parameter('drive', value='command'),
                                     Parameter('diagnostics_period_s', value=0.2)]))
    pub = probe.create_publisher(FlapCommand, full(FLAP_COMMAND), COMMANDS)
    _wait(lambda: pub.get_subscription_count() > 0, 10.0, 'command subscriber')
    _wait(lambda: diag.get('orbit_twin') == 'unknown', 10.0, 'no orbit while at rest')
    cmd = FlapCommand()
    cmd.enable, cmd.frequency_hz, cmd.ramp_s = True, 3.5, 0.6
    pub.publish(cmd)
    try:
        _wait(lambda: diag.get('orbit_follow_orbits') == '2' and
              diag.get('orbit_twin') == expected and
              float(diag.get('orbit_twin_distance_rad', 'nan')) < 1e-3, 30.0,
              f'the twin on orbit {expected} of two, said in /diagnostics')
    except TimeoutError as exc:
        raise AssertionError(f'{exc}: {diag}') from None
    assert diag['orbit_follow_table_hz'] == '3.500' and diag['orbit_moves'] == '0'
    cmd.enable, cmd.frequency_hz, cmd.ramp_s = False, 0.0, 0.6
    pub.publish(cmd)
    _wait(lambda: diag.get('orbit_twin') == 'unknown' and diag.get('orbit_follow_orbits') == '0',
          10.0, 'the orbit forgotten once the flap stopped')
