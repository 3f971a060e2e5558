"""SerialLink against the hardware-free rig process, through a real pseudo-terminal.

One rig process and one link serve the module; each test injects one fault through the rig's
control socket and asserts the link's states and counters (as deltas) and the rig's own view.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import tty

import pytest

from batwing_driver import protocol as proto
from batwing_driver.link import EventKind, LinkConfig, LinkEvent, LinkState, SerialLink
from batwing_driver.rig_process import RigProcess
from batwing_testing import assert_throughout, hold, wait_until

pytestmark = pytest.mark.slow   # a hardware-free rig process per test, over a real pty


class Recorder:
    """Collects the link's samples and events (they arrive in the reader thread)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.seqs: list[int] = []
        self.stamps: list[float] = []
        self.devices: list[float] = []
        self.events: list[tuple[float, str, str]] = []
        self.states: list[tuple[float, str]] = []

    def on_samples(self, samples) -> None:
        with self.lock:
            for s in samples:
                self.seqs.append(s.sample.seq)
                self.stamps.append(s.host_time_s)
                self.devices.append(s.device_time_s)

    def on_event(self, event: LinkEvent) -> None:
        with self.lock:
            self.events.append((time.monotonic(), event.kind.value, event.message))
            if event.kind == EventKind.STATE:
                self.states.append((time.monotonic(), event.state.name))

    def count(self) -> int:
        with self.lock:
            return len(self.seqs)


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    directory = tmp_path_factory.mktemp('rig')
    with RigProcess(['--rate', '500'], directory=str(directory)) as proc:
        yield proc


@pytest.fixture(scope='module')
def link(rig):
    rec = Recorder()
    lnk = SerialLink(LinkConfig(port=rig.port, sample_rate_hz=500), rec.on_samples,
                     rec.on_event)
    lnk.rec = rec
    lnk.start()
    wait_until(lnk.is_up, 5.0, what='link UP')
    yield lnk
    lnk.close()


def _up(link, timeout_s: float = 3.0) -> None:
    wait_until(link.is_up, timeout_s, what='link UP')


def _samples_after(link, n: int, timeout_s: float = 3.0) -> None:
    start = link.rec.count()
    wait_until(lambda: link.rec.count() >= start + n, timeout_s, what=f'{n} more samples')


def _enable(link, frequency_hz: float = 2.0) -> None:
    assert link.send(proto.SetEnable(link.next_cmd_seq(), True))
    assert link.send(proto.SetFrequency(link.next_cmd_seq(), frequency_hz, 0.2))


def test_samples_flow_without_gaps_and_the_heartbeat_keeps_the_motors_on(link, rig):
    _up(link)
    before = link.stats()
    _enable(link)
    wait_until(lambda: rig.state()['firmware']['enabled'], 2.0, what='rig enabled')
    _samples_after(link, 750)            # 1.5 s at 500 Hz: longer than the 300 ms watchdog
    after = link.stats()
    assert after.sequence_gaps == before.sequence_gaps
    assert after.duplicate_samples == before.duplicate_samples
    fw = rig.state()['firmware']
    assert fw['enabled'] and not fw['watchdog_tripped'] and fw['since_rx_s'] < 0.25
    assert after.heartbeats_sent > before.heartbeats_sent
    assert after.hello is not None and after.hello.sample_rate_hz == 500
    with link.rec.lock:
        seqs = list(link.rec.seqs[-700:])
        stamps = list(link.rec.stamps[-700:])
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(steps) > 0.0                         # stamps increase
    assert sum(steps) / len(steps) == pytest.approx(0.002, rel=0.02)


def test_the_write_log_holds_each_sample_once_written_after_its_due_time(link, rig):
    """The rig's write log (bench/graph_timing.py splits the driver's latency there): every
    sample the link received, once, stamped when write() to the pty returned, which is at or
    after the sample's due time (boot + seq / rate) and in order."""
    _up(link)
    rig.command('write_log')                        # cleared
    _samples_after(link, 300)
    log = rig.command('write_log')['write_log']
    state = rig.state()
    seqs = [s for s, _ in log]
    assert len(seqs) >= 300 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    with link.rec.lock:
        received = set(link.rec.seqs)
    assert set(seqs[:-20]) <= received               # (the newest may still be in flight)
    t_boot = state['t_boot_monotonic']
    writes = [t for _, t in log]
    assert writes == sorted(writes)
    assert all(t * 1e-9 >= t_boot + s / 500 - 1e-6 for s, t in log)
    assert rig.command('write_log')['write_log'] != log     # the call cleared it


def test_garbage_bytes_are_skipped_counted_and_resynchronised(link, rig):
    _up(link)
    before = link.stats()
    rig.command('garbage 300')
    _samples_after(link, 100)
    after = link.stats()
    assert after.framing_errors + after.crc_errors > before.framing_errors + before.crc_errors
    assert after.bytes_discarded >= before.bytes_discarded + 250
    assert after.sequence_gaps == before.sequence_gaps        # clean junk: no sample lost
    assert after.state == LinkState.UP and after.reconnects == before.reconnects


def test_truncated_frames_lose_exactly_the_samples_the_rig_destroyed(link, rig):
    _up(link)
    before = link.stats()
    rig_before = rig.state()['counters']['samples_destroyed']
    for _ in range(3):
        rig.command('truncate')
        _samples_after(link, 20)
    rig.command('noise 40')
    _samples_after(link, 100)
    after = link.stats()
    destroyed = rig.state()['counters']['samples_destroyed'] - rig_before
    assert destroyed >= 3
    assert after.sequence_gaps - before.sequence_gaps == destroyed
    assert after.framing_errors + after.crc_errors >= \
        before.framing_errors + before.crc_errors + 3
    assert after.state == LinkState.UP and after.reconnects == before.reconnects


def test_unplug_and_replug_reconnects_within_a_second_with_motors_off(link, rig):
    _up(link)
    _enable(link, 2.5)
    wait_until(lambda: rig.state()['firmware']['enabled'], 2.0, what='rig enabled')
    before = link.stats()
    rig.command('unplug')
    wait_until(lambda: link.state == LinkState.DOWN, 2.0, what='link DOWN after unplug')
    # Without heartbeats the rig's watchdog stops the motors.
    wait_until(lambda: rig.state()['firmware']['watchdog_tripped'], 1.0, what='watchdog trip')
    hold(0.3, 'the cable stays unplugged a while')
    assert link.state == LinkState.DOWN
    t_replug = time.monotonic()
    rig.command('replug')
    wait_until(link.is_up, 1.0, what='link UP within 1 s of the replug')
    assert time.monotonic() - t_replug < 1.0
    after = link.stats()
    assert after.reconnects == before.reconnects + 1
    assert after.disconnects == before.disconnects + 1
    assert after.device_resets == before.device_resets
    _samples_after(link, 250)
    fw = rig.state()['firmware']
    assert not fw['enabled']                          # motors off until a new command
    wait_until(lambda: link.stats().watchdog_trips > before.watchdog_trips, 1.0,
             what='the trip reported in a status frame')


def test_board_reset_is_counted_and_the_stream_resumes(link, rig):
    _up(link)
    _enable(link)
    before = link.stats()
    rig.command('reset')
    wait_until(lambda: link.stats().device_resets == before.device_resets + 1, 2.0,
             what='device reset counted')
    _samples_after(link, 200)
    after = link.stats()
    assert after.state == LinkState.UP
    assert after.reconnects == before.reconnects      # same connection
    assert after.sequence_gaps == before.sequence_gaps  # a restart is not a gap
    with link.rec.lock:
        seqs = list(link.rec.seqs[-200:])
    assert seqs == list(range(seqs[0], seqs[0] + 200))
    assert not rig.state()['firmware']['enabled']


def test_a_command_sent_in_answer_to_a_reset_is_not_overtaken_by_the_disarm(link, rig):
    """After a board reset the link disarms the motors (SetEnable false); a command the host
    sends as soon as it learns of the reset (here: from the reset event itself, the earliest
    moment any other thread can react) must reach the device after that disarm, so that the
    motors it arms stay on and its SetFrequency is acked, not NACKed NOT_ENABLED."""
    _up(link)
    _enable(link)
    wait_until(lambda: rig.state()['firmware']['enabled'], 2.0, what='rig enabled')
    before = link.stats()
    sent: list[int] = []
    original = link._on_event

    def on_event(event: LinkEvent) -> None:
        original(event)
        if event.kind == EventKind.RESET and not sent:
            sent.append(link.stats().device_resets)
            _enable(link, 1.5)
    link._on_event = on_event
    try:
        rig.command('reset')
        wait_until(lambda: sent, 2.0, what='the reset event')
    finally:
        link._on_event = original
    assert sent == [before.device_resets + 1]      # the reset was visible when it was sent
    _samples_after(link, 250)                       # 0.5 s: past every retry (3 x 100 ms)
    fw = rig.state()['firmware']
    assert fw['enabled'], fw                        # the disarm did not overtake the command
    after = link.stats()
    assert after.nacks == before.nacks              # no SetFrequency NACKed NOT_ENABLED
    assert after.commands_lost == before.commands_lost
    assert after.device_resets == before.device_resets + 1
    assert link.send(proto.SetEnable(link.next_cmd_seq(), False))
    wait_until(lambda: not rig.state()['firmware']['enabled'], 2.0, what='rig disabled')


def test_silent_device_times_out_then_reconnects(link, rig):
    _up(link)
    before = link.stats()
    rig.command('silent 1.5')
    wait_until(lambda: link.state == LinkState.TIMEOUT, 1.5, what='LINK_TIMEOUT')
    t_timeout = time.monotonic()
    assert link.stats().timeouts == before.timeouts + 1
    wait_until(link.is_up, 3.0, what='link UP after the device talks again')
    assert time.monotonic() - t_timeout > 0.5        # it was silent, not a glitch
    after = link.stats()
    assert after.reconnects == before.reconnects + 1
    assert 'silent' in after.last_error
    _samples_after(link, 100)


@pytest.mark.parametrize('stall_s', [1.0, 2.5])
def test_a_frozen_rig_process_leaves_true_monotonic_stamps(link, rig, stall_s):
    """Issue #24 section 4: SIGSTOP of the rig for 1 s left a gap of 503 samples stamped 0.71 s
    apart (the mapping reset on the reconnection, and the emulator's device clock did not run
    on through its overrun skip). Now the device clock runs on, the reconnection keeps the
    mapping (diagnostics clock_continued), and the stamp step is the device's."""
    _up(link)
    _samples_after(link, 200)
    before = link.stats()
    with link.rec.lock:
        n0 = len(link.rec.seqs)
    os.kill(rig.proc.pid, signal.SIGSTOP)
    try:
        hold(stall_s, 'the rig frozen')
    finally:
        os.kill(rig.proc.pid, signal.SIGCONT)
    wait_until(lambda: link.stats().connections > before.connections, 5.0,
               what='the link reconnected')
    _samples_after(link, 500, timeout_s=5.0)
    after = link.stats()
    assert after.clock_continued == before.clock_continued + 1
    assert after.clock_resets == before.clock_resets
    with link.rec.lock:
        seqs, stamps = link.rec.seqs[n0 - 100:], link.rec.stamps[n0 - 100:]
        devices = link.rec.devices[n0 - 100:]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    offsets = [h - d for h, d in zip(stamps, devices)]
    # one offset before and after the stall (the fit's error, the drift over seconds)
    assert max(offsets) - min(offsets) < 5e-3, (min(offsets), max(offsets))
    # every step: the device time advances with the sequence number (a skip too), and the
    # stamps with the device time
    steps = [(seqs[i] - seqs[i - 1], devices[i] - devices[i - 1], stamps[i] - stamps[i - 1])
             for i in range(1, len(seqs))]
    assert all(d == pytest.approx(q / 500, abs=1e-4) for q, d, _ in steps), \
        [x for x in steps if x[0] != 1]
    assert all(h == pytest.approx(d, abs=5e-3) for q, d, h in steps if q > 1)
    assert sum(d for _, d, _ in steps) > stall_s        # the stall's time is in the stream


def test_a_missing_device_path_is_link_down_and_close_is_prompt(tmp_path):
    rec = Recorder()
    path = str(tmp_path / 'ttyNONE')
    lnk = SerialLink(LinkConfig(port=path), rec.on_samples, rec.on_event)
    lnk.start()
    assert_throughout(lambda: lnk.state == LinkState.DOWN, 0.3,
                      'link DOWN over three polls of the missing path')
    assert not lnk.send(proto.Heartbeat(1))
    errors = [m for _, kind, m in rec.events if kind == 'error']
    assert len(errors) == 1 and path in errors[0] and 'does not exist' in errors[0], errors
    assert lnk.stats().last_error == errors[0]
    t0 = time.monotonic()
    lnk.close()
    assert time.monotonic() - t0 < 0.5


def test_device_clock_wrap_and_drift_through_the_pty(tmp_path):
    """A board whose micros() wraps 1 s after boot and whose crystal runs 300 ppm fast.

    On a loaded machine the reader wakes late (p99 ~60 ms here) and reads many samples at
    once: their host stamps must still strictly increase (mapped from device time, each
    bounded by the burst's arrival) and never lie after the read that brought them."""
    start = (1 << 32) - 1_000_000
    with RigProcess(['--rate', '500', '--clock-start-us', str(start), '--drift-ppm', '300'],
                    directory=str(tmp_path)) as rig:
        rec = Recorder()
        device_s: list[float] = []
        late: list[float] = []

        def on_samples(samples) -> None:
            rec.on_samples(samples)
            device_s.extend(s.device_time_s for s in samples)
            late.extend(s.host_time_s - s.receive_time_s for s in samples)
        lnk = SerialLink(LinkConfig(port=rig.port), on_samples, rec.on_event)
        lnk.start()
        try:
            wait_until(lambda: rec.count() >= 1500, 6.0, what='3 s of samples')
            stats = lnk.stats()
        finally:
            lnk.close()
    assert stats.device_resets == 0 and stats.sequence_gaps == 0
    assert any(d > 4294.967296 for d in device_s)   # unwrapped past 2^32 us
    steps = [b - a for a, b in zip(device_s, device_s[1:])]
    assert min(steps) > 0 and max(steps) < 0.0021       # continuous across the wrap
    with rec.lock:
        stamps = list(rec.stamps)
    host_steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(host_steps) > 0.0                        # host stamps keep increasing
    assert max(late) <= 0.0                             # never stamped after the read


def test_a_device_speaking_another_protocol_version_is_named(tmp_path):
    """A raw pty that answers with version-2 frames: the link never comes up and says why."""
    import os

    master, slave = os.openpty()
    tty.setraw(slave)
    link_path = tmp_path / 'ttyV2'
    os.symlink(os.ttyname(slave), link_path)
    raw = bytearray(proto.encode_raw(proto.Hello('v2 board', 2, 500, 1234)))
    raw[0] = 2                                        # version byte
    crc = proto.crc16(bytes(raw[:-2]))
    raw[-2:] = bytes((crc & 0xFF, crc >> 8))
    frame = proto.cobs_encode(bytes(raw)) + b'\x00'
    rec = Recorder()
    lnk = SerialLink(LinkConfig(port=str(link_path), hello_timeout_s=0.5), rec.on_samples,
                     rec.on_event)
    lnk.start()
    try:
        def answered() -> bool:
            os.write(master, frame)
            return 'protocol version 2' in lnk.stats().last_error
        wait_until(answered, 3.0, interval_s=0.05, what='the version named in last_error')
        stats = lnk.stats()
        assert stats.reconnects == 0 and stats.hello is None
        assert stats.state in (LinkState.CONNECTING, LinkState.TIMEOUT)
        assert stats.framing_errors > 0
    finally:
        lnk.close()
        os.close(master)
        os.close(slave)


def test_the_hello_wait_starts_with_the_first_identify():
    """A reader thread starved between opening the port and its first timer check (the clock
    here jumps 10 s after the open) asks first: an Identify goes out, no hello timeout."""
    master, slave = os.openpty()
    tty.setraw(slave)
    calls = [0]

    def clock() -> float:
        calls[0] += 1
        return 0.0 if calls[0] == 1 else 10.0 + 1e-4 * calls[0]    # 1st call: the open
    rec = Recorder()
    lnk = SerialLink(LinkConfig(port=os.ttyname(slave)), rec.on_samples, rec.on_event,
                     clock=clock)
    dec = proto.Decoder()
    frames: list[proto.Frame] = []
    lnk.start()
    try:
        def identify_seen():
            try:
                frames.extend(dec.feed(os.read(master, 4096)))
            except BlockingIOError:
                pass
            return any(isinstance(f, proto.Identify) for f in frames)
        os.set_blocking(master, False)
        wait_until(identify_seen, 3.0, what='an Identify on the port')
        assert lnk.state == LinkState.CONNECTING
        assert not [m for _, _, m in rec.events if 'no hello' in m], rec.events
    finally:
        lnk.close(stop_motors=False)
        os.close(master)
        os.close(slave)


def test_a_reader_behind_its_stream_still_sends_each_heartbeat_on_time(tmp_path):
    """A consumer slower than the stream (3 ms per sample at 500 Hz: a publish that blocks, a
    driver starved of CPU) gets ever larger backlogs in one read. They are handed on in chunks,
    each heartbeat that falls due sent between two, so the firmware's 300 ms watchdog, which
    watches for a dead host, does not stop the motors of a slow one. (Handed on in one call per
    read, the backlog of one read took the consumer longer than the watchdog: it tripped.)"""
    delivered = []

    def slow(samples) -> None:
        delivered.extend(s.sample.seq for s in samples)
        hold(0.003 * len(samples), 'a publisher that takes 3 ms a sample')

    with RigProcess(['--rate', '500'], directory=str(tmp_path / 'rig')) as rig:
        lnk = SerialLink(LinkConfig(port=rig.port, sample_rate_hz=500), slow, lambda e: None)
        lnk.start()
        try:
            _up(lnk, 5.0)
            _enable(lnk)
            wait_until(lambda: rig.state()['firmware']['enabled'], 2.0, what='rig enabled')
            trips = rig.state()['firmware']['watchdog_trips_total']
            first, n0 = rig.state()['firmware']['seq'], len(delivered)
            beats = lnk.stats().heartbeats_sent
            hold(2.0, 'the consumer falls ever further behind')
            fw = rig.state()['firmware']
            assert fw['watchdog_trips_total'] == trips and fw['enabled'], fw
            # the consumer was behind: it got fewer samples than the rig took meanwhile
            assert len(delivered) - n0 < 0.8 * (fw['seq'] - first)
            # no trip: no 300 ms without one, so at least 6 in the 2 s (10 Hz when on time)
            assert lnk.stats().heartbeats_sent - beats >= 6
        finally:
            lnk.close()
