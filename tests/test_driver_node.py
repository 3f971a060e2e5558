"""driver_node as a real process on a real pseudo-terminal: soak, bad commands, faults, watchdog.

The installed executable (install/batwing_driver/lib/batwing_driver/driver_node, as ``ros2 run``
starts it) talks to the hardware-free rig (``batwing-fake-rig``) over a pty. Faults are injected
through the rig's control socket (next to its pty link); the test watches /batwing/rig_status,
/batwing/motor_currents and the rig's own state.

- ``soak`` graph: the driver starts its own rig (port ''); a subscriber records every sample's
  sequence number for 60 s while the command tests run (none of which may cost a sample).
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

from batwing_testing import GraphProbe, NodeProcess, ros_env, wait_until

pytestmark = pytest.mark.ros

SOAK_S = 60.0
RATE_HZ = 500


def _domain(offset: int) -> int:
    base = int(os.environ.get('BATWING_DRIVER_TEST_DOMAIN', '34'))
    return base + offset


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
            self.node.create_subscription(MotorCurrents, '/batwing/motor_currents',
                                          self._on_sample, SAMPLES)
        self.stop_client = self.node.create_client(Trigger, '/batwing/stop')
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
        assert self.stop_client.wait_for_service(timeout_sec=10.0), '/batwing/stop missing'
        future = self.stop_client.call_async(self._Trigger.Request())
        wait_until(future.done, timeout_s, what='/batwing/stop reply')
        return future.result()


def _start_driver(domain_id: int, log_dir, params: dict[str, object]) -> NodeProcess:
    return NodeProcess('batwing_driver', 'driver_node', ros_env(domain_id), log_dir,
                       params=params)


def _rig_control(port: str):
    from batwing_driver.rig.control import RigControl
    return RigControl(os.path.join(os.path.dirname(port), 'control.sock'))


# ------------------------------------------------------------------------------- soak graph
@pytest.fixture(scope='module')
def soak(tmp_path_factory):
    domain = _domain(0)
    log_dir = tmp_path_factory.mktemp('driver-soak')
    probe = Probe(domain)
    proc = _start_driver(domain, log_dir, {'sample_rate_hz': RATE_HZ})
    try:
        probe.wait_status(lambda s: s.link_state == 2, 20.0, 'driver link UP')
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
    (False, 0.0, -1.0, 'negative'),
    (True, 6.0, 2.0, 'max_frequency_hz'),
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
    assert msg.header.frame_id == 'rig' and msg.filter_order == 4
    assert 0.0 <= msg.flap_phase_rad < 2 * math.pi
    rig = _rig_control(st.port)
    reply = probe.stop()
    assert reply.success, reply.message
    fw = rig.state()['firmware']
    assert not fw['enabled'] and not fw['watchdog_tripped']   # stopped by command, at once
    probe.wait_status(lambda s: not s.motors_enabled and s.commanded_frequency_hz == 0.0, 2.0,
                      'RigStatus shows the motors stopped')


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
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    assert -2.0 < stamp - time.time() <= 0.001
    assert msg.filter_cutoff_hz == pytest.approx(20.0)
    assert abs(msg.upstroke_raw_a) < 30.0 and math.isfinite(msg.upstroke_filtered_a)


@pytest.mark.slow
def test_soak_60_s_no_sample_lost_or_duplicated(soak):
    probe, proc, started = soak
    remaining = SOAK_S - (time.monotonic() - started)
    if remaining > 0:
        wait_until(lambda: time.monotonic() - started >= SOAK_S, remaining + 5.0,
                   what='the end of the soak')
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
    from batwing_driver.rig.control import RigProcess
    domain = _domain(1)
    log_dir = tmp_path_factory.mktemp('driver-faults')
    rig = RigProcess(['--rate', str(RATE_HZ)], directory=tempfile.mkdtemp(prefix='bw-rig-'))
    probe = Probe(domain, record_samples=False)
    proc = _start_driver(domain, log_dir, {'port': rig.port, 'sample_rate_hz': RATE_HZ})
    try:
        probe.wait_status(lambda s: s.link_state == 2, 20.0, 'driver link UP')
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
    probe.wait_status(lambda s: s.link_state == 0, 2.0, 'LINK_DOWN after unplug')
    probe.command(True, 2.0, 0.5)
    st = probe.wait_status(lambda s: s.rejected_commands == before.rejected_commands + 1, 2.0,
                           'the command sent while down rejected')
    assert 'link DOWN' in st.last_error
    t_replug = time.monotonic()
    rig.command('replug')
    st = probe.wait_status(lambda s: s.link_state == 2, 2.0, 'LINK_UP after replug')
    # RigStatus comes at 10 Hz: the link itself was up <= 0.1 s before this message.
    assert time.monotonic() - t_replug < 1.1
    assert st.reconnects == before.reconnects + 1
    time.sleep(0.3)     # hold: nothing may re-enable the motors without a new command
    assert not rig.state()['firmware']['enabled']
    assert not probe.latest().motors_enabled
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
    rig.command('truncate')
    time.sleep(0.05)    # let the truncated sample go out before the next fault
    rig.command('truncate')
    st = probe.wait_status(lambda s: s.framing_errors + s.crc_errors >= errors0 + 3, 2.0,
                           'bad frames counted')
    destroyed = rig.state()['counters']['samples_destroyed'] - destroyed0
    st = probe.wait_status(lambda s: s.sequence_gaps >= gaps0 + destroyed, 2.0,
                           'lost samples counted')
    assert st.sequence_gaps == gaps0 + destroyed and destroyed >= 2
    assert st.link_state == 2 and st.reconnects == before.reconnects
    rig.command('silent 1.2')
    st = probe.wait_status(lambda s: s.link_state == 3, 2.0, 'LINK_TIMEOUT')
    assert 'silent' in st.last_error
    st = probe.wait_status(lambda s: s.link_state == 2, 3.0, 'LINK_UP after the silence')
    assert st.reconnects == before.reconnects + 1
    assert proc.alive()


def test_sigint_stops_the_motors_by_command(faults, tmp_path):
    probe, proc, rig = faults
    probe.wait_status(lambda s: s.link_state == 2, 3.0, 'link UP')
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
        probe.wait_status(lambda s: s.link_state == 2 and
                          s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec > t_start, 20.0,
                          'the new driver link UP')

        def enabled():
            # The new driver's subscription may not be matched yet: repeat until it acts.
            if rig.state()['firmware']['enabled']:
                return True
            probe.command(True, 2.0, 0.5)
            time.sleep(0.2)
            return rig.state()['firmware']['enabled']
        wait_until(enabled, 5.0, what='rig enabled by the new driver')
        trips = rig.state()['firmware']['watchdog_trips']
        proc.kill()                                   # SIGKILL: no close(), no SetEnable(0)
        t_kill = time.monotonic()
        wait_until(lambda: not rig.state()['firmware']['enabled'], 1.0,
                   what='the watchdog stopping the motors')
        assert time.monotonic() - t_kill < 0.5 + 0.1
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
    from batwing_driver.rig.firmware import FakeFirmware
    from batwing_driver.rig.plant import RigPlant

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
