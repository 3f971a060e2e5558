"""driver_node as a managed (lifecycle) node, driven by a real lifecycle client.

The installed driver_node (``autostart:=false``) on a hardware-free rig that resets when its
port is opened, as an Uno does (``batwing-fake-rig --reset-on-open``: the bootloader's 1.0 s,
the host's first bytes dropped, then the hello); the test's client calls the node's
lifecycle services (lifecycle_msgs ChangeState / GetState, what ``ros2 lifecycle set`` calls)
and checks each transition's effect on the port, the motors and the publishing:

| transition | port (rig's view) | motors | motor_currents | flap commands |
|---|---|---|---|---|
| (start)    | closed, no open   | off    | none           | refused       |
| configure  | opened once, hello on the first try (reset, bootloader) | off | none | refused |
| activate   | open              | off until commanded | published | accepted |
| deactivate | open              | ramped to 0 Hz, disarmed, latched | none | refused |
| activate   | open              | off, latched until /batwing/arm | published | after arm |
| cleanup    | closed            | off    | none           | refused       |
| configure  | opened again (one more reset) | off | none | refused |
| activate   | open              | off, still latched (armed when closed) | published | after arm |
| shutdown   | closed            | off    | none           | refused       |
"""

from __future__ import annotations

import tempfile
import threading
import time

import pytest

from batwing_testing import NodeProcess, hold, new_domain_id, ros_env, wait_until
from batwing_common.topics import NAMESPACE
from batwing_common.stamps import stamp_s
from batwing_common.link_state import LinkState

pytestmark = [pytest.mark.ros]

RATE_HZ = 200


class Client:
    """A lifecycle client and a watcher of the driver's topics (in-process rclpy)."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from lifecycle_msgs.srv import ChangeState, GetState
        from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus
        from std_srvs.srv import Trigger
        from batwing_common.qos import COMMANDS, SAMPLES, STATUS

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node('lifecycle_probe', namespace=NAMESPACE, context=self.ctx)
        self.change = self.node.create_client(ChangeState, 'driver_node/change_state')
        self.get = self.node.create_client(GetState, 'driver_node/get_state')
        self.arm = self.node.create_client(Trigger, 'arm')
        self._ChangeState, self._GetState, self._Trigger = ChangeState, GetState, Trigger
        self._FlapCommand = FlapCommand
        self.pub = self.node.create_publisher(FlapCommand, 'flap_command', COMMANDS)
        self.samples = 0
        self.stamps: list[float] = []       # header stamps [s] of every sample received
        self.status = None
        self.node.create_subscription(MotorCurrents, 'motor_currents', self._on_sample, SAMPLES)
        self.node.create_subscription(RigStatus, 'rig_status', self._on_status, STATUS)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_sample(self, msg: object) -> None:
        self.samples += 1
        self.stamps.append(stamp_s(msg.header.stamp))

    def _on_status(self, msg: object) -> None:
        self.status = msg

    def _call(self, client, request, timeout_s: float):
        assert client.wait_for_service(timeout_sec=20.0), f'{client.srv_name} missing'
        future = client.call_async(request)
        wait_until(future.done, timeout_s, what=f'{client.srv_name} reply')
        return future.result()

    def transition(self, label: str, timeout_s: float = 30.0) -> bool:
        req = self._ChangeState.Request()
        req.transition.label = label
        return self._call(self.change, req, timeout_s).success

    def state(self) -> str:
        return self._call(self.get, self._GetState.Request(), 10.0).current_state.label

    def call_arm(self):
        return self._call(self.arm, self._Trigger.Request(), 10.0)

    def command(self, enable: bool, frequency_hz: float, ramp_s: float) -> None:
        self.pub.publish(self._FlapCommand(enable=enable, frequency_hz=frequency_hz,
                                           ramp_s=ramp_s))

    def published_after(self, t_wall: float, seconds: float = 0.5) -> int:
        """Samples stamped (device time mapped to host time) after ``t_wall``, counted over
        ``seconds`` more: samples the driver published in that state (one delivered late
        from before it is not one)."""
        hold(seconds, 'a count over a window (what is measured, not a wait)')
        return sum(1 for t in list(self.stamps) if t > t_wall)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def managed(tmp_path):
    from batwing_driver.rig_process import RigProcess
    domain = new_domain_id()
    rig = RigProcess(['--rate', str(RATE_HZ), '--boot-on-connect', '--reset-on-open'],
                     directory=tempfile.mkdtemp(prefix='bw-rig-'), timeout_s=120.0)
    proc = NodeProcess('batwing_driver', 'driver_node', ros_env(domain), tmp_path,
                       params={'port': rig.port, 'sample_rate_hz': RATE_HZ,
                               'autostart': False, 'max_ramp_rate_hz_per_s': 4.0})
    client = Client(domain)
    try:
        yield rig, proc, client
    finally:
        client.close()
        if proc.alive():
            proc.stop()
        rig.stop()


def _fw(rig) -> dict:
    return rig.state()['firmware']


@pytest.mark.slow
def test_each_transition_on_a_board_that_resets_when_its_port_is_opened(managed):
    rig, proc, client = managed
    counters = lambda: rig.state()['counters']  # noqa: E731
    # start: unconfigured, the port never opened, nothing published, commands refused
    assert client.state() == 'unconfigured'
    wait_until(lambda: client.status is not None, 20.0, what='RigStatus while unconfigured')
    assert client.status.link_state == LinkState.DOWN and counters()['open_resets'] == 0
    assert client.samples == 0

    # configure: opened once, the board resets, the bootloader drops the first Identifies;
    # the hello comes on the first try (no reopen), the firmware named in the log
    t0 = time.monotonic()
    assert client.transition('configure')
    took = time.monotonic() - t0
    assert client.state() == 'inactive'
    c = counters()
    assert c['open_resets'] == 1 and c['bootloader_bytes'] > 0, c
    assert took >= 1.0, took                      # it did wait out the bootloader
    assert 'no hello' not in proc.output()
    proc.wait_for_output(r'configured: driver on .*firmware', 5.0)
    wait_until(lambda: client.status.link_state == LinkState.UP, 5.0, what='RigStatus LINK_UP')
    assert client.published_after(time.time()) == 0   # inactive: nothing published
    client.command(True, 2.0, 0.5)
    proc.wait_for_output('not active', 5.0)       # refused
    assert not _fw(rig)['enabled']

    # activate: samples published, a command arms the motors
    assert client.transition('activate') and client.state() == 'active'
    wait_until(lambda: client.samples > 0, 5.0, what='motor_currents once active')
    client.command(True, 2.0, 0.5)
    wait_until(lambda: _fw(rig)['enabled'] and _fw(rig)['frequency_setpoint_hz'] > 1.9, 5.0,
               what='the rig flapping at 2 Hz')

    # deactivate: ramped to a stop (2 Hz at 4 Hz/s: 0.5 s), disarmed, latched; quiet
    t0 = time.monotonic()
    assert client.transition('deactivate') and client.state() == 'inactive'
    assert time.monotonic() - t0 >= 0.4
    assert not _fw(rig)['enabled']
    t_inactive = time.time()
    proc.wait_for_output('ramped to a stop over 0.50 s', 5.0)
    assert client.published_after(t_inactive) == 0
    wait_until(lambda: client.status.stop_latched, 5.0, what='the stop latched')

    # activate again: published, latched until /batwing/arm
    assert client.transition('activate')
    client.command(True, 1.5, 0.5)
    proc.wait_for_output('stop latched', 5.0)
    assert not _fw(rig)['enabled']
    assert client.call_arm().success
    client.command(True, 1.5, 0.5)
    wait_until(lambda: _fw(rig)['enabled'], 5.0, what='armed after /batwing/arm')

    # cleanup from inactive: the port closed, motors off
    assert client.transition('deactivate') and client.transition('cleanup')
    assert client.state() == 'unconfigured' and not _fw(rig)['enabled']
    wait_until(lambda: client.status.link_state == LinkState.DOWN, 5.0, what='RigStatus LINK_DOWN')
    assert client.published_after(time.time()) == 0

    # configure again: one more reset-on-open, up on the first try again
    assert client.transition('configure')
    assert counters()['open_resets'] == 2

    # the stop latch outlives the configuration: the motors were armed when cleanup closed
    # the link, so the new configuration comes up latched and a resent enabling command
    # stays refused until /batwing/arm (no lifecycle cycle restarts the motors by itself)
    assert client.transition('activate')
    wait_until(lambda: client.status.stop_latched, 5.0, what='latched after re-configure')
    refused = proc.output().count('flap command rejected')
    client.command(True, 1.5, 0.5)
    wait_until(lambda: proc.output().count('flap command rejected') > refused, 5.0,
               what='the enabling command refused')
    assert not _fw(rig)['enabled']
    assert client.transition('deactivate')

    # shutdown from inactive: closed, finalized
    assert client.transition('shutdown') and client.state() == 'finalized'
    assert not _fw(rig)['enabled']
    assert 'no hello' not in proc.output()


@pytest.mark.slow
def test_configure_fails_cleanly_on_a_silent_port_and_succeeds_later(managed, tmp_path):
    """A device that never says hello: configure FAILURE within configure_timeout_s, back
    to unconfigured with the port closed; once it talks, configure succeeds."""
    rig, proc, client = managed
    rig.command('silent')
    t0 = time.monotonic()
    assert not client.transition('configure')
    assert client.state() == 'unconfigured'
    assert time.monotonic() - t0 < 10.0 + 5.0      # configure_timeout_s (10 s) + slack
    proc.wait_for_output('configure failed: no hello', 5.0)
    rig.command('talk')
    assert client.transition('configure') and client.state() == 'inactive'
