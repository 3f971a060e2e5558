"""Every logging call site of sim_node, reached once by a real process (issue #24 §2;
tests/log_sites.py).

Two twins, each printing its log lines with their call sites (:func:`log_sites.site_env`):

- *measured*, real-time mode granted (SCHED_FIFO 1 for its own threads only): rig samples with
  a crank angle drive it, then stop, and it falls back to its flap schedule;
- *commands*, real-time mode refused (an unknown ``BATWING_RT_OTHER_THREADS`` is a refusal
  the node reports): rig samples without a crank angle (it gives up waiting for one), a
  retune, a refused command, a malformed stop, the rig's latch set and cleared, the process
  stopped (SIGSTOP) for longer than max_lag_s and then than max_clock_jump_s, and a flap the
  undamped wing cannot follow (divergence).
"""

from __future__ import annotations

import math
import signal

import log_sites
import pytest

from batwing_testing import NAMESPACE, GraphProbe, Pacer, hold, ros_env, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]   # two node processes (~14 s)

SIM = 'batwing_sim/batwing_sim/node.py'
#: the modules whose every site this file reaches (tests/test_log_sites.py checks it)
COVERS = (SIM,)
ELSEWHERE: dict = {}


class Probe(GraphProbe):
    """GraphProbe with a RigStatus and a MotorCurrents publisher and a parameter client."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, 'sim_log_sites_probe')
        from batwing_msgs.msg import MotorCurrents, RigStatus

        from batwing_common.qos import SAMPLES, STATUS
        self.RigStatus, self.MotorCurrents = RigStatus, MotorCurrents
        self.status_pub = self.node.create_publisher(RigStatus, f'{NAMESPACE}/rig_status',
                                                     STATUS)
        self.rig_pub = self.node.create_publisher(MotorCurrents, f'{NAMESPACE}/motor_currents',
                                                  SAMPLES)
        self.seq = 0
        self.spin_in_thread()

    def set(self, **values: object):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.node.create_client(SetParameters, f'{NAMESPACE}/sim_node/set_parameters')
        assert client.wait_for_service(timeout_sec=30.0), 'sim_node/set_parameters missing'
        future = client.call_async(SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
        wait_until(future.done, 10.0, what='sim_node set_parameters reply')
        return future.result().results

    def rig_sample(self, phase_rad: float) -> None:
        msg = self.MotorCurrents(source='rig', seq=self.seq, flap_phase_rad=phase_rad,
                                 device_time_s=self.seq * 0.01)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.seq += 1
        self.rig_pub.publish(msg)


@pytest.fixture
def probe(domain_id):
    pr = Probe(domain_id)
    yield pr
    pr.close()


def _measured(start_node, probe, domain_id) -> str:
    """The measured twin, real-time mode granted; its output."""
    env = log_sites.site_env(ros_env(domain_id, {'BATWING_RT_OTHER_THREADS': 'none'}))
    proc = start_node('batwing_sim', 'sim_node', env=env,
                      params={'realtime_priority': 1, 'rig_wait_s': 30.0,
                              'phase_timeout_s': 0.3})
    proc.wait_for_output(r'twin up', 60.0)
    wait_until(lambda: probe.rig_pub.get_subscription_count() > 0, 20.0,
               what='sim_node subscribed to motor_currents')
    pace = Pacer(100.0)

    def driven():
        probe.rig_sample((probe.seq * 2 * math.pi * 2.0 / 100.0) % (2 * math.pi))
        pace.tick()
        return 'measured drive: the twin follows' in proc.output()
    wait_until(driven, 30.0, interval_s=0.0, what='the twin on the measured drive')
    # no more rig samples: after phase_timeout_s it falls back to its schedule
    proc.wait_for_output(r'no rig crank angle for 0\.3 s', 20.0)
    assert proc.stop() == 0
    seen = log_sites.reached([proc.output()])
    log_sites.find(seen, SIM, r'^sim_node publisher thread at SCHED_FIFO priority 1, memory ',
                   'INFO')
    log_sites.find(seen, SIM, r'^sim_node rig-drive thread at SCHED_FIFO priority 1', 'INFO')
    log_sites.find(seen, SIM, r"^measured drive: the twin follows the rig's crank from rig "
                   r'seq \d+', 'INFO')
    log_sites.find(seen, SIM, r'^no rig crank angle for 0\.3 s: the twin follows its flap '
                   r'schedule', 'WARN')
    return proc.output()


def _commands(start_node, probe, domain_id) -> str:
    """The commands twin, real-time mode refused; its output."""
    env = log_sites.site_env(ros_env(domain_id, {'BATWING_RT_OTHER_THREADS': 'bogus'}))
    proc = start_node('batwing_sim', 'sim_node', env=env,
                      params={'realtime_priority': 1,
                              'publish_rate_hz': 50.0, 'max_lag_s': 0.15,
                              'max_clock_jump_s': 0.8, 'max_frequency_hz': 10.0,
                              'max_ramp_rate_hz_per_s': 1000.0})
    proc.wait_for_output(r'twin up', 60.0)
    wait_until(lambda: probe.rig_pub.get_subscription_count() > 0, 20.0,
               what='sim_node subscribed to motor_currents')

    def given_up():
        probe.rig_sample(float('nan'))      # a rig without a crank angle
        return 'without a crank angle' in proc.output()
    wait_until(given_up, 20.0, interval_s=0.05, what='the twin on its schedule')
    assert probe.set(joint_damping_n_m_s=0.001)[0].successful
    proc.wait_for_output(r'joint damping now 0\.001', 10.0)
    probe.command(True, float('nan'), 1.0)
    proc.wait_for_output(r'flap command refused: ', 10.0)
    probe.command(False, float('nan'), 1.0)
    proc.wait_for_output(r'a stop always stops; ignored', 10.0)
    wait_until(lambda: probe.status_pub.get_subscription_count() > 0, 20.0,
               what='sim_node subscribed to rig_status')
    probe.status_pub.publish(probe.RigStatus(stop_latched=True, last_error='test latch'))
    proc.wait_for_output(r'test latch', 10.0)
    probe.status_pub.publish(probe.RigStatus(stop_latched=False))
    proc.wait_for_output(r'latch.*cleared|cleared.*latch', 10.0)
    for seconds, words in ((0.4, r'samples skipped: '), (1.5, r'clock jumped ahead by ')):
        proc.send_signal(signal.SIGSTOP)
        hold(seconds, 'sim_node stopped: its clock runs on')
        proc.send_signal(signal.SIGCONT)
        proc.wait_for_output(words, 10.0)
    assert probe.set(joint_damping_n_m_s=0.0)[0].successful
    probe.command(True, 10.0, 0.01)        # the undamped wing folds through zero span
    proc.wait_for_output(r'diverged at t ', 30.0)
    assert proc.alive(), proc.output()[-3000:]
    assert proc.stop() == 0
    seen = log_sites.reached([proc.output()])
    log_sites.find(seen, SIM, r'^real-time mode of the sim_node publisher thread: '
                   r"BATWING_RT_OTHER_THREADS='bogus' is not one of ", 'WARN')
    log_sites.find(seen, SIM, r'^real-time mode of the sim_node rig-drive thread: ', 'WARN')
    log_sites.find(seen, SIM, r'^twin up: 50\.0 Hz, dt ', 'INFO')
    log_sites.find(seen, SIM, r'^the rig sends samples without a crank angle \(flap_phase_rad '
                   r'NaN\) for 0\.5 s: the twin follows its flap schedule', 'WARN')
    log_sites.find(seen, SIM, r'^joint damping now 0\.001 N m s/rad$', 'INFO')
    log_sites.find(seen, SIM, r'^flap command refused: .*frequency_hz nan', 'WARN')
    log_sites.find(seen, SIM, r'^flap command enable=False frequency nan Hz ramp 1\.0 s: a '
                   r'stop always stops; ignored: ', 'WARN')
    log_sites.find(seen, SIM, r'test latch', 'WARN')
    log_sites.find(seen, SIM, r'cleared', 'INFO')
    log_sites.find(seen, SIM, r'^\d+ samples skipped: 0\.\d+ s behind$', 'WARN')
    log_sites.find(seen, SIM, r'^clock jumped ahead by 1\.\d+ s: twin restarted from rest',
                   'WARN')
    log_sites.find(seen, SIM, r'^diverged at t \d+\.\d+ s: .*: twin restarted from rest',
                   'ERROR')
    return proc.output()


def test_sim_node_reaches_each_logging_site(start_node, probe, domain_id):
    outputs = [_measured(start_node, probe, domain_id), _commands(start_node, probe, domain_id)]
    log_sites.assert_reached([SIM], outputs)
