"""driver_node as a real process on the hardware-free rig's pty: device NACKs, superseded
commands, the bad flap commands tests/test_driver_node.py does not cover, the duty guard.

- NOT_ENABLED: the rig's firmware watchdog is set to 50 ms while the driver's heartbeat is
  250 ms, so the firmware disarms itself right after each arming, behind the driver's back
  (RigStatus ignores a disabled status for 0.5 s after arming). A flap command sent then goes
  out as SetFrequency alone and the firmware answers NOT_ENABLED: the test repeats until the
  driver has sent such a command (seen in its log line), then checks the reaction.
- commands_superseded: the rig goes silent (it still obeys, its replies are dropped), so two
  flap commands in a row leave unanswered motor commands that the next one supersedes.
- The parser of the link's NACK report is pinned against a real SerialLink on a pty.

Domains: BATWING_TEST_DOMAIN_BASE + BATWING_TEST_DOMAIN_SPAN - 1, - 2, - 3 (the top of the
range; conftest's ``domain_id`` counts up from the base).
"""

from __future__ import annotations

import math
import re
import tempfile
import threading
import time

import pytest

from batwing_common import limits
from batwing_driver import protocol as proto
from batwing_driver.commands import (CMD_SEQ_MODULUS, describe_frame, nack_report,
                                     seq_after)
from batwing_driver.config import PARAMS as DRIVER_PARAMS
from batwing_driver.link import LinkConfig, SerialLink
from batwing_driver.rig_process import RigProcess

from batwing_testing import (GraphProbe, NodeProcess, new_domain_id, period_bound_s, ros_env,
                             spec_default, wait_until)
from batwing_common.topics import ARM, full
from batwing_common.stamps import stamp_s
from batwing_common.link_state import LinkState

pytestmark = pytest.mark.slow     # a driver_node process per graph, ~30 s

RATE_HZ = 500
#: driver_node's RigStatus period (status_rate_hz): the status waits derive from it
STATUS_PERIOD_S = 1.0 / spec_default(DRIVER_PARAMS, 'status_rate_hz')
DIAG_NAME = 'batwing_driver: rig link'
_DOMAINS = {k: new_domain_id() for k in (1, 2, 3)}     # the module's graphs


def _domain(k: int) -> int:
    return _DOMAINS[k]


# ------------------------------------------------------------------------- ROS-free parts
def test_seq_after_wraps_at_16_bits():
    assert seq_after(5, 4) and not seq_after(4, 5) and not seq_after(7, 7)
    assert seq_after(2, CMD_SEQ_MODULUS - 3)          # issued after the wrap
    assert not seq_after(CMD_SEQ_MODULUS - 3, 2)


def test_describe_frame_names_the_command_and_its_values():
    assert describe_frame(proto.SetFrequency(3, 2.5, 1.0)) == 'SetFrequency(2.5 Hz, ramp 1 s)'
    assert describe_frame(proto.SetDuty(4, -0.25)) == 'SetDuty(-0.25)'
    assert describe_frame(proto.SetEnable(5, True)) == 'SetEnable(true)'


def test_the_links_nack_report_names_the_refused_command(tmp_path):
    """The link hands each device Nack and the refused frame to on_nack (a real link)."""
    events: list[object] = []
    lock = threading.Lock()

    def on_nack(nack: proto.Nack, refused: proto.Frame | None) -> None:
        with lock:
            events.append(nack_report(nack, refused))
    with RigProcess(['--rate', '100'], directory=str(tmp_path)) as rig:
        link = SerialLink(LinkConfig(port=rig.port, sample_rate_hz=100), lambda s: None,
                          on_nack=on_nack)
        link.start()
        try:
            wait_until(link.is_up, 20.0, what='link UP')  # first rig of a run: numba compiles
            freq = proto.SetFrequency(link.next_cmd_seq(), 2.0, 0.5)   # motors are disarmed
            assert link.send(freq)
            wait_until(lambda: events, 3.0, what='the NOT_ENABLED nack')
            rate = proto.SetSampleRate(link.next_cmd_seq(), 5)      # below the 10 Hz floor
            assert link.send(rate)
            wait_until(lambda: len(events) >= 2, 3.0, what='the OUT_OF_RANGE nack')
        finally:
            link.close()
    first, second = events[:2]
    assert first is not None and second is not None, events
    assert first.cmd_seq == freq.cmd_seq and first.not_enabled and 'SetFrequency' in first.command
    assert second.error == 'OUT_OF_RANGE' and not second.not_enabled
    assert second.cmd_seq == rate.cmd_seq and 'SetSampleRate' in second.command


# ----------------------------------------------------------------------------- the graphs
def _fresh_status(probe: GraphProbe):
    """A RigStatus published after now (it reflects every command handled before)."""
    t = time.time() + 0.05
    return probe.wait_status(lambda s: stamp_s(s.header.stamp) > t,
                             period_bound_s(STATUS_PERIOD_S, 2), 'a fresh RigStatus')


def _rearm(g: Graph):
    """Once the driver has seen every trip of the rig's watchdog (each latches its stop),
    clear the latch with /batwing/arm; the first fresh RigStatus that shows it clear."""
    trips = g.firmware()['watchdog_trips_total']
    st = g.probe.wait_status(lambda s: s.watchdog_trips >= trips, 3.0, 'every trip seen')
    st = _fresh_status(g.probe)        # the tick that saw the last trip has latched
    if not st.stop_latched:
        return st
    assert g.probe.trigger(full(ARM)).success
    t = time.time()
    return g.probe.wait_status(lambda s: stamp_s(s.header.stamp)
                               > t and not s.stop_latched, 3.0, 'the latch cleared')



class Probe(GraphProbe):
    """RigStatus, /diagnostics, flap commands: an rclpy node of the test, spun in a thread."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, 'driver_robustness_probe')
        self.n_status = 0
        self.subscribe_diagnostics(lambda name: name == DIAG_NAME)
        self.spin_in_thread()

    def _record_status(self, msg: object) -> None:
        self.n_status += 1


class Graph:
    """A rig started by the test, driver_node on its port, a probe."""

    def __init__(self, domain_id: int, log_dir, rig_args: list[str],
                 params: dict[str, object]) -> None:
        self.rig = RigProcess(['--rate', str(RATE_HZ), *rig_args],
                              directory=tempfile.mkdtemp(prefix='bw-rig-'))
        self.probe = Probe(domain_id)
        self.proc = NodeProcess('batwing_driver', 'driver_node', ros_env(domain_id), log_dir,
                                params={'port': self.rig.port, 'sample_rate_hz': RATE_HZ,
                                        **params})
        try:
            self.probe.wait_status(lambda s: s.link_state == LinkState.UP, 60.0, 'driver link UP')
        except BaseException:
            self.close()
            raise

    def lines(self, *words: str) -> list[str]:
        return [ln for ln in self.proc.output().splitlines() if all(w in ln for w in words)]

    def flap_lines(self) -> list[str]:
        return self.lines('flap command: enable=')

    def next_flap_line(self, n_before: int, timeout_s: float = 5.0) -> str:
        lines = wait_until(lambda: self.flap_lines()[n_before:], timeout_s,
                           what='the driver logging the flap command')
        assert len(lines) == 1, lines
        return lines[0]

    def firmware(self) -> dict:
        return self.rig.state()['firmware']

    def close(self) -> None:
        if self.proc.alive():
            self.proc.stop()
        self.probe.close()
        self.rig.stop()


@pytest.fixture(scope='module')
def lapsing(tmp_path_factory):
    """Firmware watchdog 50 ms, driver heartbeat 250 ms: the rig disarms itself at once.
    Firmware frequency limit 3 Hz, under the driver's max_frequency_hz (6 Hz)."""
    g = Graph(_domain(1), tmp_path_factory.mktemp('driver-lapsing'),
              ['--watchdog', '0.05', '--max-frequency', '3.0'], {'heartbeat_period_s': 0.25})
    yield g
    g.close()


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    """An ordinary rig; the driver tolerates 5 s of silence (the rig's 'silent' fault)."""
    g = Graph(_domain(2), tmp_path_factory.mktemp('driver-robust'), [],
              {'silence_timeout_s': 5.0})
    yield g
    g.close()


@pytest.mark.ros
def test_a_not_enabled_nack_disarms_the_driver_at_once_and_needs_a_new_enable(lapsing):
    g = lapsing
    probe = g.probe
    # Repeat until the driver, still counting the motors armed, sends SetFrequency alone: the
    # second command must come after the firmware's trip and before the driver's next status
    # tick sees it (the trip then latches the driver's stop, and the command is refused:
    # /batwing/arm, and again).
    line = ''
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        before = _rearm(g).rejected_commands
        trips = g.firmware()['watchdog_trips_total']
        n = len(g.flap_lines())
        probe.command(True, 2.0, 0.5)
        line = g.next_flap_line(n)
        assert line.endswith('-> SetEnable, SetFrequency'), line
        # Armed: the firmware's 50 ms watchdog disarms it before the next heartbeat.
        wait_until(lambda t=trips: g.firmware()['watchdog_trips_total'] > t, 3.0,
                   what='the rig disarming itself')
        n = len(g.flap_lines())
        n_latched = len(g.lines('flap command rejected', 'stop latched'))
        probe.command(True, 2.0, 0.5)
        wait_until(lambda n=n, m=n_latched: g.flap_lines()[n:] or
                   g.lines('flap command rejected', 'stop latched')[m:], 5.0,
                   what='the driver acting on the command')
        lines = g.flap_lines()[n:]
        if lines and lines[0].endswith('-> SetFrequency'):
            line = lines[0]
            break
    else:
        pytest.fail(f'the driver never sent SetFrequency alone; last: {line}')
    nack_lines = wait_until(lambda: g.lines('device refused', 'NOT_ENABLED'), 3.0,
                            what='the log line')
    assert len(nack_lines) == 1, nack_lines
    assert 'SetFrequency(2 Hz, ramp 0.5 s)' in nack_lines[0] and 'enable=true' in nack_lines[0]
    # (RigStatus.last_error may name the trip's latch instead, set at the next status tick:
    # that the NACK's line and the disarmed view are set together is test_supervisor's.)
    st = _fresh_status(probe)
    assert st.commanded_frequency_hz == 0.0 and not st.motors_enabled, st
    assert st.rejected_commands == before + 1
    assert 'device refused command #' not in g.proc.output()      # not the link's raw line
    diag = probe.wait_diag(lambda d: int(d['commands_nacked']) >= 1, 3.0, 'nack counted')
    assert int(diag['commands_nacked']) == 1
    # Nothing re-arms the motors on its own (the refused command is not resent) ...
    n_status = probe.n_status
    wait_until(lambda: probe.n_status >= n_status + 5, period_bound_s(STATUS_PERIOD_S, 5),
               what='five more RigStatus')
    assert not g.firmware()['enabled'] and len(g.lines('NOT_ENABLED')) == 1
    # ... and the next flap command (once the trip's latch is cleared) arms them first.
    _rearm(g)
    trips = g.firmware()['watchdog_trips_total']
    n = len(g.flap_lines())
    probe.command(True, 2.0, 0.5)
    assert g.next_flap_line(n).endswith('-> SetEnable, SetFrequency')
    wait_until(lambda: g.firmware()['watchdog_trips_total'] > trips, 3.0,
               what='the rig armed (and its watchdog tripping)')
    assert g.proc.alive()


@pytest.mark.ros
def test_an_out_of_range_nack_disarms_the_driver_at_once(lapsing):
    """4 Hz passes the driver (5 Hz) but not the firmware (3 Hz): NACK OUT_OF_RANGE, and the
    firmware stops the motors; the driver's view follows in the same RigStatus."""
    g = lapsing
    probe = g.probe
    n = len(g.flap_lines())
    probe.command(False, 0.0, 0.0)                 # disarmed in the driver's view too
    assert g.next_flap_line(n).endswith('-> SetEnable')
    st0 = _rearm(g)                                # the last arming's trip latched
    n = len(g.flap_lines())
    n_nack = len(g.lines('device refused'))
    probe.command(True, 4.0, 1.0)
    assert g.next_flap_line(n).endswith('-> SetEnable, SetFrequency')
    st = probe.wait_status(lambda s: 'OUT_OF_RANGE' in s.last_error, 3.0,
                           'RigStatus naming the OUT_OF_RANGE refusal')
    assert st.commanded_frequency_hz == 0.0 and not st.motors_enabled, st
    assert 'device refused SetFrequency(4 Hz, ramp 1 s)' in st.last_error, st.last_error
    assert 'firmware stopped the motors' in st.last_error
    assert st.rejected_commands == st0.rejected_commands + 1
    lines = g.lines('device refused')[n_nack:]
    assert len(lines) == 1 and 'OUT_OF_RANGE' in lines[0], lines
    fw = g.firmware()
    assert not fw['enabled'] and fw['invalid_command']


@pytest.mark.ros
def test_diagnostics_report_superseded_commands(graph):
    g = graph
    probe = g.probe
    d0 = probe.wait_diag(lambda d: 'commands_superseded' in d, 5.0, 'commands_superseded')
    sup0, lost0 = int(d0['commands_superseded']), int(d0['commands_lost'])
    acks0 = int(d0['acks'])
    g.rig.command('silent')            # obeys, answers nothing: no Ack reaches the driver
    try:
        n = len(g.flap_lines())
        probe.command(True, 2.0, 0.5)   # SetEnable(true), then SetFrequency supersedes it
        assert g.next_flap_line(n).endswith('-> SetEnable, SetFrequency')
        probe.command(True, 2.5, 1.0)   # SetFrequency: supersedes the first one
        assert g.next_flap_line(n + 1).endswith('-> SetFrequency')
    finally:
        g.rig.command('talk')
    d = probe.wait_diag(lambda d: int(d['acks']) > acks0 and
                        int(d['commands_superseded']) >= sup0 + 1, 5.0,
                        'replies again, superseded commands counted')
    sup, lost = int(d['commands_superseded']) - sup0, int(d['commands_lost']) - lost0
    # The first SetFrequency is superseded by the second, unless the link gave it up first
    # (3 tries over 0.3 s of silence before the second command came).
    assert sup == 2 or (sup == 1 and lost >= 1), (sup, lost)
    fw = g.firmware()
    assert fw['enabled'] and fw['frequency_cmd_hz'] == pytest.approx(2.5)   # the newest won
    n = len(g.flap_lines())
    probe.command(False, 0.0, 0.0)
    g.next_flap_line(n)
    wait_until(lambda: not g.firmware()['enabled'], 3.0, what='motors stopped')


# Bad commands that tests/test_driver_node.py does not send (it covers NaN, inf and negative
# frequency and ramp, 0.5 Hz over max_frequency_hz, a 40 Hz/s ramp and enabling at 0 Hz).
# A malformed stop is not refused: it stops (tests/test_driver_stop_rules.py).
MORE_BAD_COMMANDS = [
    (True, -math.inf, 1.0, 'not finite'),
    (True, 2.0, math.inf, 'not finite'),
    (True, limits.MAX_FREQUENCY_HZ + 0.001, 1.0, 'max_frequency_hz'),  # just over the limit
    (True, 2.0, 66.0, 'longest ramp'),                     # over what the wire carries
    (True, 2.0, 0.19, 'max_ramp_rate_hz_per_s'),          # 10.5 Hz/s from 0 Hz
]


@pytest.mark.ros
def test_more_bad_commands_are_rejected_counted_logged_and_never_forwarded(graph):
    g = graph
    probe = g.probe
    st0 = probe.wait_status(lambda s: s.link_state == LinkState.UP and not s.motors_enabled, 5.0,
                            'link UP, motors off')
    before = st0.rejected_commands
    diag0 = probe.wait_diag(lambda d: 'rejected_commands' in d, 3.0, 'diagnostics')
    n_flap = len(g.flap_lines())
    n_rejected = len(g.lines('flap command rejected'))
    for k, (enable, f, ramp, words) in enumerate(MORE_BAD_COMMANDS, start=1):
        probe.command(enable, f, ramp)
        st = probe.wait_status(lambda s, k=k: s.rejected_commands >= before + k, 3.0,
                               f'rejection of {(enable, f, ramp)}')
        assert st.rejected_commands == before + k
        assert words in st.last_error and 'flap command rejected' in st.last_error, \
            (words, st.last_error)
    lines = g.lines('flap command rejected')[n_rejected:]
    assert len(lines) == len(MORE_BAD_COMMANDS), '\n'.join(lines)
    for line, (_, _, _, words) in zip(lines, MORE_BAD_COMMANDS):
        assert words in line, (words, line)
    assert len(g.flap_lines()) == n_flap                     # none was sent
    fw = g.firmware()
    assert not fw['enabled'] and fw['frequency_cmd_hz'] == 0.0
    r0 = int(diag0['rejected_commands'])
    diag = probe.wait_diag(lambda d: int(d['rejected_commands']) >= r0 + len(MORE_BAD_COMMANDS),
                           3.0,
                           'diagnostics rejected_commands')
    assert int(diag['rejected_commands']) == r0 + len(MORE_BAD_COMMANDS)
    assert int(diag['commands_nacked']) == int(diag0['commands_nacked'])


@pytest.mark.ros
def test_a_command_while_the_link_is_down_is_rejected_in_one_line(graph):
    g = graph
    probe = g.probe
    before = probe.latest()
    n_rejected = len(g.lines('flap command rejected'))
    n_flap = len(g.flap_lines())
    g.rig.command('unplug')
    try:
        probe.wait_status(lambda s: s.link_state == LinkState.DOWN, 3.0, 'LINK_DOWN after unplug')
        probe.command(True, 2.0, 0.5)
        st = probe.wait_status(lambda s: s.rejected_commands == before.rejected_commands + 1,
                               3.0, 'the command sent while down rejected')
    finally:
        g.rig.command('replug')
    assert 'link DOWN' in st.last_error and 'commands need LINK_UP' in st.last_error
    lines = g.lines('flap command rejected')[n_rejected:]
    assert len(lines) == 1 and 'link DOWN' in lines[0], lines
    assert len(g.flap_lines()) == n_flap
    probe.wait_status(lambda s: s.link_state == LinkState.UP, 3.0, 'LINK_UP after replug')
    assert not g.firmware()['enabled'] and not probe.latest().motors_enabled


@pytest.mark.ros
def test_a_device_duty_over_max_duty_stops_the_motors(tmp_path):
    """The rig's PWM clamp (1.0) above the driver's max_duty (0.05): the driver stops it."""
    g = Graph(_domain(3), tmp_path, ['--max-duty', '1.0'], {'max_duty': 0.05})
    try:
        n = len(g.flap_lines())
        g.probe.command(True, 2.0, 0.5)
        g.next_flap_line(n)
        st = g.probe.wait_status(lambda s: 'above max_duty' in s.last_error, 5.0,
                                 'RigStatus naming the duty stop')
        assert 'motors stopped' in st.last_error
        wait_until(lambda: not g.firmware()['enabled'], 2.0, what='the rig disarmed')
        fw = g.firmware()
        assert not fw['watchdog_tripped'] and not fw['invalid_command']   # by SetEnable(false)
        lines = g.lines('motors stopped: duty')
        assert len(lines) == 1, lines
        assert re.search(r'above max_duty 0\.05', lines[0]), lines[0]
        d = g.probe.wait_diag(lambda d: d.get('duty_limit_stops') == '1', 3.0,
                              'duty_limit_stops 1')
        assert d['rejected_commands'] == '0'
        assert d['stop_latched'] == 'True' and 'max_duty' in d['stop_latch_reason']
        g.probe.wait_status(lambda s: s.commanded_frequency_hz == 0.0 and
                            not s.motors_enabled and s.stop_latched, 3.0,
                            'RigStatus: stopped, latched')
    finally:
        g.close()
