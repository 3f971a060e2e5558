"""driver_node on the firmware-in-the-loop rig: the real Uno firmware image in simavr.

The installed driver_node runs as a process with ``rig_backend:=simavr`` and ``port:=''``: it
starts ``batwing-fake-rig --firmware-in-the-loop`` (the firmware ELF built from
src/batwing_driver/firmware, or reused from the build cache, running in simavr in lock-step
with the rig plant) and opens its pty link exactly like a board. The test is a ROS subscriber
and commander; the plant side is seen through the rig's control socket (the drive the firmware
puts on the L298N pins, the plant's crank speed, simulated time).

Domain id: batwing_testing.new_domain_id(). About 25 s.
"""

from __future__ import annotations

import math
import os
import signal
import time

import pytest

from batwing_testing import GraphProbe, NodeProcess, hold, new_domain_id, ros_env, wait_until
from batwing_common.topics import ARM, MOTOR_CURRENTS, full
from batwing_common.link_state import LinkState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE_HZ = 500
SOAK_S = 10.0


class Probe(GraphProbe):
    """Subscriber to samples, status and diagnostics; publisher of flap commands."""

    def __init__(self, domain_id: int) -> None:
        from batwing_common.qos import SAMPLES
        from batwing_msgs.msg import MotorCurrents

        super().__init__(domain_id, 'driver_fil_probe')
        self.samples: list[tuple[int, float, float, float]] = []  # seq, device t, up, wall
        self.recording = False
        self.node.create_subscription(MotorCurrents, full(MOTOR_CURRENTS), self._on_sample,
                                      SAMPLES)
        self.subscribe_diagnostics(lambda name: name.startswith('batwing_driver'))
        self.spin_in_thread()

    def _on_sample(self, msg: object) -> None:
        if self.recording:
            with self.lock:
                self.samples.append((msg.seq, msg.device_time_s,  # type: ignore[attr-defined]
                                     msg.upstroke_raw_a, time.monotonic()))  # type: ignore


@pytest.fixture(scope='module')
def fil_graph(tmp_path_factory):
    from batwing_driver.rig_process import RigControl
    domain = new_domain_id()
    log_dir = tmp_path_factory.mktemp('driver-fil')
    probe = Probe(domain)
    # max_frequency_hz above the firmware's own 6 Hz limit, so that the firmware's NACK path
    # is reachable through the driver.
    proc = NodeProcess('batwing_driver', 'driver_node', ros_env(domain), log_dir,
                       params={'rig_backend': 'simavr', 'sample_rate_hz': RATE_HZ,
                               'max_frequency_hz': 10.0})
    try:
        try:
            st = probe.wait_status(lambda s: s.link_state == LinkState.UP, 150.0, 'driver link UP')
        except TimeoutError as exc:
            pytest.fail(f'{exc}\ndriver output:\n{proc.output()[-3000:]}')
        assert st.hardware_free
        rig = RigControl(os.path.join(os.path.dirname(st.port), 'control.sock'))
        assert rig.state()['backend'] == 'simavr'
        yield probe, proc, rig
    finally:
        if proc.alive():
            proc.stop()
        proc.kill()   # the rig and the harness too, if anything is left of the group
        probe.close()


def test_samples_arrive_contiguous_at_500_hz_of_firmware_time(fil_graph):
    probe, proc, rig = fil_graph
    sim0, wall0 = rig.state()['sim_time_s'], time.monotonic()
    probe.recording = True
    hold(SOAK_S, 'the recording: every sample for SOAK_S of wall time')
    probe.recording = False
    sim_s, wall_s = rig.state()['sim_time_s'] - sim0, time.monotonic() - wall0
    with probe.lock:
        got = list(probe.samples)
    seqs = [s[0] for s in got]
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b != (a + 1) & 0xFFFFFFFF]
    assert not gaps, f'{len(gaps)} sequence gaps, first {gaps[:5]}'
    dts = {round((b[1] - a[1]) * 1e6) for a, b in zip(got, got[1:])}
    assert dts <= {1996, 2000, 2004}, dts        # Timer1 at 500 Hz, micros() granularity 4 us
    # Every sample of the simulated time the recording spanned (simavr may run slower than
    # the wall clock on a loaded machine: then fewer per wall second, but none lost).
    assert len(got) >= 0.97 * sim_s * RATE_HZ - 10, (len(got), sim_s, wall_s)
    assert len(got) >= 0.4 * SOAK_S * RATE_HZ, f'simavr ran at {sim_s / wall_s:.2f} x real time'
    st = probe.latest()
    assert st.sequence_gaps == 0 and st.device_resets == 0 and st.reconnects == 0
    print(f'\n{len(got)} samples in {wall_s:.2f} s wall, {sim_s:.2f} s simulated '
          f'({sim_s / wall_s:.3f} x real time), {len(got) / wall_s:.1f} Hz wall')


def test_a_flap_command_is_acked_and_the_crank_follows_it(fil_graph):
    probe, proc, rig = fil_graph
    acks0 = int(probe.diag.get('acks', '0'))
    probe.command(True, 2.0, 1.0)
    try:
        st = probe.wait_status(lambda s: s.motors_enabled and
                               abs(s.measured_frequency_hz - 2.0) < 0.1, 20.0,
                               'the firmware measuring 2.0 Hz')
    except TimeoutError as exc:
        pytest.fail(f'{exc}\nrig: {rig.state()}\ndriver output:\n{proc.output()[-3000:]}')
    assert 0.0 < st.motor_duty <= 0.95
    wait_until(lambda: int(probe.diag.get('acks', '0')) >= acks0 + 2, 3.0,
               what='SetEnable and SetFrequency acked (diagnostics)')
    # The plant's own crank speed (not the firmware's hall measurement) agrees.
    state = rig.state()
    assert state['driving'] and state['drive_permille'][0] > 0
    assert state['current_up_a'] + state['current_down_a'] > 0.0
    _wait_plant_cycle(rig, 2.0)
    # A new frequency: the firmware ramps, its measurement and the plant follow.
    probe.command(True, 3.0, 1.0)
    probe.wait_status(lambda s: abs(s.measured_frequency_hz - 3.0) < 0.1, 20.0,
                      'the firmware measuring 3.0 Hz')
    _wait_plant_cycle(rig, 3.0)
    assert abs(probe.latest().measured_frequency_hz - 3.0) < 0.15


def _wait_plant_cycle(rig, hz: float, cycles: int = 3, timeout_s: float = 15.0) -> None:
    """Wait until the plant's own hall-pulse times (simulated time) give each of the last
    ``cycles`` periods within 5 % of 1 / hz: the crank settled at the commanded frequency."""
    last: list[float] = []

    def settled() -> bool:
        t = rig.state()['pulse_times_s'][-(cycles + 1):]
        last[:] = [1.0 / (b - a) for a, b in zip(t, t[1:])]
        return len(last) == cycles and all(abs(f - hz) < 0.05 * hz for f in last)
    try:
        wait_until(settled, timeout_s, interval_s=0.1, what=f'the plant flapping at {hz} Hz')
    except TimeoutError as exc:
        raise TimeoutError(f'{exc}; last cycles {last} Hz') from None


def test_a_bad_command_is_rejected_by_the_driver_and_by_the_firmware(fil_graph):
    probe, proc, rig = fil_graph
    before = probe.latest().rejected_commands
    probe.command(True, math.nan, 1.0)                # the driver refuses it, nothing sent
    st = probe.wait_status(lambda s: s.rejected_commands == before + 1, 3.0, 'NaN rejected')
    assert 'not finite' in st.last_error and rig.state()['driving']
    # 8 Hz passes the driver's limits (max_frequency_hz 10) but not the firmware's 6 Hz: NACK,
    # and the firmware stops the motors (an invalid command while enabled).
    nacks0 = int(probe.diag.get('nacks', '0'))
    probe.command(True, 8.0, 2.0)
    st = probe.wait_status(lambda s: s.rejected_commands == before + 2, 3.0, 'firmware NACK')
    assert 'device refused' in st.last_error and 'OUT_OF_RANGE' in st.last_error, st.last_error
    wait_until(lambda: int(probe.diag.get('nacks', '0')) == nacks0 + 1, 3.0, what='nack count')
    wait_until(lambda: not rig.state()['driving'], 2.0, what='the firmware stopping the motors')
    probe.wait_status(lambda s: not s.motors_enabled, 2.0, 'RigStatus: motors off')


def test_unplug_replug_and_reset_of_the_simulated_board(fil_graph):
    probe, proc, rig = fil_graph
    before = probe.latest()
    assert rig.command('unplug')['ok']
    probe.wait_status(lambda s: s.link_state == LinkState.DOWN, 3.0, 'LINK_DOWN after unplug')
    assert not os.path.lexists(before.port)
    t_replug = time.monotonic()
    assert rig.command('replug')['ok']
    st = probe.wait_status(lambda s: s.link_state == LinkState.UP, 3.0, 'LINK_UP after replug')
    assert time.monotonic() - t_replug < 1.5
    assert st.reconnects == before.reconnects + 1
    sim_before_reset = rig.state()['sim_time_s']
    assert rig.command('reset')['ok']
    st = probe.wait_status(lambda s: s.device_resets == before.device_resets + 1, 3.0,
                           'the firmware reboot seen by the driver')
    probe.wait_status(lambda s: s.link_state == LinkState.UP, 3.0, 'LINK_UP after the reset')
    assert rig.state()['sim_time_s'] > sim_before_reset      # the simulation carried on
    assert not rig.state()['driving']                         # a rebooted board: motors off
    assert proc.alive()


def test_the_firmware_watchdog_stops_the_motors_when_the_driver_is_killed(fil_graph):
    probe, proc, rig = fil_graph
    # One command, right after the reset of the previous test: the motors it arms stay on
    # (the link's post-reset disarm never overtakes it) for 0.3 s of firmware time.
    probe.command(True, 2.0, 1.0)

    def flapping():
        st = rig.state()
        if not st['driving']:
            return None
        since = st['sim_time_s'] - st['driving_since_sim_s']
        return st if since > 0.3 and probe.latest().motors_enabled else None
    # The precondition, not the claim: the firmware driving with the driver alive. A host
    # stall longer than the watchdog's 300 ms (seen once in CI, 171 ms after arming) trips it
    # legitimately and latches the stop; then re-arm and command again (at most twice more),
    # saying so.
    tries = []
    for attempt in range(3):
        try:
            wait_until(flapping, 8.0, interval_s=0.05, what='the firmware driving the motors')
            break
        except TimeoutError as exc:
            status = probe.latest()
            tries.append(f'{exc}\nrig: {rig.state()}\nRigStatus: {status}')
            if attempt == 2 or status is None or not status.stop_latched:
                pytest.fail('\n'.join(tries) + f'\ndriver output:\n{proc.output()[-3000:]}')
            print(f'\nattempt {attempt + 1}: the stop latched before the kill '
                  f'({status.last_error}): re-armed')
            assert probe.trigger(full(ARM)).success
            probe.command(True, 2.0, 1.0)
    os.kill(proc.proc.pid, signal.SIGKILL)   # the driver only: no close(), no SetEnable(0)
    at_kill = rig.state()                    # firmware time just after the kill
    assert at_kill['driving'], 'the motors stopped before the driver was killed'
    sim_kill = at_kill['sim_time_s']
    # The rig outlives its parent by 1 s; the watchdog trips 300 ms of firmware time after
    # the last heartbeat. That heartbeat left the driver up to heartbeat_period_s (0.1 s) before
    # the kill on a quiet machine, but on this VM a thread can wake 0.1-0.2 s late, so the
    # stop can come sooner than 0.2 s after the kill: what the firmware guarantees is that the
    # motors ran until the kill and stop within 300 ms + one (late) heartbeat period after it.
    state = wait_until(lambda: (lambda s: s if not s['driving'] else None)(rig.state()), 1.0,
                       what='the firmware watchdog stopping the motors')
    stopped_after = state['stopped_at_sim_s'] - sim_kill
    assert 0.0 < stopped_after < 0.45, stopped_after
    print(f'\nmotors stopped {stopped_after * 1e3:.0f} ms of firmware time after the kill')
