"""Firmware in the loop: the real Uno image (built by batwing_driver's firmware/build.sh) runs in
simavr (firmware/simavr/bw_fil.c, driven by batwing_rig.fil) with its UART on a pseudo-terminal;
the test is the host and the plant: it feeds the current-sense ADC and the crank hall sensor and
checks, through the same protocol codec the driver uses, the sample clock, the commands, the motor
drive, the crank measurement, the watchdog and the invalid-command stop."""

from __future__ import annotations

import math
import os
import select
import subprocess
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

import pytest

from batwing_driver import protocol as p
from batwing_rig import fil
from batwing_testing import assert_throughout

pytestmark = pytest.mark.slow     # the firmware image built and run in simavr

FW = fil.firmware_dir()   # the installed firmware tree (share/batwing_driver/firmware)


def _build_firmware(out: Path, extra_cppflags: str = '') -> Path:
    env = dict(os.environ, BW_EXTRA_CPPFLAGS=extra_cppflags)
    r = subprocess.run([str(FW / 'build.sh'), str(out)], capture_output=True, text=True,
                       timeout=300, env=env)
    if r.returncode == 3:
        raise AssertionError(f'AVR toolchain missing:\n{r.stderr}')
    assert r.returncode == 0, r.stderr
    return out / 'batwing_fw.elf'


@pytest.fixture(scope='module')
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    try:
        return fil.build_harness(tmp_path_factory.mktemp('fil'))
    except fil.FilError as e:
        raise AssertionError(str(e)) from None


@pytest.fixture(scope='module')
def images(tmp_path_factory: pytest.TempPathFactory, harness: Path) -> tuple[Path, Path]:
    """The firmware exactly as flashed (500 kbaud) and the harness."""
    return _build_firmware(tmp_path_factory.mktemp('fw')), harness


#: What the firmware guarantees for SAMPLE device_time (PROTOCOL.md: ``micros()`` in the Timer1
#: compare-match interrupt, 4 us resolution). The compare matches are exact in simulated AVR
#: cycles, but the interrupt's entry waits for whatever runs when the match fires: another
#: interrupt (the longest, ADC_vect, is 141 instructions, about 12 us at 16 MHz) or a main-loop
#: ATOMIC_BLOCK. What runs then is not deterministic in the loop: bw_fil.c paces the simulation
#: to the wall clock and injects the host's bytes (heartbeats, commands) when they arrive, so on
#: a loaded machine the RX interrupt and the command handling land at other simulated times
#: (seen: +-8 us). So each timestamp lies within this bound of the exact sample grid; the grid
#: itself (the period, and hence the mean interval) is exact: no drift is allowed.
ISR_JITTER_US = 12 + 4


def _assert_on_sample_grid(s: list[p.Sample], period_us: int) -> None:
    """Each device_time within ISR_JITTER_US of t0 + k * period (t0 the first sample's)."""
    t0 = s[0].device_time_us
    dev = [x.device_time_us - t0 - period_us * (x.seq - s[0].seq) for x in s]
    assert all(abs(d) <= ISR_JITTER_US for d in dev), (min(dev), max(dev))
    assert all(d % 4 == 0 for d in dev)  # micros() resolution: the grid is in 4 us steps
    # exact on average: the mean deviation over the second half equals the first half's
    half = len(dev) // 2
    drift = sum(dev[half:]) / (len(dev) - half) - sum(dev[:half]) / half
    assert abs(drift) <= 4.0, drift


class Host:
    """The test's end of the pty: write commands, collect decoded frames."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd, termios.TCSANOW)  # not TCSAFLUSH: keep what the device sent
        self.decoder = p.Decoder()
        self.frames: list[p.Frame] = []
        self.seq = 0
        self._lock = threading.Lock()

    def close(self) -> None:
        os.close(self.fd)

    def pump(self, timeout_s: float) -> None:
        r, _, _ = select.select([self.fd], [], [], timeout_s)
        if r:
            try:
                self.frames += self.decoder.feed(os.read(self.fd, 65536))
            except BlockingIOError:
                pass

    def send(self, frame: p.Frame) -> None:
        os.write(self.fd, p.encode(frame))

    def next_seq(self) -> int:
        with self._lock:
            self.seq += 1
            return self.seq

    def wait_for(self, pred: Callable[[p.Frame], bool], timeout_s: float, start: int = 0,
                 during: Callable[[], None] | None = None) -> p.Frame:
        """First frame from index start matching pred, waiting (and pumping) up to timeout."""
        deadline = time.monotonic() + timeout_s
        i = start
        while True:
            while i < len(self.frames):
                if pred(self.frames[i]):
                    return self.frames[i]
                i += 1
            if time.monotonic() > deadline:
                statuses = [f for f in self.frames if isinstance(f, p.Status)][-2:]
                raise AssertionError(f'no matching frame within {timeout_s} s; last frames: '
                                     f'{self.frames[-3:]}; last status: {statuses}')
            if during is not None:
                during()
            self.pump(0.02)

    def command(self, frame: p.Frame, timeout_s: float = 2.0) -> p.Ack | p.Nack:
        n = len(self.frames)
        self.send(frame)
        seq = frame.cmd_seq
        return self.wait_for(lambda f: isinstance(f, (p.Ack, p.Nack)) and f.cmd_seq == seq,
                             timeout_s, n)

    def samples(self, start: int = 0) -> list[p.Sample]:
        return [f for f in self.frames[start:] if isinstance(f, p.Sample)]


def test_firmware_in_the_loop(images: tuple[Path, Path]) -> None:
    elf, harness = images
    with fil.FirmwareInTheLoop(elf, harness) as sim:
        host = Host(sim.port)
        try:
            _run(sim, host)
        finally:
            host.close()
        assert sim.alive(), f'harness died: {sim.exit_reason}'


def _run(sim: fil.FirmwareInTheLoop, host: Host) -> None:
    sim.set_adc(300, 700)
    hello = host.wait_for(lambda f: isinstance(f, p.Hello), 10.0)  # the boot hello
    assert hello.protocol_version == p.PROTOCOL_VERSION and hello.sample_rate_hz == 500
    # -- sample clock: 500 Hz from Timer1, contiguous sequence numbers, ADC values exact
    mark = len(host.frames)
    host.wait_for(lambda f: isinstance(f, p.Sample) and f.adc_up == 300, 2.0, mark)
    mark = len(host.frames)
    host.wait_for(lambda f: False if len(host.samples(mark)) < 250 else True, 3.0, mark)
    s = host.samples(mark)
    assert [x.seq for x in s] == list(range(s[0].seq, s[0].seq + len(s)))
    _assert_on_sample_grid(s, 2000)
    assert all((x.adc_up, x.adc_down, x.duty, x.phase) == (300, 700, 0.0, None) for x in s)
    sim.set_adc(512, 5)
    host.wait_for(lambda f: isinstance(f, p.Sample) and (f.adc_up, f.adc_down) == (512, 5), 1.0,
                  len(host.frames))
    # -- commands
    nack = host.command(p.SetFrequency(host.next_seq(), 2.0, 0.0))
    assert isinstance(nack, p.Nack) and nack.error is p.ErrorCode.NOT_ENABLED
    assert isinstance(host.command(p.SetEnable(host.next_seq(), True)), p.Ack)
    ack = host.command(p.SetFrequency(host.next_seq(), 2.0, 0.5))
    assert isinstance(ack, p.Ack) and ack.cmd_type == p.FrameType.SET_FREQUENCY
    # -- crank: hall pulses first by hand, then a crank at 2 Hz in simulated time (the "plant");
    #    heartbeats at 20 Hz from a thread, so that a busy test process does not starve the
    #    watchdog
    sim.set_hall(False)
    sim.set_hall(True)
    sim.set_crank(2.0)
    stop = threading.Event()

    def plant_and_host() -> None:
        while not stop.wait(0.05):
            host.send(p.Heartbeat(host.next_seq()))

    feeder = threading.Thread(target=plant_and_host, daemon=True)
    feeder.start()
    try:
        mark = len(host.frames)
        st = host.wait_for(lambda f: isinstance(f, p.Status) and bool(
            f.flags & p.StatusFlags.CLOSED_LOOP) and abs(f.frequency_meas_hz - 2.0) < 0.1, 8.0,
            mark)
        assert st.enabled and st.frequency_cmd_hz == 2.0
        assert st.flags & p.StatusFlags.CRANK_SENSED
        t_us, up, down = sim.drive
        assert up == down > 0, sim.drive  # both motors driven in unison
        after = host.frames.index(st)
        host.wait_for(lambda f: len(host.samples(after)) >= 50, 2.0, after)
        recent = host.samples(after)[:50]
        assert all(x.phase is not None and 0.0 <= x.phase < 6.2832 for x in recent)
        assert all(x.duty > 0 for x in recent)
        # the interpolated phase advances at the crank frequency: 2 Hz, 2 ms a sample
        steps = [(b.phase - a.phase) % (2 * math.pi) for a, b in zip(recent, recent[1:])]
        assert sorted(steps)[len(steps) // 2] == pytest.approx(2 * math.pi * 2.0 * 0.002, rel=0.1)
    finally:
        stop.set()
        feeder.join(2.0)
        sim.set_crank(0.0)
    # -- watchdog: the host goes silent; the motors stop 300 ms (device time) later
    last_before = host.samples()[-1].device_time_us
    host.send(p.Heartbeat(host.next_seq()))
    trip = host.wait_for(lambda f: isinstance(f, p.Status) and f.watchdog_tripped, 2.0,
                         len(host.frames))
    dt_s = (trip.device_time_us - last_before) / 1e6
    assert 0.30 <= dt_s <= 0.45, dt_s
    assert not trip.enabled and trip.duty == 0.0 and trip.watchdog_trips == 1
    host.wait_for(lambda f: isinstance(f, p.Sample) and f.duty == 0.0, 1.0, len(host.frames))
    deadline = time.monotonic() + 1.0
    while sim.drive[1:] != (0, 0) and time.monotonic() < deadline:
        host.pump(0.02)
    assert sim.drive[1:] == (0, 0), sim.drive
    # -- an invalid command stops the motors too
    assert isinstance(host.command(p.SetEnable(host.next_seq(), True)), p.Ack)
    assert isinstance(host.command(p.SetDuty(host.next_seq(), 0.4)), p.Ack)
    deadline = time.monotonic() + 1.0
    while sim.drive[1:] != (400, 400) and time.monotonic() < deadline:
        host.pump(0.02)
    assert sim.drive[1:] == (400, 400), sim.drive
    bad = bytes((1, p.FrameType.HEARTBEAT, 0x63, 0x00, 0x99))  # Heartbeat with an extra byte
    bad += p.crc16(bad).to_bytes(2, 'little')
    mark = len(host.frames)
    os.write(host.fd, p.cobs_encode(bad) + b'\x00')
    nack = host.wait_for(lambda f: isinstance(f, p.Nack), 1.0, mark)
    assert nack.error is p.ErrorCode.BAD_LENGTH and nack.cmd_seq == 0x63
    st = host.wait_for(lambda f: isinstance(f, p.Status) and not f.enabled, 1.0, mark)
    assert st.flags & p.StatusFlags.INVALID_COMMAND
    # -- line noise is counted in rx_errors, not answered; the link carries on
    mark = len(host.frames)
    os.write(host.fd, b'\x13\x37\x00' + bytes(range(1, 90)) + b'\x00')  # COBS error, oversize
    st = host.wait_for(lambda f: isinstance(f, p.Status) and f.rx_errors == 2, 1.0, mark)
    assert not any(isinstance(f, (p.Ack, p.Nack)) for f in host.frames[mark:])
    mark = len(host.frames)
    assert isinstance(host.command(p.Identify(host.next_seq())), p.Ack)
    host.wait_for(lambda f: isinstance(f, p.Hello), 1.0, mark)
    # the device's frames all arrived intact
    assert host.decoder.crc_errors == 0 and host.decoder.framing_errors == 0


def test_firmware_holds_2khz_in_the_loop(tmp_path: Path, harness: Path) -> None:
    """The firmware's CPU holds the maximum rate, 2 kHz, with no sample lost.

    simavr 1.6 times a USART byte as about twice the real one at 500 kbaud (it ignores the
    U2X double speed), so this image is built for 1 Mbaud: in simavr its bytes then take 22 us,
    10 % longer than a real 500 kbaud byte (20 us, 8N1): the simulated link is the real link at
    the default baud, slightly pessimistic. Simulated AVR cycles are exact, so a sample dropped
    for lack of CPU would show as a sequence gap and a SAMPLE_OVERRUN status."""
    elf = _build_firmware(tmp_path / 'fw1m', '-DBW_BAUD=1000000UL')
    with fil.FirmwareInTheLoop(elf, harness) as sim:
        host = Host(sim.port)
        try:
            host.wait_for(lambda f: isinstance(f, p.Sample), 10.0)
            assert isinstance(host.command(p.SetSampleRate(host.next_seq(), 2000)), p.Ack)
            hello = host.wait_for(lambda f: isinstance(f, p.Hello) and f.sample_rate_hz == 2000,
                                  2.0)
            mark = len(host.frames)
            assert isinstance(host.command(p.SetEnable(host.next_seq(), True)), p.Ack)
            assert isinstance(host.command(p.SetDuty(host.next_seq(), 0.5)), p.Ack)

            next_hb = [0.0]

            def heartbeat() -> None:  # 20 Hz
                if time.monotonic() >= next_hb[0]:
                    host.send(p.Heartbeat(host.next_seq()))
                    next_hb[0] = time.monotonic() + 0.05

            host.wait_for(lambda f: len(host.samples(mark)) >= 3000, 30.0, mark,
                          during=heartbeat)
        finally:
            host.close()
        s = host.samples(mark)
        assert s[0].device_time_us > hello.device_time_us
        assert [x.seq for x in s] == list(range(s[0].seq, s[0].seq + len(s))), 'samples lost'
        _assert_on_sample_grid(s, 500)
        statuses = [f for f in host.frames[mark:] if isinstance(f, p.Status)]
        assert len(statuses) >= 10  # status, acks and commands are not starved at full rate
        assert not any(f.flags & p.StatusFlags.SAMPLE_OVERRUN for f in statuses)
        assert host.decoder.crc_errors == 0 and host.decoder.framing_errors == 0


HOST_SCRIPT = r'''
import os, sys, termios, time, tty
sys.path.insert(0, sys.argv[2])
from batwing_driver import protocol as p
fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)
tty.setraw(fd, termios.TCSANOW)
os.write(fd, p.encode(p.SetEnable(1, True)) + p.encode(p.SetDuty(2, 0.5)))
seq = 3
while True:  # heartbeats at 20 Hz until killed
    os.write(fd, p.encode(p.Heartbeat(seq)))
    seq = (seq + 1) % 65536
    time.sleep(0.05)
'''


def test_watchdog_stops_the_motors_when_the_host_is_killed(images: tuple[Path, Path]) -> None:
    """A host process drives the real firmware, then dies by SIGKILL: the motors stop within
    the 300 ms watchdog (simulated time), and the next status reports the trip."""
    elf, harness = images
    pkg = str(Path(p.__file__).resolve().parents[1])
    with fil.FirmwareInTheLoop(elf, harness) as sim:
        watcher = Host(sim.port)  # reads the device's frames; sends nothing
        proc = subprocess.Popen([sys.executable, '-c', HOST_SCRIPT, sim.port, pkg])
        try:
            deadline = time.monotonic() + 15.0

            def running() -> bool:  # duty 0.5 on both: PWM 128/255 read back from Timer2
                _, up, down = sim.drive
                return up == down and abs(up - 500) <= 4

            while not running():
                assert time.monotonic() < deadline, f'motors never started: {sim.drive}'
                assert proc.poll() is None, 'host process died'
                watcher.pump(0.02)
            assert_throughout(running, 0.5, 'the heartbeats keep the motors on')
            proc.kill()
            proc.wait(5)
            killed_us = sim.sim_time_us()
            deadline = time.monotonic() + 15.0
            while sim.drive[1:] != (0, 0):
                assert time.monotonic() < deadline, 'the motors did not stop'
                watcher.pump(0.02)
            stopped_us = sim.drive[0]
            trip = watcher.wait_for(lambda f: isinstance(f, p.Status) and f.watchdog_tripped,
                                    5.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
            watcher.close()
    # the last heartbeat arrived at most 50 ms (+ link latency) before the kill
    assert 0.20 <= (stopped_us - killed_us) / 1e6 <= 0.31, (killed_us, stopped_us)
    assert trip.watchdog_trips == 1 and not trip.enabled and trip.duty == 0.0


def test_real_firmware_closes_the_loop_on_the_rig_plant(images: tuple[Path, Path]) -> None:
    """Firmware in the loop with the hardware-free rig's physics (batwing_rig.plant:
    motors, gearbox, crank, batwing_sim's wing load, ACS712 sensors) in lock-step in simulated
    time: the real firmware's PWM turns the plant's crank, the plant's hall pulses close the
    firmware's speed loop at the commanded 2 Hz, and the plant's currents come back as ADC
    samples that change over the flap cycle."""
    from batwing_rig.fil_backend import PlantBridge
    from batwing_rig.plant import RigPlant

    elf, harness = images
    bridge = PlantBridge(RigPlant())
    with fil.FirmwareInTheLoop(elf, harness, plant=bridge, step_us=2000) as sim:
        host = Host(sim.port)
        stop = threading.Event()

        def heartbeats() -> None:
            while not stop.wait(0.05):
                host.send(p.Heartbeat(host.next_seq()))

        feeder = threading.Thread(target=heartbeats, daemon=True)
        try:
            host.wait_for(lambda f: isinstance(f, p.Sample), 10.0)
            assert isinstance(host.command(p.SetEnable(host.next_seq(), True)), p.Ack)
            feeder.start()
            assert isinstance(host.command(p.SetFrequency(host.next_seq(), 2.0, 1.0)), p.Ack)
            mark = len(host.frames)
            # settled: several statuses in a row in closed loop within 10 % of 2 Hz
            good: list[p.Status] = []

            def settled(f: p.Frame) -> bool:
                if isinstance(f, p.Status):
                    ok = bool(f.flags & p.StatusFlags.CLOSED_LOOP) and abs(
                        f.frequency_meas_hz - 2.0) < 0.2
                    good[:] = good + [f] if ok else []
                return len(good) >= 5

            host.wait_for(settled, 40.0, mark)
            after = len(host.frames)
            host.wait_for(lambda f: len(host.samples(after)) >= 500, 20.0, after)
        finally:
            stop.set()
            if feeder.is_alive():
                feeder.join(2.0)
            host.close()
        assert sim.steps > 1000 and bridge.pulses >= 4
    s = host.samples(after)[:500]  # one second at 500 Hz: two flap cycles
    assert all(x.phase is not None for x in s)
    ups = [x.adc_up for x in s]
    assert max(ups) - min(ups) >= 10, 'the wing load should modulate the current over a cycle'
    assert 505 < sum(ups) / len(ups) < 700  # positive current (512 counts = 0 A)
    assert all(x.duty > 0 for x in s)
    assert abs(bridge.plant.crank_frequency_hz() - 2.0) < 0.3
