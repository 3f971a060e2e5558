"""Every logging call site of driver_node, reached once by a real process (issue #24 §2;
tests/log_sites.py), the supervisor's lines (its ``_log``) and the link's events
(``_on_link_event``) included.

Two managed drivers (autostart false: the test drives their lifecycle), each printing its log
lines with their call sites (:func:`log_sites.site_env`):

- *lifecycle*, on a hardware-free rig started by the test (its pty as ``port``): a command
  while unconfigured, configure (max_frequency_hz above the firmware's, the tty workers
  raised), activate, a retune, an accepted and a refused command, the rig frozen (SIGSTOP)
  past silence_timeout_s and thawed, deactivate, cleanup, configure and activate again, a
  fault of the serial reader (injected: its step raises once), shutdown;
- *configure failures*, privileges dropped (the tty workers are refused), its own
  hardware-free rig: the rig's executable missing (a RigControlError: a bad ``port``,
  injected), configure raising (injected), and a board whose bootloader outlasts
  configure_timeout_s (no hello in time).
"""

from __future__ import annotations

import signal
import tempfile

import log_sites
import pytest

from batwing_common import limits
from batwing_testing import NAMESPACE, GraphProbe, hold, ros_env, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]   # two node processes (~14 s)

DRIVER = 'batwing_driver/batwing_driver/node.py'
#: the modules whose every site this file reaches (tests/test_log_sites.py checks it)
COVERS = (DRIVER,)
ELSEWHERE: dict = {}
RATE_HZ = 200

#: the serial reader's step raises once, when the flag file exists (a bug of the reader: the
#: link's FAULT, driver_node's ErrorProcessing)
_READER_FAULT = '''
import os
from batwing_driver import link
FLAG = os.environ['BATWING_TEST_FAULT_FLAG']
_step = link.SerialLink._step
def _faulty_step(self):
    if os.path.exists(FLAG):
        os.unlink(FLAG)
        raise RuntimeError('injected: a reader step failed')
    return _step(self)
link.SerialLink._step = _faulty_step
'''

#: the hardware-free rig's executable: missing at the first configure, a bug at the second
_RIG_COMMAND_FAULTS = '''
from batwing_driver import rig_process
_command = rig_process.fake_rig_command
_calls = []
def fake_rig_command():
    _calls.append(1)
    if len(_calls) == 1:
        raise rig_process.RigControlError('injected: batwing-fake-rig is not installed')
    if len(_calls) == 2:
        raise RuntimeError('injected: a bug while starting the rig')
    return _command()
rig_process.fake_rig_command = fake_rig_command
'''


class Lifecycle(GraphProbe):
    """GraphProbe with driver_node's lifecycle and parameter services."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, 'driver_log_sites_probe')
        self.spin_in_thread()

    def _call(self, srv: type, name: str, request: object, timeout_s: float = 30.0):
        client = self.node.create_client(srv, f'{NAMESPACE}/driver_node/{name}')
        assert client.wait_for_service(timeout_sec=30.0), f'driver_node/{name} missing'
        future = client.call_async(request)
        wait_until(future.done, timeout_s, what=f'driver_node/{name} reply')
        return future.result()

    def transition(self, label: str) -> bool:
        from lifecycle_msgs.srv import ChangeState
        req = ChangeState.Request()
        req.transition.label = label
        return self._call(ChangeState, 'change_state', req).success

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState
        return self._call(GetState, 'get_state', GetState.Request()).current_state.label

    def set(self, **values: object):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        return self._call(SetParameters, 'set_parameters', SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg()
                        for k, v in values.items()])).results

    def send(self, enable: bool, frequency_hz: float, ramp_s: float) -> None:
        msg = self._FlapCommand(enable=enable, frequency_hz=frequency_hz, ramp_s=ramp_s)
        wait_until(lambda: self.pub.get_subscription_count() > 0, 10.0,
                   what='driver subscribed to flap_command')
        self.pub.publish(msg)


@pytest.fixture
def probe(domain_id):
    pr = Lifecycle(domain_id)
    yield pr
    pr.close()


def _lifecycle(probe: Lifecycle, domain_id: int, tmp_path) -> str:
    from batwing_driver.rig_process import RigProcess
    rig = RigProcess(['--rate', str(RATE_HZ)], directory=tempfile.mkdtemp(prefix='bw-rig-'),
                     timeout_s=120.0)
    flag = tmp_path / 'reader-fault'
    env = log_sites.site_env(ros_env(domain_id, {'BATWING_TEST_FAULT_FLAG': str(flag)}))
    try:
        proc = log_sites.script_node(
            'driver_node', log_sites.patched_main('batwing_driver.node', _READER_FAULT), env,
            tmp_path / 'logs',
            params={'port': rig.port, 'sample_rate_hz': RATE_HZ, 'autostart': False,
                    'board_boot_s': 0.0, 'kworker_priority': 1,
                    'max_frequency_hz': limits.MAX_FREQUENCY_HZ + 1.0})
        with proc:
            probe.send(True, 2.0, 0.5)            # unconfigured: refused
            proc.wait_for_output(r'flap command refused: driver_node is unconfigured', 20.0)
            assert probe.transition('configure')
            assert probe.transition('activate')
            assert probe.set(lowpass_cutoff_hz=15.0)[0].successful
            proc.wait_for_output(r'retuned: ', 10.0)
            probe.send(True, 2.0, 0.5)
            proc.wait_for_output(r'flap command: enable=True frequency 2\.0 Hz', 10.0)
            probe.send(True, float('nan'), 0.5)
            proc.wait_for_output(r'flap command rejected \(1 so far\)', 10.0)
            rig.proc.send_signal(signal.SIGSTOP)    # the device goes silent
            try:
                proc.wait_for_output(r'link UP -> TIMEOUT', 10.0)
                hold(0.3, 'the silence goes on a little past the timeout')
            finally:
                rig.proc.send_signal(signal.SIGCONT)
            wait_until(lambda: proc.output().count('connected to ') >= 2, 20.0,
                       what='the link back after the silence')
            assert probe.transition('deactivate')
            assert probe.transition('cleanup')
            assert probe.transition('configure')
            assert probe.transition('activate')
            flag.touch()
            proc.wait_for_output(r'motors off, port closed, unconfigured', 20.0)
            wait_until(lambda: probe.state() == 'unconfigured', 20.0,
                       what='driver_node through ErrorProcessing')
            assert probe.transition('shutdown')
            proc.wait_for_output(r'shut down: ', 10.0)
            assert proc.stop() == 0
            return proc.output()
    finally:
        rig.stop()


def _configure_failures(probe: Lifecycle, domain_id: int, tmp_path) -> str:
    from test_realtime_nodes import _unprivileged
    env = log_sites.site_env(ros_env(domain_id))
    proc = log_sites.script_node(
        'driver_node', log_sites.patched_main('batwing_driver.node', _RIG_COMMAND_FAULTS), env,
        tmp_path / 'logs2',
        params={'autostart': False, 'kworker_priority': 1, 'configure_timeout_s': 0.5,
                'board_boot_s': 0.0, 'fake_rig_args': '--reset-on-open 5'},
        preexec_fn=_unprivileged)
    with proc:
        for _ in range(3):
            ok = probe.transition('configure')
            assert not ok and probe.state() == 'unconfigured', proc.output()[-4000:]
        assert proc.stop() == 0
        return proc.output()


def test_driver_node_reaches_each_logging_site(probe, domain_id, tmp_path):
    outputs = [_lifecycle(probe, domain_id, tmp_path),
               _configure_failures(probe, domain_id, tmp_path)]
    seen = log_sites.assert_reached([DRIVER], outputs)
    life, failures = (log_sites.reached([o]) for o in outputs)
    find = log_sites.find
    find(life, DRIVER, r'^flap command refused: driver_node is unconfigured, not active', 'WARN')
    find(life, DRIVER, rf'^max_frequency_hz {limits.MAX_FREQUENCY_HZ + 1.0:g} is above the '
         rf"firmware's {limits.MAX_FREQUENCY_HZ:g} Hz", 'WARN')
    find(life, DRIVER, r'^\d+ kernel tty workers .* at SCHED_FIFO 1$', 'INFO')
    find(life, DRIVER, r'^configured: driver on /tmp/bw-rig-.*: firmware ', 'INFO')
    find(life, DRIVER, r'^connected to /tmp/bw-rig-', 'INFO')
    find(life, DRIVER, r'^active: publishing motor_currents', 'INFO')
    find(life, DRIVER, r"^retuned: \{'lowpass_cutoff_hz': 15\.0\}$", 'INFO')
    find(life, DRIVER, r'^flap command: enable=True frequency 2\.0 Hz ramp 0\.5 s -> ', 'INFO')
    find(life, DRIVER, r'^flap command rejected \(1 so far\): .*nan', 'WARN')
    find(life, DRIVER, r'^link UP -> TIMEOUT', 'WARN')
    find(life, DRIVER, r'silent for \d\.\d\d s', 'WARN')
    find(life, DRIVER, r'^deactivated: motors ramped to a stop|^deactivate: no report', 'INFO')
    find(life, DRIVER, r'^cleaned up: /tmp/bw-rig-.* closed$', 'INFO')
    find(life, DRIVER, r"^link fault: RuntimeError: injected: a reader step failed", 'ERROR')
    find(life, DRIVER, r'^fault \(link fault: RuntimeError: injected: a reader step failed.*'
         r'\): motors off, port closed, unconfigured$', 'ERROR')
    find(life, DRIVER, r'^shut down: motors off, port closed$', 'INFO')
    find(failures, DRIVER, r'^configure failed: .*port.*injected: batwing-fake-rig is not '
         r'installed', 'ERROR')
    find(failures, DRIVER, r"^configure raised RuntimeError\('injected: a bug while starting "
         r"the rig'\)$", 'ERROR')
    find(failures, DRIVER, r'^fault \(configure raised RuntimeError', 'ERROR')
    find(failures, DRIVER, r'^kernel tty workers .*not raised to SCHED_FIFO 1', 'WARN')
    find(failures, DRIVER, r'^configure failed: no hello from /tmp/.* within '
         r'configure_timeout_s 0\.5 s', 'WARN')
    assert seen
