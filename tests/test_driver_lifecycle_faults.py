"""driver_node's fault path (#27 §1): a fault in each configured state goes through
ErrorProcessing with the motors off; and configure against the real firmware (simavr) on a
board that resets when its port is opened.

The node is built in this process (on a context of the test's own, spun in a thread) on a
hardware-free rig the test starts, so that its serial reader can meet an exception its code
never raises (injected, as tests/test_worker_death.py does); the test drives the transitions
through the node's lifecycle services, as ``ros2 lifecycle set`` does, and reads the motors
from the rig's side of the link:

| fault while | path | after |
|---|---|---|
| inactive | cleanup -> ERROR -> ErrorProcessing | unconfigured, port closed, motors off |
| active, flapping | deactivate -> ERROR -> ErrorProcessing | the same |
| then configure, activate | | the stop latched: a flap command needs /batwing/arm |
"""

from __future__ import annotations

import tempfile
import threading

import pytest

from batwing_common.topics import NAMESPACE
from batwing_testing import assert_throughout, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE_HZ = 200


class InProcess:
    """driver_node in this process (autostart off) with a lifecycle client on another
    context: the transitions go over the services, the executor runs the node's timers."""

    def __init__(self, domain_id: int, port: str, rate_hz: int = RATE_HZ) -> None:
        import rclpy
        from lifecycle_msgs.srv import ChangeState, GetState
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from std_srvs.srv import Trigger

        from batwing_driver.node import DriverNode
        self.ctx, self.cctx = rclpy.context.Context(), rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        rclpy.init(context=self.cctx, domain_id=domain_id)
        self.node = DriverNode(context=self.ctx, namespace=NAMESPACE, parameter_overrides=[
            Parameter('port', value=port), Parameter('sample_rate_hz', value=rate_hz),
            Parameter('autostart', value=False)])
        self.client = rclpy.create_node('fault_probe', namespace=NAMESPACE, context=self.cctx)
        self.change = self.client.create_client(ChangeState, 'driver_node/change_state')
        self.get = self.client.create_client(GetState, 'driver_node/get_state')
        self.arm = self.client.create_client(Trigger, 'arm')
        from batwing_msgs.msg import FlapCommand

        from batwing_common.qos import COMMANDS
        self._FlapCommand = FlapCommand
        self.pub = self.client.create_publisher(FlapCommand, 'flap_command', COMMANDS)
        self._ChangeState, self._GetState, self._Trigger = ChangeState, GetState, Trigger
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.cex = SingleThreadedExecutor(context=self.cctx)
        self.ex.add_node(self.node)
        self.cex.add_node(self.client)
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._spin, args=(e, c), daemon=True)
                         for e, c in ((self.ex, self.ctx), (self.cex, self.cctx))]
        for th in self._threads:
            th.start()

    def _spin(self, executor, ctx) -> None:
        while not self._stop.is_set() and ctx.ok():
            executor.spin_once(timeout_sec=0.01)

    def _call(self, client, request, timeout_s: float = 30.0):
        assert client.wait_for_service(timeout_sec=20.0), f'{client.srv_name} missing'
        future = client.call_async(request)
        wait_until(future.done, timeout_s, what=f'{client.srv_name} reply')
        return future.result()

    def transition(self, label: str) -> bool:
        req = self._ChangeState.Request()
        req.transition.label = label
        return self._call(self.change, req).success

    def state(self) -> str:
        return self._call(self.get, self._GetState.Request(), 10.0).current_state.label

    def call_arm(self):
        return self._call(self.arm, self._Trigger.Request(), 10.0)

    def command(self, enable: bool, frequency_hz: float, ramp_s: float) -> None:
        wait_until(lambda: self.pub.get_subscription_count() > 0, 20.0,
                   what='driver_node subscribed to flap_command')
        self.pub.publish(self._FlapCommand(enable=enable, frequency_hz=frequency_hz,
                                           ramp_s=ramp_s))

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(2.0)
        self.node.close()
        self.node.destroy_node()
        self.client.destroy_node()
        self.ctx.try_shutdown()
        self.cctx.try_shutdown()


@pytest.fixture
def driver(domain_id):
    from batwing_driver.rig_process import RigProcess
    rig = RigProcess(['--rate', str(RATE_HZ), '--boot-on-connect'],
                     directory=tempfile.mkdtemp(prefix='bw-rig-'), timeout_s=120.0)
    d = InProcess(domain_id, rig.port)
    try:
        yield d, rig
    finally:
        d.close()
        rig.stop()


def _inject_reader_fault(node) -> None:
    """The reader thread meets an exception its code never raises: a link FAULT event."""
    def broken_step():
        raise RuntimeError('injected: the reader failed')
    node.link._step = broken_step


def _enabled(rig) -> bool:
    return bool(rig.state()['firmware']['enabled'])


def _commanded_flap(d, rig) -> None:
    d.command(True, 2.0, 0.5)
    wait_until(lambda: _enabled(rig), 10.0, what='the rig flapping')


@pytest.mark.parametrize('where', ['inactive', 'active'])
def test_a_fault_in_each_configured_state_goes_through_error_processing_motors_off(driver,
                                                                                   where):
    d, rig = driver
    assert d.transition('configure') and d.state() == 'inactive'
    if where == 'active':
        assert d.transition('activate') and d.state() == 'active'
        _commanded_flap(d, rig)
    link = d.node.link
    _inject_reader_fault(d.node)
    wait_until(lambda: d.state() == 'unconfigured', 20.0, what='ErrorProcessing -> unconfigured')
    assert d.node.link is None and not link.is_up()        # the port closed
    assert 'fault (' in d.node._last_error and 'injected: the reader failed' in \
        d.node._last_error, d.node._last_error
    # the motors: off at once (SetEnable 0 before the close), never back by themselves
    wait_until(lambda: not _enabled(rig), 2.0, what='the motors off')
    assert_throughout(lambda: not _enabled(rig), 0.5, 'the motors stay off')
    # configure and activate again: the fault's stop is carried, a command needs /batwing/arm
    assert d.transition('configure') and d.transition('activate')
    snap = d.node.sup.snapshot()
    assert snap.latched and snap.latch_reason, snap     # a fault, or armed when it closed
    d.command(True, 2.0, 0.5)
    assert_throughout(lambda: not _enabled(rig), 0.5, 'a latched stop keeps the motors off')
    assert d.call_arm().success
    _commanded_flap(d, rig)


def test_configure_comes_up_first_try_on_the_real_firmware_that_resets_on_open(domain_id):
    """The Uno's DTR reset on open, emulated in simavr (``--backend simavr --reset-on-open``):
    the firmware image itself reboots when the driver opens the port, its bootloader swallows
    the first bytes for 1 s, and configure still comes up on its first try (board_boot_s);
    the board was reset once, by that open; the motors run only after activate and a
    command, and deactivate stops them."""
    from batwing_driver.rig_process import RigProcess
    rig = RigProcess(['--backend', 'simavr', '--reset-on-open'],
                     directory=tempfile.mkdtemp(prefix='bw-rig-'), timeout_s=180.0)
    d = None
    try:
        assert rig.state()['counters']['open_resets'] == 0
        d = InProcess(domain_id, rig.port, rate_hz=500)
        assert d.transition('configure'), d.node._last_error
        assert d.state() == 'inactive'
        st = rig.state()
        assert st['counters']['open_resets'] == 1, st['counters']   # one open, one reset
        assert not st['driving']
        assert d.transition('activate')
        d.command(True, 2.0, 0.5)
        wait_until(lambda: rig.state()['driving'], 20.0, what='the firmware driving the motors')
        assert d.transition('deactivate')
        wait_until(lambda: not rig.state()['driving'], 10.0, what='the motors stopped')
    finally:
        if d is not None:
            d.close()
        rig.stop()
