"""MotorSupervisor on a fake clock and a fake link: the driver's motor safety without ROS.

Every time is an argument (``now``), the link is a recording fake: these run in milliseconds
what tests/test_driver_node.py and test_driver_node_robustness.py check through processes.
"""

from __future__ import annotations

import math

import pytest

from batwing_driver import protocol as proto
from batwing_driver.commands import CommandLimits, CommandRequest, NackReport
from batwing_driver.link import EventKind, LinkEvent, LinkState
from batwing_driver.supervisor import (ARM_GRACE_S, LinkView, MotorSupervisor,
                                       PublicationGaps)
from batwing_common.topics import STOP, full


class FakeLink:
    def __init__(self) -> None:
        self.state = LinkState.UP
        self.status: proto.Status | None = None
        self.trips = 0
        self.sent: list[proto.Frame] = []
        self.ok = True
        self.seq = 0
        self.lines: list[tuple[str, str]] = []
        self.status_us = 0

    def send(self, frame: proto.Frame) -> bool:
        if self.ok:
            self.sent.append(frame)
        return self.ok

    def next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def view(self) -> LinkView:
        return LinkView(self.state, self.status, self.trips)

    def log(self, level: str, line: str) -> None:
        self.lines.append((level, line))

    def report(self, enabled: bool, duty: float = 0.3, setpoint_hz: float = 0.0) -> None:
        """A new Status frame from the device."""
        self.status_us += 100_000
        self.status = proto.Status(
            device_time_us=self.status_us, enabled=enabled, frequency_cmd_hz=setpoint_hz,
            frequency_meas_hz=setpoint_hz, duty=duty, watchdog_tripped=False,
            watchdog_trips=0, rx_errors=0, flags=0, frequency_setpoint_hz=setpoint_hz)

    def names(self) -> list[str]:
        return [type(f).__name__ + (f'({f.enable})' if isinstance(f, proto.SetEnable) else '')
                for f in self.sent]

    def warnings(self, *words: str) -> list[str]:
        return [ln for lv, ln in self.lines if lv == 'warning' and all(w in ln for w in words)]


LIMITS = CommandLimits(max_frequency_hz=5.0, max_ramp_rate_hz_per_s=10.0)


def _sup(link: FakeLink, min_interval_s: float = 0.0, max_duty: float = 0.95):
    return MotorSupervisor(LIMITS, max_duty, '/dev/ttyFAKE', link.send, link.next_seq,
                           link.view, link.log, min_interval_s=min_interval_s)


def flap(f: float = 2.0, ramp: float = 0.5, enable: bool = True) -> CommandRequest:
    return CommandRequest(enable, f, ramp)


def test_a_fresh_supervisor_is_not_latched_and_arms_on_the_first_command():
    link = FakeLink()
    sup = _sup(link)
    assert not sup.snapshot().latched
    sup.command(flap(), 0.0)
    assert link.names() == ['SetEnable(True)', 'SetFrequency']
    s = sup.snapshot()
    assert s.armed and s.commanded_hz == 2.0 and s.rejected == 0 and s.forwarded == 1
    link.report(True, setpoint_hz=1.0)
    sup.command(flap(2.5, 1.0), 0.1)                   # armed: the frequency alone
    assert link.names()[-1] == 'SetFrequency' and len(link.sent) == 3


@pytest.mark.parametrize('req, words', [
    (flap(math.nan), 'not finite'), (flap(6.0, 2.0), 'max_frequency_hz'),
    (flap(4.0, 0.1), 'max_ramp_rate_hz_per_s'), (flap(0.0), 'must be > 0'),
    (flap(2.0, -1.0), 'negative'),
])
def test_a_bad_command_is_refused_counted_and_never_sent(req, words):
    link = FakeLink()
    sup = _sup(link)
    sup.command(req, 0.0)
    assert link.sent == []
    s = sup.snapshot()
    assert s.rejected == 1 and words in s.last_error and 'flap command rejected' in s.last_error
    assert len(link.warnings('flap command rejected', words)) == 1


def test_a_command_while_the_link_is_not_up_is_refused():
    link = FakeLink()
    link.state = LinkState.DOWN
    sup = _sup(link)
    sup.command(flap(), 0.0)
    assert link.sent == [] and 'link DOWN' in sup.snapshot().last_error


def test_a_failed_write_rolls_the_state_back():
    link = FakeLink()
    sup = _sup(link)
    link.ok = False
    sup.command(flap(), 0.0)
    s = sup.snapshot()
    assert not s.armed and s.commanded_hz == 0.0 and s.rejected == 1
    assert 'write to /dev/ttyFAKE failed' in s.last_error
    link.ok = True
    sup.command(flap(), 1.0)                           # still disarmed: arms first
    assert link.names() == ['SetEnable(True)', 'SetFrequency']


def test_a_nack_disarms_once_per_cmd_seq_and_names_the_command():
    link = FakeLink()
    sup = _sup(link)
    sup.command(flap(), 0.0)
    freq = link.sent[-1]
    rep = NackReport(freq.cmd_seq, repr(freq), 'OUT_OF_RANGE')
    sup.nack(rep, 0.01)
    sup.nack(rep, 0.11)                                # the link's resent copy
    s = sup.snapshot()
    assert s.device_rejected == 1 and not s.armed and s.commanded_hz == 0.0
    assert 'device refused SetFrequency(2 Hz, ramp 0.5 s)' in s.last_error
    assert 'firmware stopped the motors' in s.last_error
    assert len(link.warnings('device refused')) == 1
    sup.command(flap(), 1.0)
    assert link.names()[-2:] == ['SetEnable(True)', 'SetFrequency']   # re-arms first


def test_a_nack_older_than_a_later_enable_keeps_the_armed_view():
    link = FakeLink()
    sup = _sup(link)
    sup.command(flap(), 0.0)
    old = link.sent[-1]
    sup.command(flap(0.0, 0.0, enable=False), 0.05)     # disarm
    sup.command(flap(), 0.1)                            # arms again: SetEnable(true) newer
    sup.nack(NackReport(old.cmd_seq, repr(old), 'NOT_ENABLED'), 0.12)
    s = sup.snapshot()
    assert s.armed and s.commanded_hz == 2.0 and 're-arms them' in s.last_error


def test_a_ramped_stop_disarms_when_the_ramp_has_ended():
    link = FakeLink()
    sup = _sup(link)
    sup.command(flap(), 0.0)
    link.report(True, setpoint_hz=2.0)
    sup.command(flap(0.0, 1.0, enable=False), 1.0)
    assert isinstance(link.sent[-1], proto.SetFrequency) and link.sent[-1].frequency_hz == 0.0
    sup.tick(1.9)
    assert sup.snapshot().armed                         # still ramping down
    sup.tick(2.0)
    assert link.names()[-1] == 'SetEnable(False)' and not sup.snapshot().armed


def test_a_disabled_device_is_believed_only_after_the_arming_grace():
    link = FakeLink()
    sup = _sup(link)
    sup.command(flap(), 0.0)
    link.report(False)                                  # a status from before the arming?
    sup.tick(ARM_GRACE_S / 2)
    assert sup.snapshot().armed
    link.report(False)
    sup.tick(ARM_GRACE_S + 0.01)
    assert not sup.snapshot().armed and sup.snapshot().commanded_hz == 0.0


def test_the_stop_latches_until_arm():
    link = FakeLink()
    sup = _sup(link)
    sup.command(flap(), 0.0)
    assert sup.stop(1.0, f'{full(STOP)} called')
    assert link.names()[-1] == 'SetEnable(False)'
    s = sup.snapshot()
    assert s.latched and s.latch_reason == f'{full(STOP)} called' and not s.armed
    n = len(link.sent)
    for k in range(5):                                  # a profile's resends: all refused
        sup.command(flap(), 1.2 + k)
    assert len(link.sent) == n
    s = sup.snapshot()
    assert s.refused_latched == 5 and s.rejected == 5
    assert 'stop latched (/batwing/stop called): call /batwing/arm' in s.last_error
    sup.command(flap(0.0, 0.0, enable=False), 7.0)      # a stop is still accepted
    assert link.names()[-1] == 'SetEnable(False)'
    assert 'was set by: /batwing/stop called' in sup.arm(8.0)
    assert not sup.snapshot().latched
    assert len(link.sent) == n + 1                      # arm itself sends nothing
    sup.command(flap(), 9.0)
    assert link.names()[-2:] == ['SetEnable(True)', 'SetFrequency']
    assert 'not latched' in sup.arm(10.0)


def test_the_duty_guard_stops_and_latches_on_two_status_frames():
    link = FakeLink()
    sup = _sup(link, max_duty=0.05)
    sup.command(flap(), 0.0)
    link.report(True, duty=0.5)
    sup.tick(0.1)
    sup.tick(0.15)                                      # the same frame: counted once
    assert sup.snapshot().duty_stops == 0 and link.names()[-1] == 'SetFrequency'
    link.report(True, duty=0.04)                        # back under: the count restarts
    sup.tick(0.2)
    link.report(True, duty=0.5)
    sup.tick(0.3)
    link.report(True, duty=-0.5)
    sup.tick(0.4)
    s = sup.snapshot()
    assert s.duty_stops == 1 and s.latched and link.names()[-1] == 'SetEnable(False)'
    assert 'above max_duty 0.05' in s.last_error and 'motors stopped' in s.last_error
    assert len(link.warnings('motors stopped: duty -0.5 above max_duty 0.05')) == 1
    assert s.rejected == 0


def test_a_watchdog_trip_latches_but_not_one_from_before_the_first_status():
    link = FakeLink()
    link.trips = 2                                      # an earlier session's trips
    sup = _sup(link)
    link.report(False)
    sup.tick(0.0)
    assert not sup.snapshot().latched
    sup.command(flap(), 0.1)
    link.trips = 3                                      # the firmware tripped now
    link.report(False)
    sup.tick(1.0)
    s = sup.snapshot()
    assert s.latched and 'watchdog tripped' in s.latch_reason and not s.armed
    assert link.names()[-1] == 'SetEnable(False)'


def test_a_flood_is_coalesced_at_a_bounded_rate_and_the_latest_wins():
    link = FakeLink()
    sup = _sup(link, min_interval_s=0.02)
    n = 5000
    freqs = [2.0 + 0.5 * ((k * 7919) % 1000) / 1000.0 for k in range(n)]
    for k, f in enumerate(freqs):                       # 5,000 commands in 1 s
        now = k / 5000.0
        link.report(True, setpoint_hz=2.0)
        sup.command(flap(f, 1.0), now)
        if k % 50 == 0:
            sup.flush(now)
    sup.flush(2.0)                                      # the command timer's next slot
    s = sup.snapshot()
    assert s.received == n
    assert s.forwarded <= 1 + 1.0 / 0.02 + 1
    assert s.forwarded + s.coalesced == n and s.rejected == 0
    last = link.sent[-1]
    assert isinstance(last, proto.SetFrequency) and last.frequency_hz == freqs[-1]
    assert len([ln for _, ln in link.lines if 'coalescing' in ln]) == 1


def test_a_stop_drops_a_command_waiting_for_its_slot():
    link = FakeLink()
    sup = _sup(link, min_interval_s=0.02)
    sup.command(flap(), 0.0)
    sup.command(flap(2.5, 1.0), 0.001)                  # waits for its slot
    sup.stop(0.002, f'{full(STOP)} called')
    sup.flush(1.0)
    assert link.names()[-1] == 'SetEnable(False)'


def test_link_events_disarm_the_view_and_name_the_fault():
    link = FakeLink()
    sup = _sup(link)
    sup.command(flap(), 0.0)
    sup.link_event(LinkEvent(EventKind.STATE, 'link UP -> DOWN (x)', LinkState.DOWN,
                             LinkState.UP))
    assert not sup.snapshot().armed and sup.snapshot().latched   # lost while armed
    sup.link_event(LinkEvent(EventKind.ERROR, 'device path x does not exist'))
    assert sup.snapshot().last_error == 'device path x does not exist'
    sup.arm(0.5)
    sup.command(flap(), 1.0)
    sup.link_event(LinkEvent(EventKind.STATE, 'link CONNECTING -> UP (x)', LinkState.UP,
                             LinkState.CONNECTING))
    assert sup.snapshot().armed                         # UP itself changes nothing
    sup.link_event(LinkEvent(EventKind.RESET, 'board reset'))
    s = sup.snapshot()
    assert not s.armed and s.latched and 'board reset' in s.last_error    # reset while armed
    sup.link_event(LinkEvent(EventKind.RESET, 'board reset again'))
    assert sup.snapshot().last_error == 'board reset again'              # disarmed: no latch


def test_publication_gaps_count_only_a_single_publishers_holes():
    g = PublicationGaps()
    assert [g.observe(s, 1) for s in (1, 2, 5, 6, 10)] == [0, 0, 2, 0, 3]
    assert g.lost == 5
    assert g.observe(20, 2) == 0 and g.observe(30, 2) == 0      # two publishers: unknown
    assert g.observe(31, 1) == 0 and g.observe(33, 1) == 1      # one again: fresh start
    assert g.observe(None, 1) == 0 and g.observe(40, 1) == 0    # no number from the RMW
    assert g.observe(3, 1) == 0                                 # a restarted publisher
    assert g.lost == 6


def test_waiting_says_when_the_command_timer_is_needed():
    link = FakeLink()
    sup = _sup(link, min_interval_s=0.02)
    link.report(True, setpoint_hz=2.0)
    sup.command(flap(2.0, 1.0), 0.0)                    # its slot is free: forwarded at once
    assert not sup.waiting
    sup.command(flap(2.5, 1.0), 0.005)                  # within the interval: waits
    assert sup.waiting
    assert sup.flush(0.01) is True                      # not its slot yet: still waiting
    assert sup.flush(0.03) is False and not sup.waiting
    assert isinstance(link.sent[-1], proto.SetFrequency) and link.sent[-1].frequency_hz == 2.5


# ------------------------------------------------------------- issue #24: a stop always stops
MALFORMED_STOPS = [
    (flap(math.nan, 0.0, enable=False), ['frequency_hz nan'], 0.0),
    (flap(math.inf, 0.5, enable=False), ['frequency_hz inf'], 0.5),
    (flap(-1.0, 0.5, enable=False), ['frequency_hz -1.0'], 0.5),
    (flap(0.0, math.nan, enable=False), ['ramp_s nan'], 0.0),
    (flap(0.0, -1.0, enable=False), ['ramp_s -1.0'], 0.0),
    (flap(0.0, 100.0, enable=False), ['ramp_s 100.0', 'longest ramp'], 0.0),
    (flap(math.nan, math.inf, enable=False), ['frequency_hz nan', 'ramp_s inf'], 0.0),
]


def _flapping(min_interval_s: float = 0.0) -> tuple[FakeLink, MotorSupervisor]:
    link = FakeLink()
    sup = _sup(link, min_interval_s=min_interval_s)
    sup.command(flap(2.0, 0.5), 0.0)
    link.report(True, setpoint_hz=2.0)
    sup.tick(0.05)
    assert sup.snapshot().armed
    return link, sup


def _stopped_as(link: FakeLink, sup: MotorSupervisor, ramp_s: float, now: float) -> None:
    """The stop went out with ``ramp_s`` (0: SetEnable(false) at once) and disarms."""
    if ramp_s == 0.0:
        assert link.names()[-1] == 'SetEnable(False)'
        assert not sup.snapshot().armed
    else:
        last = link.sent[-1]
        assert isinstance(last, proto.SetFrequency), link.names()
        assert (last.frequency_hz, last.ramp_s) == (0.0, ramp_s)
        sup.tick(now + ramp_s)
        assert link.names()[-1] == 'SetEnable(False)' and not sup.snapshot().armed
    assert sup.snapshot().commanded_hz == 0.0


@pytest.mark.parametrize('req, words, ramp_s', MALFORMED_STOPS)
def test_a_malformed_stop_stops_with_the_valid_ramp_or_at_once(req, words, ramp_s):
    link, sup = _flapping()
    sup.command(req, 1.0)
    _stopped_as(link, sup, ramp_s, 1.0)
    s = sup.snapshot()
    assert s.rejected == 0 and s.forwarded == 2
    lines = [ln for _, ln in link.lines if 'ignored' in ln]
    assert len(lines) == 1 and all(w in lines[0] for w in words), link.lines
    assert 'enable=False' in lines[0]
    assert not link.warnings('flap command rejected')


def test_a_well_formed_stop_logs_nothing_ignored():
    link, sup = _flapping()
    sup.command(flap(9.0, 0.0, enable=False), 1.0)     # a stop's frequency is never used
    _stopped_as(link, sup, 0.0, 1.0)
    assert not [ln for _, ln in link.lines if 'ignored' in ln]


def test_a_malformed_stop_waiting_for_its_slot_stops_when_the_slot_comes():
    link, sup = _flapping(min_interval_s=0.02)
    sup.command(flap(2.5, 1.0), 1.0)                    # forwarded at once
    sup.command(flap(math.nan, math.nan, enable=False), 1.005)     # waits for its slot
    assert sup.waiting and link.names()[-1] == 'SetFrequency'
    assert sup.flush(1.03) is False
    _stopped_as(link, sup, 0.0, 1.03)
    assert sup.snapshot().rejected == 0


def test_a_malformed_stop_while_latched_stops():
    link, sup = _flapping()
    sup.stop(1.0, f'{full(STOP)} called')
    n = len(link.sent)
    sup.command(flap(math.nan, 70.0, enable=False), 2.0)
    assert len(link.sent) == n + 1 and link.names()[-1] == 'SetEnable(False)'
    s = sup.snapshot()
    assert s.rejected == 0 and s.latched and s.refused_latched == 0


@pytest.mark.parametrize('state', [LinkState.DOWN, LinkState.TIMEOUT, LinkState.CONNECTING])
def test_a_stop_while_the_link_is_not_up_is_attempted_and_disarms_the_view(state):
    link, sup = _flapping()
    sup.command(flap(0.0, 1.0, enable=False), 0.5)      # a ramped stop under way
    assert sup.snapshot().armed
    link.state = state
    link.ok = False                                     # no port: nothing can be written
    sup.command(flap(math.nan, 0.5, enable=False), 1.0)
    s = sup.snapshot()
    assert not s.armed and s.commanded_hz == 0.0 and s.rejected == 0
    assert f'link {state.name}' in s.last_error and 'watchdog' in s.last_error
    assert len(link.warnings(f'link {state.name}', 'frequency_hz nan')) == 1
    link.ok = True
    link.state = LinkState.UP
    n = len(link.sent)
    sup.tick(2.0)                                       # the cancelled ramp sends nothing
    assert len(link.sent) == n


# ----------------------------------------- issue #24: no automatic restart after a lost link
def _link(state: LinkState, previous: LinkState) -> LinkEvent:
    return LinkEvent(EventKind.STATE, f'link {previous.name} -> {state.name} (x)', state,
                     previous)


@pytest.mark.parametrize('lost', [LinkState.TIMEOUT, LinkState.DOWN])
def test_a_link_lost_while_armed_latches_the_stop(lost):
    link, sup = _flapping()
    sup.link_event(_link(lost, LinkState.UP))
    s = sup.snapshot()
    assert s.latched and not s.armed and s.latch_count == 1
    assert f'link lost (UP -> {lost.name})' in s.latch_reason
    assert len(link.warnings('stop latched', 'link lost')) == 1
    link.state = LinkState.CONNECTING
    sup.link_event(_link(LinkState.CONNECTING, lost))
    link.state = LinkState.UP
    sup.link_event(_link(LinkState.UP, LinkState.CONNECTING))
    sup.link_event(LinkEvent(EventKind.CONNECTED, 'connected to x'))
    n = len(link.sent)
    for k in range(3):                                  # the profile's 1 Hz resend
        sup.command(flap(2.0, 0.5), 2.0 + k)
    assert len(link.sent) == n and sup.snapshot().refused_latched == 3
    assert 'call /batwing/arm' in sup.snapshot().last_error
    sup.arm(6.0)
    sup.command(flap(2.0, 0.5), 7.0)
    assert link.names()[-2:] == ['SetEnable(True)', 'SetFrequency']


def test_a_link_lost_during_a_ramped_stop_latches():
    link, sup = _flapping()
    sup.command(flap(0.0, 2.0, enable=False), 1.0)      # ramping down: still turning
    sup.link_event(_link(LinkState.TIMEOUT, LinkState.UP))
    assert sup.snapshot().latched


def test_a_link_lost_while_disarmed_does_not_latch():
    """Nothing was running: nothing can restart (a fresh start, an idle unplug)."""
    link = FakeLink()
    sup = _sup(link)
    sup.link_event(_link(LinkState.CONNECTING, LinkState.DOWN))     # a fresh start
    sup.link_event(_link(LinkState.UP, LinkState.CONNECTING))
    sup.link_event(_link(LinkState.DOWN, LinkState.UP))             # idle unplug
    assert not sup.snapshot().latched
    sup.command(flap(), 1.0)
    sup.command(flap(0.0, 0.0, enable=False), 2.0)                  # stopped on purpose
    sup.link_event(_link(LinkState.TIMEOUT, LinkState.UP))
    assert not sup.snapshot().latched


def test_a_board_reset_while_armed_latches_and_one_while_disarmed_does_not():
    link = FakeLink()
    sup = _sup(link)
    sup.link_event(LinkEvent(EventKind.RESET, 'board reset'))
    assert not sup.snapshot().latched
    link, sup = _flapping()
    sup.link_event(LinkEvent(EventKind.RESET, 'board reset (hello while up)'))
    s = sup.snapshot()
    assert s.latched and 'board reset' in s.latch_reason and not s.armed
