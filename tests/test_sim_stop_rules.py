"""sim_node in-process over DDS (issue #24): the twin refuses what the rig refuses (the
driver's rules, batwing_common.flap_rules), a malformed stop stops it, and it follows the rig's
stop latch (RigStatus.stop_latched on rig_status, transient local).

The test publishes the RigStatus a driver would and watches /batwing/sim/wing_state (the twin's
commanded frequency) and the node's own counters. Domain: the test's own (conftest.py).
"""

from __future__ import annotations

import math
import os
import threading

import pytest

from batwing_testing import wait_until
from batwing_common.topics import NAMESPACE

rclpy = pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

NS = NAMESPACE


@pytest.fixture()
def twin(domain_id):
    """A SimNode at 200 Hz on its flap schedule and a probe node (publishers of flap_command
    and rig_status, a wing_state subscriber), spun in a thread."""
    yield from _twin(domain_id, 'command')


@pytest.fixture()
def measured(domain_id):
    """The same on the measured drive (the default), no rig publishing: its rig-drive thread,
    not the executor, takes rig_status."""
    yield from _twin(domain_id, 'measured')


def _twin(domain_id, drive):
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from batwing_common.qos import COMMANDS, SAMPLES, STATUS
    from batwing_msgs.msg import FlapCommand, RigStatus, WingState
    from batwing_sim.node import SimNode
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    ex = SingleThreadedExecutor(context=ctx)
    probe = Node('sim_stop_rules_probe', context=ctx)
    states: list = []
    probe.create_subscription(WingState, f'{NS}/sim/wing_state', states.append, SAMPLES)
    cmd_pub = probe.create_publisher(FlapCommand, f'{NS}/flap_command', COMMANDS)
    status_pub = probe.create_publisher(RigStatus, f'{NS}/rig_status', STATUS)
    from batwing_sim.node_params import SPECS
    names = {s.name for s in SPECS}
    params = [Parameter('publish_rate_hz', value=200.0)]
    if 'drive' in names:            # command: the flap schedule drives the twin
        params.append(Parameter('drive', value=drive))
    if 'follow_rig_phase' in names:
        params.append(Parameter('follow_rig_phase', value=False))
    sim = SimNode(context=ctx, namespace=NS, parameter_overrides=params)
    for n in (probe, sim):
        ex.add_node(n)
    stop = threading.Event()

    def spin():
        while not stop.is_set() and ctx.ok():
            ex.spin_once(timeout_sec=0.01)
    th = threading.Thread(target=spin, daemon=True)
    th.start()

    class Twin:
        node = sim

        def command(self, enable: bool, f: float, ramp: float) -> None:
            wait_until(lambda: cmd_pub.get_subscription_count() > 0, 10.0,
                       what='sim_node subscribed to flap_command')
            cmd_pub.publish(FlapCommand(enable=enable, frequency_hz=f, ramp_s=ramp))

        def rig_latched(self, latched: bool, why: str = '') -> None:
            wait_until(lambda: status_pub.get_subscription_count() > 0, 10.0,
                       what='sim_node subscribed to rig_status')
            status_pub.publish(RigStatus(link_state=RigStatus.LINK_UP, stop_latched=latched,
                                         last_error=why))

        def frequency(self) -> float | None:
            return states[-1].frequency_hz if states else None

        def samples(self) -> int:
            return len(states)

        def wait_frequency(self, pred, what: str, timeout_s: float = 10.0) -> None:
            wait_until(lambda: self.frequency() is not None and pred(self.frequency()),
                       timeout_s, interval_s=0.01, what=what)

        def wait_refused(self, n_before: int, what: str) -> str:
            wait_until(lambda: sim.rejected > n_before, 5.0, interval_s=0.01, what=what)
            return sim.last_error

        def hold_stopped(self, samples: int = 40) -> None:
            """The next ``samples`` wing states all at 0 Hz (a bound of samples, not time)."""
            n = len(states)
            wait_until(lambda: len(states) >= n + samples, 10.0, what=f'{samples} samples')
            assert all(m.frequency_hz == 0.0 for m in states[n:n + samples])

    try:
        yield Twin()
    finally:
        stop.set()
        th.join(2.0)
        sim.close()
        for n in (sim, probe):
            n.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('ramp_s, words', [
    (0.0, 'max_ramp_rate_hz_per_s'),       # a step from rest
    (100.0, 'longest ramp'),
    (5e-324, 'resolution'),                # the twin diverged on it
])
def test_the_twin_refuses_the_commands_the_driver_refuses(twin, ramp_s, words):
    twin.wait_frequency(lambda f: f == 0.0, 'the twin publishing, at rest')
    n = twin.node.rejected
    twin.command(True, 3.5, ramp_s)
    assert words in twin.wait_refused(n, f'the ramp of {ramp_s} s refused')
    twin.hold_stopped()
    assert twin.node.commands == 0


@pytest.mark.slow
def test_a_malformed_stop_stops_the_twin(twin):
    twin.command(True, 3.0, 0.5)
    twin.wait_frequency(lambda f: f == pytest.approx(3.0), 'flapping at 3 Hz')
    twin.command(False, math.nan, math.nan)
    twin.wait_frequency(lambda f: f == 0.0, 'the malformed stop stopping the twin at once')
    assert 'ignored' in twin.node.last_error and 'ramp_s nan' in twin.node.last_error
    assert twin.node.rejected == 0


@pytest.mark.slow
def test_the_twin_follows_the_rigs_stop_latch(twin):
    twin.command(True, 3.0, 0.5)
    twin.wait_frequency(lambda f: f == pytest.approx(3.0), 'flapping at 3 Hz')
    twin.rig_latched(True, 'motors stopped: link lost (UP -> TIMEOUT)')
    twin.wait_frequency(lambda f: f == 0.0, 'the twin stopped at once by the latch', 5.0)
    n = twin.node.rejected
    twin.command(True, 3.0, 0.5)                       # the profile's resend
    assert 'latched' in twin.wait_refused(n, 'the resend refused while latched')
    twin.hold_stopped()
    twin.rig_latched(False)                            # /batwing/arm: nothing restarts
    wait_until(lambda: not twin.node.gate.latched, 5.0, what='the latch cleared in the twin')
    twin.hold_stopped()
    twin.command(True, 3.0, 0.5)
    twin.wait_frequency(lambda f: f == pytest.approx(3.0), 'flapping again on a new command')


def test_the_measured_drive_takes_the_rigs_stop_latch_in_its_rig_drive_thread(measured):
    """In measured drive the latch reaches the gate through the rig-drive thread's wait set
    (an executor wake-up per rig_status took the GIL from that thread, issue #21): set and
    cleared, with the cause; the executor has no rig_status subscription of its own."""
    sim = measured.node
    assert not [s for s in sim.subscriptions if s.topic_name == f'{NS}/rig_status']
    measured.rig_latched(True, 'motors stopped: link lost (UP -> TIMEOUT)')
    wait_until(lambda: sim.gate.latched, 5.0, what='the latch set in the twin')
    assert 'link lost' in sim.last_error
    measured.rig_latched(False)
    wait_until(lambda: not sim.gate.latched, 5.0, what='the latch cleared in the twin')


def test_the_twin_takes_the_drivers_limits_by_default():
    from batwing_common.flap_rules import DEFAULT_MAX_RAMP_RATE_HZ_PER_S
    from batwing_driver.config import PARAMS as DRIVER
    from batwing_sim.node_params import SPECS as SIM
    for name in ('max_frequency_hz', 'max_ramp_rate_hz_per_s'):
        drv = next(s for s in DRIVER if s.name == name)
        sim = next(s for s in SIM if s.name == name)
        assert drv.default == sim.default, name
    assert next(s for s in SIM if s.name == 'max_ramp_rate_hz_per_s').default == \
        DEFAULT_MAX_RAMP_RATE_HZ_PER_S
