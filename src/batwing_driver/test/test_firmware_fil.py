"""Firmware in the loop: the real Uno image (built by firmware/build.sh) runs in simavr
(firmware/simavr/bw_fil.c) with its UART on a pseudo-terminal; the test is the host and the
plant: it feeds the current-sense ADC and the crank hall sensor and checks, through the same
protocol codec the driver uses, the sample clock, the commands, the motor drive, the crank
measurement, the watchdog and the invalid-command stop."""

from __future__ import annotations

import importlib.util
import os
import select
import subprocess
import time
import tty
from collections.abc import Callable
from pathlib import Path

import pytest

from batwing_driver import protocol as p

FW = Path(__file__).resolve().parents[1] / 'firmware'
_spec = importlib.util.spec_from_file_location('bw_fil_py', FW / 'simavr' / 'fil.py')
assert _spec is not None and _spec.loader is not None
fil = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fil)


@pytest.fixture(scope='module')
def images(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp('fil')
    r = subprocess.run([str(FW / 'build.sh'), str(out / 'fw')], capture_output=True, text=True,
                       timeout=300)
    if r.returncode == 3:
        raise AssertionError(f'AVR toolchain missing:\n{r.stderr}')
    assert r.returncode == 0, r.stderr
    try:
        harness = fil.build_harness(out / 'fil')
    except fil.FilError as e:
        raise AssertionError(str(e)) from None
    return out / 'fw' / 'batwing_fw.elf', harness


class Host:
    """The test's end of the pty: write commands, collect decoded frames."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.decoder = p.Decoder()
        self.frames: list[p.Frame] = []
        self.seq = 0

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
                raise AssertionError(f'no matching frame within {timeout_s} s; last frames: '
                                     f'{self.frames[-5:]}')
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
    hello = host.wait_for(lambda f: isinstance(f, p.Hello), 5.0)
    assert hello.protocol_version == p.PROTOCOL_VERSION and hello.sample_rate_hz == 500
    # -- sample clock: 500 Hz from Timer1, contiguous sequence numbers, ADC values exact
    mark = len(host.frames)
    host.wait_for(lambda f: isinstance(f, p.Sample) and f.adc_up == 300, 2.0, mark)
    mark = len(host.frames)
    host.wait_for(lambda f: False if len(host.samples(mark)) < 250 else True, 3.0, mark)
    s = host.samples(mark)
    assert [x.seq for x in s] == list(range(s[0].seq, s[0].seq + len(s)))
    assert {x.device_time_us - y.device_time_us for x, y in zip(s[1:], s)} <= {1996, 2000, 2004}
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
    # -- crank: hall pulses at 2 Hz from the "plant", heartbeats at 10 Hz from the "host"
    t_start = time.monotonic()
    state = {'next_hb': 0.0, 'next_pulse': t_start}

    def plant_and_host() -> None:
        now = time.monotonic()
        if now >= state['next_hb']:
            host.send(p.Heartbeat(host.next_seq()))
            state['next_hb'] = now + 0.1
        if now >= state['next_pulse']:
            sim.set_hall(False)
            sim.set_hall(True)
            state['next_pulse'] += 0.5

    mark = len(host.frames)
    st = host.wait_for(lambda f: isinstance(f, p.Status) and bool(
        f.flags & p.StatusFlags.CLOSED_LOOP) and abs(f.frequency_meas_hz - 2.0) < 0.1, 6.0, mark,
        during=plant_and_host)
    assert st.enabled and st.frequency_cmd_hz == 2.0 and st.flags & p.StatusFlags.CRANK_SENSED
    t_us, up, down = sim.drive
    assert up == down > 0, sim.drive  # both motors driven in unison
    recent = host.samples(mark)[-50:]
    assert all(x.phase is not None and 0.0 <= x.phase < 6.2832 for x in recent)
    assert all(x.duty > 0 for x in recent)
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
