"""driver_node as a real process on a real pseudo-terminal: soak, bad commands, faults, watchdog.

The installed executable (install/batwing_driver/lib/batwing_driver/driver_node, as ``ros2 run``
starts it) talks to the hardware-free rig (``batwing-fake-rig``) over a pty. Faults are injected
through the rig's control socket (next to its pty link); the test watches /batwing/rig_status,
/batwing/motor_currents and the rig's own state.

- ``soak`` graph: the driver starts its own rig (port ''); a subscriber records every sample's
  sequence number for SOAK_S (20 s) while the command tests run (none of which may cost a
  sample); the long soak is a benchmark (``bench/driver_cpu.py --seconds 600``).
- ``faults`` graph: the test starts the rig itself and passes its port, so the rig outlives the
  driver when the driver is SIGKILLed.
"""

from __future__ import annotations

import math
import os
import signal
import tempfile
import time

import pytest

from batwing_common import limits
from batwing_testing import (GraphProbe, NodeProcess, Pacer, assert_throughout, hold,
                             new_domain_id, period_bound_s, ros_env, spec_default, wait_until)
from batwing_common.topics import ARM, MOTOR_CURRENTS, STOP, full
from batwing_common.stamps import stamp_s
from batwing_common.link_state import LinkState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: the suite's soak: 10,000 samples at 500 Hz, every one accounted for, while the module's
#: other tests command the rig; a long soak is `python bench/driver_cpu.py --seconds 600`
#: (the same check, exit 1 on a sample lost or duplicated)
SOAK_S = 20.0
RATE_HZ = 500


_DOMAINS = [new_domain_id() for _ in range(4)]     # the module's graphs


def _periods() -> tuple[float, float, float]:
    """The configured periods the time bounds derive from: RigStatus (driver_node's
    status_rate_hz), the link's reopen poll, the firmware's watchdog (the device facts)."""
    from batwing_driver.config import PARAMS
    from batwing_driver.link import LinkConfig
    return (1.0 / spec_default(PARAMS, 'status_rate_hz'), LinkConfig.reopen_period_s,
            limits.WATCHDOG_S)


STATUS_PERIOD_S, REOPEN_PERIOD_S, WATCHDOG_S = _periods()
REPLUG_S = 1.0      # the requirement: a board plugged back is in use within 1 s


def _domain(offset: int) -> int:
    return _DOMAINS[offset]


class Probe(GraphProbe):
    """An rclpy node in the test process (own context and domain), spun in a thread."""

    def __init__(self, domain_id: int, record_samples: bool = True) -> None:
        from batwing_common.qos import SAMPLES
        from batwing_msgs.msg import MotorCurrents
        from std_srvs.srv import Trigger

        super().__init__(domain_id, 'driver_test_probe')
        self.seqs: list[int] = []
        self.first_sample: object = None
        self.last_sample: object = None
        self.statuses: list[object] = []
        if record_samples:
            self.node.create_subscription(MotorCurrents, full(MOTOR_CURRENTS),
                                          self._on_sample, SAMPLES)
        self.stop_client = self.node.create_client(Trigger, full(STOP))
        self._Trigger = Trigger
        self.spin_in_thread()

    def _on_sample(self, msg: object) -> None:
        with self.lock:
            self.seqs.append(msg.seq)  # type: ignore[attr-defined]
            if self.first_sample is None:
                self.first_sample = msg
            self.last_sample = msg

    def _record_status(self, msg: object) -> None:
        self.statuses.append(msg)

    def stop(self, timeout_s: float = 5.0):
        assert self.stop_client.wait_for_service(timeout_sec=10.0), f'{full(STOP)} missing'
        future = self.stop_client.call_async(self._Trigger.Request())
        wait_until(future.done, timeout_s, what=f'{full(STOP)} reply')
        return future.result()


def _start_driver(domain_id: int, log_dir, params: dict[str, object]) -> NodeProcess:
    return NodeProcess('batwing_driver', 'driver_node', ros_env(domain_id), log_dir,
                       params=params)


def _rig_control(port: str):
    from batwing_driver.rig_process import RigControl
    return RigControl(os.path.join(os.path.dirname(port), 'control.sock'))


# ------------------------------------------------------------------------------- soak graph
@pytest.fixture(scope='module')
def soak(tmp_path_factory):
    domain = _domain(0)
    log_dir = tmp_path_factory.mktemp('driver-soak')
    probe = Probe(domain)
    proc = _start_driver(domain, log_dir, {'sample_rate_hz': RATE_HZ})
    try:
        probe.wait_status(lambda s: s.link_state == LinkState.UP, 60.0, 'driver link UP')
        wait_until(lambda: probe.first_sample is not None, 5.0, what='the first sample')
        started = time.monotonic()
        yield probe, proc, started
    finally:
        proc.stop()
        probe.close()


BAD_COMMANDS = [
    (True, math.nan, 1.0, 'not finite'),
    (True, math.inf, 1.0, 'not finite'),
    (True, -1.0, 1.0, 'negative'),
    (True, 2.0, math.nan, 'not finite'),
    (True, 2.0, math.inf, 'not finite'),
    (True, 2.0, -0.5, 'negative'),
    (True, limits.MAX_FREQUENCY_HZ + 0.5, 2.0, 'max_frequency_hz'),  # over the default
    (True, 4.0, 0.1, 'max_ramp_rate_hz_per_s'),
    (True, 0.0, 1.0, 'must be > 0'),
]


def test_every_kind_of_bad_command_is_rejected_counted_and_logged(soak):
    probe, proc, _ = soak
    before = probe.latest().rejected_commands
    for k, (enable, f, ramp, words) in enumerate(BAD_COMMANDS, start=1):
        probe.command(enable, f, ramp)
        st = probe.wait_status(lambda s, k=k: s.rejected_commands >= before + k, 3.0,
                               f'rejection of {(enable, f, ramp)}')
        assert st.rejected_commands == before + k
        assert words in st.last_error, (words, st.last_error)
    st = probe.latest()
    assert not st.motors_enabled and st.commanded_frequency_hz == 0.0   # nothing forwarded
    rig = _rig_control(st.port).state()['firmware']
    assert not rig['enabled'] and rig['frequency_setpoint_hz'] == 0.0
    lines = [ln for ln in proc.output().splitlines() if 'flap command rejected' in ln]
    assert len(lines) == len(BAD_COMMANDS), '\n'.join(lines)


def test_a_valid_command_flaps_and_the_stop_service_stops_at_once(soak):
    probe, proc, _ = soak
    probe.command(True, 2.5, 0.5)
    try:
        st = probe.wait_status(lambda s: s.motors_enabled and
                               abs(s.measured_frequency_hz - 2.5) < 0.05, 8.0,
                               'flapping at 2.5 Hz')
    except TimeoutError as exc:
        pytest.fail(f'{exc}\ndriver output:\n{proc.output()[-3000:]}')
    assert st.commanded_frequency_hz == pytest.approx(2.5)
    assert 0.0 < st.motor_duty <= 0.95
    with probe.lock:
        msg = probe.last_sample
    # the source in its field; frame_id empty: currents are not spatial (MotorCurrents.msg)
    assert msg.source == msg.SOURCE_RIG == 'rig' and msg.header.frame_id == ''
    assert msg.filter_order == 4
    assert 0.0 <= msg.flap_phase_rad < 2 * math.pi
    rig = _rig_control(st.port)
    reply = probe.stop()
    assert reply.success, reply.message
    fw = rig.state()['firmware']
    assert not fw['enabled'] and not fw['watchdog_tripped']   # stopped by command, at once
    st = probe.wait_status(lambda s: not s.motors_enabled and s.commanded_frequency_hz == 0.0
                           and s.stop_latched, 2.0, 'RigStatus shows the motors stopped, latched')
    # The stop latches: an enabling command is refused until /batwing/arm.
    probe.command(True, 2.5, 0.5)
    st = probe.wait_status(lambda s, n=st.rejected_commands: s.rejected_commands == n + 1, 3.0,
                           'the enabling command refused')
    assert 'stop latched' in st.last_error and full(ARM) in st.last_error
    assert not rig.state()['firmware']['enabled']
    reply = probe.trigger(full(ARM))
    assert reply.success and 'stop latch cleared' in reply.message, reply.message
    probe.wait_status(lambda s: not s.stop_latched, 2.0, 'the latch cleared')
    assert not rig.state()['firmware']['enabled']          # arming alone starts nothing


def test_a_ramped_stop_ramps_down_then_disarms(soak):
    probe, proc, _ = soak
    probe.command(True, 2.0, 0.4)
    st = probe.wait_status(lambda s: s.motors_enabled and s.commanded_frequency_hz == 2.0, 5.0,
                           'flapping commanded at 2.0 Hz')
    rig = _rig_control(st.port)
    # The ramp runs in host time in the emulated firmware (0.4 s); the deadline only covers a
    # loaded machine. (A resent SetEnable(true) - the link resends commands unanswered within
    # 0.1 s - once reset the set-point to 0 Hz for good in the emulation, unlike the firmware.)
    wait_until(lambda: rig.state()['firmware']['frequency_setpoint_hz'] >= 1.99, 10.0,
               what='set-point at 2 Hz')
    t0 = time.monotonic()
    probe.command(False, 0.0, 1.0)
    wait_until(lambda: 0.0 < rig.state()['firmware']['frequency_setpoint_hz'] < 1.9, 1.0,
               what='the set-point ramping down')
    assert rig.state()['firmware']['enabled']          # still armed while ramping
    wait_until(lambda: not rig.state()['firmware']['enabled'], 3.0, what='disarmed after ramp')
    assert time.monotonic() - t0 >= 0.9                 # not before the ramp ended
    fw = rig.state()['firmware']
    assert not fw['watchdog_tripped'] and not fw['invalid_command']
    probe.wait_status(lambda s: not s.motors_enabled and s.commanded_frequency_hz == 0.0, 2.0,
                      'RigStatus shows the motors stopped')


def test_currents_are_calibrated_filtered_and_stamped_from_the_device_clock(soak):
    probe, _, _ = soak
    with probe.lock:
        msg = probe.last_sample
    # The stamp is the device time mapped to host time: close to now, never in the future.
    stamp = stamp_s(msg.header.stamp)
    assert -2.0 < stamp - time.time() <= 0.001
    assert msg.filter_cutoff_hz == pytest.approx(20.0)
    assert abs(msg.upstroke_raw_a) < 30.0 and math.isfinite(msg.upstroke_filtered_a)


@pytest.mark.slow
def test_soak_no_sample_lost_or_duplicated(soak):
    probe, proc, started = soak
    hold(max(0.0, SOAK_S - (time.monotonic() - started)), 'the rest of the soak')
    with probe.lock:
        seqs = list(probe.seqs)
    assert proc.alive(), proc.output()[-2000:]
    dups = len(seqs) - len(set(seqs))
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b != a + 1]
    assert dups == 0 and not gaps, f'{dups} duplicates, gaps {gaps[:10]}'
    assert len(seqs) >= 0.98 * SOAK_S * RATE_HZ
    st = probe.latest()
    assert st.sequence_gaps == 0 and st.reconnects == 0 and st.device_resets == 0
    assert st.sample_rate_hz == pytest.approx(RATE_HZ, rel=0.05)


# ----------------------------------------------------------------------------- faults graph
@pytest.fixture(scope='module')
def faults(tmp_path_factory):
    from batwing_driver.rig_process import RigProcess
    domain = _domain(1)
    log_dir = tmp_path_factory.mktemp('driver-faults')
    rig = RigProcess(['--rate', str(RATE_HZ)], directory=tempfile.mkdtemp(prefix='bw-rig-'))
    probe = Probe(domain, record_samples=False)
    proc = _start_driver(domain, log_dir, {'port': rig.port, 'sample_rate_hz': RATE_HZ})
    try:
        probe.wait_status(lambda s: s.link_state == LinkState.UP, 60.0, 'driver link UP')
        yield probe, proc, rig
    finally:
        if proc.alive():
            proc.stop()
        probe.close()
        rig.stop()


def test_unplug_replug_reconnects_within_1_s_and_commands_meanwhile_are_rejected(faults):
    probe, proc, rig = faults
    probe.command(True, 2.0, 0.5)
    wait_until(lambda: rig.state()['firmware']['enabled'], 3.0, what='rig enabled')
    before = probe.latest()
    rig.command('unplug')
    probe.wait_status(lambda s: s.link_state == LinkState.DOWN, 2.0, 'LINK_DOWN after unplug')
    probe.command(True, 2.0, 0.5)
    st = probe.wait_status(lambda s: s.rejected_commands == before.rejected_commands + 1, 2.0,
                           'the command sent while down rejected')
    assert 'link DOWN' in st.last_error
    # No heartbeats reach the unplugged board: its watchdog stops the motors.
    wait_until(lambda: rig.state()['firmware']['watchdog_tripped'], period_bound_s(WATCHDOG_S),
               what='watchdog trip')
    t_replug = time.monotonic()
    rig.command('replug')
    st = probe.wait_status(lambda s: s.link_state == LinkState.UP,
                           period_bound_s(REOPEN_PERIOD_S, fixed_s=REPLUG_S),
                           'LINK_UP after replug')
    # the link itself was up at most one RigStatus period before this message
    assert time.monotonic() - t_replug < period_bound_s(STATUS_PERIOD_S, fixed_s=REPLUG_S,
                                                        slack=1.0, margin_s=0.0)
    assert st.reconnects == before.reconnects + 1
    # nothing may re-enable the motors without a new command
    assert_throughout(lambda: not rig.state()['firmware']['enabled'], 0.3,
                      'the motors stay off after the replug')
    assert not probe.latest().motors_enabled
    # The link lost while armed latches the stop, and so does the trip seen on the new
    # connection: re-armed explicitly (a malformed stop never counts as a rejection:
    # tests/test_driver_stop_rules.py).
    probe.wait_status(lambda s: s.stop_latched, 2.0, 'the lost link and the trip latched')
    assert len([ln for ln in proc.output().splitlines()
                if 'motors stopped: firmware watchdog tripped' in ln]) == 1
    assert probe.trigger(full(ARM)).success
    probe.wait_status(lambda s: not s.stop_latched, 2.0, 'the latch cleared')
    assert proc.alive()


def test_reset_garbage_truncation_and_silence_are_survived(faults):
    probe, proc, rig = faults
    before = probe.latest()
    rig.command('reset')
    probe.wait_status(lambda s: s.device_resets == before.device_resets + 1, 2.0,
                      'device reset counted')
    destroyed0 = rig.state()['counters']['samples_destroyed']
    gaps0 = probe.latest().sequence_gaps
    errors0 = probe.latest().framing_errors + probe.latest().crc_errors
    rig.command('garbage 200')
    truncated0 = rig.state()['counters']['truncated_frames']
    rig.command('truncate')
    wait_until(lambda: rig.state()['counters']['truncated_frames'] == truncated0 + 1, 2.0,
               what='the first truncated sample queued')
    # the frame it merges with queued too (and one more), so that the next truncation cuts a
    # frame of its own instead of merging with this one into a single bad frame
    queued = rig.state()['counters']['tx_frames']
    wait_until(lambda: rig.state()['counters']['tx_frames'] >= queued + 2, 2.0,
               what='the frame the truncated one merges with queued')
    rig.command('truncate')
    st = probe.wait_status(lambda s: s.framing_errors + s.crc_errors >= errors0 + 3, 2.0,
                           'bad frames counted')
    destroyed = rig.state()['counters']['samples_destroyed'] - destroyed0
    st = probe.wait_status(lambda s: s.sequence_gaps >= gaps0 + destroyed, 2.0,
                           'lost samples counted')
    assert st.sequence_gaps == gaps0 + destroyed and destroyed >= 2
    assert st.link_state == LinkState.UP and st.reconnects == before.reconnects
    rig.command('silent 1.2')
    st = probe.wait_status(lambda s: s.link_state == LinkState.TIMEOUT, 2.0, 'LINK_TIMEOUT')
    assert 'silent' in st.last_error
    st = probe.wait_status(lambda s: s.link_state == LinkState.UP, 3.0,
                           'LINK_UP after the silence')
    assert st.reconnects == before.reconnects + 1
    assert proc.alive()


def test_sigint_stops_the_motors_by_command(faults, tmp_path):
    probe, proc, rig = faults
    probe.wait_status(lambda s: s.link_state == LinkState.UP, 3.0, 'link UP')
    probe.command(True, 2.0, 0.5)
    wait_until(lambda: rig.state()['firmware']['enabled'], 3.0, what='rig enabled')
    trips = rig.state()['firmware']['watchdog_trips']
    assert proc.stop(signal.SIGINT, timeout_s=5.0) == 0
    fw = rig.state()['firmware']
    assert not fw['enabled'] and fw['watchdog_trips'] == trips   # SetEnable(false), no trip


def test_watchdog_stops_the_motors_when_the_driver_is_killed(faults, tmp_path):
    probe, _, rig = faults
    domain = _domain(1)
    t_start = time.time()
    proc = _start_driver(domain, tmp_path, {'port': rig.port, 'sample_rate_hz': RATE_HZ})
    try:
        st = probe.wait_status(lambda s: s.link_state == LinkState.UP and
                               stamp_s(s.header.stamp) > t_start,
                               60.0, 'the new driver link UP')
        assert not st.stop_latched      # a fresh start is never latched

        def enabled():
            # The new driver's subscription may not be matched yet: repeat until it acts.
            if rig.state()['firmware']['enabled']:
                return True
            probe.command(True, 2.0, 0.5)
            return False
        wait_until(enabled, 5.0, interval_s=0.2, what='rig enabled by the new driver')
        trips = rig.state()['firmware']['watchdog_trips']
        proc.kill()                                   # SIGKILL: no close(), no SetEnable(0)
        t_kill = time.monotonic()
        wait_until(lambda: not rig.state()['firmware']['enabled'], period_bound_s(WATCHDOG_S),
                   what='the watchdog stopping the motors')
        # the firmware's watchdog, and the rig's control socket answering within 0.3 s
        assert time.monotonic() - t_kill < period_bound_s(WATCHDOG_S, slack=1.0, margin_s=0.3)
        fw = rig.state()['firmware']
        assert fw['watchdog_tripped'] and fw['watchdog_trips'] == trips + 1
    finally:
        if proc.alive():
            proc.kill()


def test_the_emulated_firmware_keeps_its_ramp_on_a_resent_enable():
    """Like bw_controller.cpp: SetEnable(true) while armed (the link resends a command left
    unanswered for 0.1 s, after the SetFrequency that followed it) keeps the set-point ramp;
    only a clean start from disarmed resets it to 0 Hz."""
    from batwing_driver import protocol as proto
    from batwing_rig.firmware import FakeFirmware
    from batwing_rig.plant import RigPlant

    fw = FakeFirmware(RigPlant())
    fw.boot(0.0)
    fw.receive(proto.SetEnable(cmd_seq=1, enable=True), 0.0)
    fw.receive(proto.SetFrequency(cmd_seq=2, frequency_hz=2.0, ramp_s=0.4), 0.01)
    fw.receive(proto.SetEnable(cmd_seq=1, enable=True), 0.11)     # the resent one
    assert fw.state(0.21)['frequency_setpoint_hz'] == pytest.approx(1.0)
    assert fw.state(0.5)['frequency_setpoint_hz'] == pytest.approx(2.0)
    fw.receive(proto.SetEnable(cmd_seq=3, enable=False), 0.6)
    fw.receive(proto.SetEnable(cmd_seq=4, enable=True), 0.7)      # a clean start: 0 Hz
    assert fw.state(0.8)['frequency_setpoint_hz'] == 0.0


# --------------------------------------------------------------------------- commands graph
@pytest.fixture(scope='module')
def commands(tmp_path_factory):
    """driver_node on its own rig (port ''), for the flood, use_sim_time and latch tests."""
    domain = _domain(2)
    log_dir = tmp_path_factory.mktemp('driver-commands')
    probe = Probe(domain, record_samples=False)
    probe.subscribe_diagnostics(lambda name: name == 'batwing_driver: rig link')
    proc = _start_driver(domain, log_dir, {'sample_rate_hz': RATE_HZ})
    try:
        st = probe.wait_status(lambda s: s.link_state == LinkState.UP, 60.0, 'driver link UP')
        yield probe, proc, _rig_control(st.port), domain, log_dir
    finally:
        proc.stop()
        probe.close()


def test_a_flood_of_flap_commands_is_coalesced_counted_and_the_latest_wins(commands):
    """10,000 flap commands at 5,000/s: each is taken or counted lost in transport; what is
    taken is forwarded at most command_rate_hz (50) times a second, the rest counted as
    coalesced; the device ends on the last command."""
    probe, proc, rig, _, _ = commands
    n = 10_000
    probe.command(True, 2.0, 1.0)                      # arms; the publisher matched
    wait_until(lambda: rig.state()['firmware']['enabled'], 3.0, what='rig enabled')
    d0 = probe.wait_diag(lambda d: 'flap_commands_received' in d and
                         int(d['flap_commands_received']) >= 1, 3.0, 'diagnostics')
    msg = probe._FlapCommand(enable=True, ramp_s=1.0)
    freqs = [2.0 + ((k * 7919) % 500) / 1000.0 for k in range(n)]   # the wire's mHz
    t0 = time.monotonic()
    pace = Pacer(5000.0)
    for f in freqs:
        msg.frequency_hz = f
        probe.pub.publish(msg)
        pace.tick()
    flood_s = time.monotonic() - t0

    def counted(d):
        return (int(d['flap_commands_received']) - int(d0['flap_commands_received']) +
                int(d['flap_commands_lost_in_transport']) -
                int(d0['flap_commands_lost_in_transport'])) == n
    d = probe.wait_diag(counted, 10.0, 'every flood command taken or counted lost')
    received = int(d['flap_commands_received']) - int(d0['flap_commands_received'])
    forwarded = int(d['flap_commands_forwarded']) - int(d0['flap_commands_forwarded'])
    coalesced = int(d['flap_commands_coalesced']) - int(d0['flap_commands_coalesced'])
    assert forwarded + coalesced == received, (forwarded, coalesced, received)
    # Bounded by the configured rate (50/s) over the flood and the diagnostics' delay.
    assert forwarded <= 50.0 * (flood_s + 2.0) + 1, (forwarded, flood_s)
    assert int(d['rejected_commands']) == int(d0['rejected_commands'])
    wait_until(lambda: abs(rig.state()['firmware']['frequency_cmd_hz'] - freqs[-1]) < 1e-6,
               3.0, what=f'the device on the last command ({freqs[-1]} Hz)')
    assert len([ln for ln in proc.output().splitlines() if 'coalescing' in ln]) == 1
    assert proc.alive()
    probe.command(False, 0.0, 0.0)
    wait_until(lambda: not rig.state()['firmware']['enabled'], 3.0, what='motors stopped')


def test_use_sim_time_is_refused_at_run_time_and_the_status_keeps_coming(commands):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    probe, proc, _, _, _ = commands
    client = probe.node.create_client(SetParameters, full('driver_node/set_parameters'))
    assert client.wait_for_service(timeout_sec=10.0)
    req = SetParameters.Request(parameters=[Parameter(
        name='use_sim_time', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                  bool_value=True))])
    future = client.call_async(req)
    wait_until(future.done, 5.0, what='set_parameters reply')
    result = future.result().results[0]
    assert not result.successful and 'device clock' in result.reason, result
    t = time.time()
    probe.wait_status(lambda s: stamp_s(s.header.stamp) > t + 0.5,
                      3.0, 'RigStatus still published on the wall clock')


def test_the_stop_latches_against_flap_profile_until_arm(commands):
    """flap_profile resends every 0.2 s; after /batwing/stop nothing re-arms the motors for
    2 s (10 resend periods), the profile says once that it holds; /batwing/arm lets its
    next resend start them again."""
    probe, proc, rig, domain, log_dir = commands
    profile = NodeProcess('batwing_bringup', 'flap_profile', ros_env(domain), log_dir,
                          params={'t_s': [0.0], 'frequency_hz': [2.0], 'ramp_s': [0.5],
                                  'resend_period_s': 0.2, 'wait_for_nodes': ['driver_node']})
    try:
        wait_until(lambda: rig.state()['firmware']['enabled'], 20.0, what='profile flapping')
        reply = probe.stop()
        assert reply.success and 'latched' in reply.message, reply.message
        probe.wait_status(lambda s: s.stop_latched, 2.0, 'RigStatus.stop_latched')
        profile.wait_for_output('driver stop latched', 5.0)
        assert_throughout(lambda: not rig.state()['firmware']['enabled'], 2.0,
                          'no resend re-arms the motors', interval_s=0.05)
        st = probe.latest()
        assert st.stop_latched and not st.motors_enabled
        assert len([ln for ln in profile.output().splitlines()
                    if 'driver stop latched' in ln]) == 1
        assert probe.trigger(full(ARM)).success
        wait_until(lambda: rig.state()['firmware']['enabled'], 5.0,
                   what='the profile flapping again after /batwing/arm')
        profile.wait_for_output('latch cleared', 3.0)
    finally:
        profile.stop()
        probe.command(False, 0.0, 0.0)
        wait_until(lambda: not rig.state()['firmware']['enabled'], 3.0, what='motors stopped')


# ------------------------------------------------------------------- start-up, one driver each
def test_a_missing_port_warns_once_names_it_and_keeps_retrying(tmp_path):
    from batwing_driver.rig_process import RigProcess
    domain = _domain(3)
    probe = Probe(domain, record_samples=False)
    path = str(tmp_path / 'ttyLATER')
    proc = _start_driver(domain, tmp_path / 'logs', {'port': path, 'sample_rate_hz': RATE_HZ})
    rig = None
    try:
        st = probe.wait_status(lambda s: path in s.last_error, 60.0, 'last_error naming it')
        assert st.link_state == LinkState.DOWN and 'does not exist' in st.last_error
        t = time.time()
        probe.wait_status(lambda s: s.header.stamp.sec > t + 1.0, 4.0, '1 s more of polling')
        lines = [ln for ln in proc.output().splitlines() if path in ln and 'WARN' in ln]
        assert len(lines) == 1, lines
        rig = RigProcess(['--rate', str(RATE_HZ), '--link-name', 'ttyLATER'],
                         directory=str(tmp_path))
        probe.wait_status(lambda s: s.link_state == LinkState.UP, 5.0,
                          'LINK_UP once the path appears')
    finally:
        proc.stop()
        probe.close()
        if rig is not None:
            rig.stop()


def test_use_sim_time_is_refused_at_start_up_in_one_line(tmp_path):
    proc = NodeProcess('batwing_driver', 'driver_node', ros_env(_domain(3)), tmp_path,
                       ros_args=['-p', 'use_sim_time:=true'])
    try:
        rc = proc.proc.wait(timeout=60.0)      # a loaded machine's start-up
    finally:
        if proc.alive():
            proc.kill()
    out = proc.output()
    assert rc == 2, out
    lines = [ln for ln in out.splitlines() if 'use_sim_time' in ln]
    assert len(lines) == 1 and 'device clock' in lines[0], out
    assert 'driver on' not in out and 'BATWING_RIG' not in out      # no rig was started


@pytest.mark.slow
def test_the_first_connection_is_lossless_on_a_cold_numba_cache(tmp_path):
    """A fresh clone's first start: the rig compiles its numba kernels (empty cache here)
    before it says it is ready, and boots at the driver's first frame (--boot-on-connect), so
    its hello is not late (no hello timeout, no reconnect) and the first sample published is
    the device's first, seq 0."""
    domain = _domain(3)
    probe = Probe(domain)
    proc = NodeProcess('batwing_driver', 'driver_node',
                       ros_env(domain, {'NUMBA_CACHE_DIR': str(tmp_path / 'numba-cache')}),
                       tmp_path / 'logs', params={'sample_rate_hz': RATE_HZ})
    try:
        probe.wait_status(lambda s: s.link_state == LinkState.UP, 120.0, 'driver link UP')
        wait_until(lambda: probe.first_sample is not None, 5.0, what='the first sample')
        assert list((tmp_path / 'numba-cache').iterdir()), 'the cache was not used'
        out = proc.output()
        assert 'no hello' not in out, out[-3000:]
        st = probe.latest()
        assert st.reconnects == 0 and st.sequence_gaps == 0
        assert probe.first_sample.seq == 0, probe.first_sample.seq
    finally:
        # the stop itself is held to 2 s by test_workspace_nodes; here (a cold cache: the rig
        # child compiled its kernels) one fresh-clone run took over 5 s: noted, not asserted
        proc.stop(timeout_s=20.0)
        probe.close()
