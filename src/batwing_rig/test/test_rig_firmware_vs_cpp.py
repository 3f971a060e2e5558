"""The Python firmware emulation of the hardware-free rig against the C++ controller of the Uno
firmware, built for the host: one command script through both, compared tick by tick."""

from __future__ import annotations

from pathlib import Path
import struct
import subprocess

import pytest

from batwing_driver import protocol as p
from batwing_rig import fil
from batwing_testing import build_firmware_host_test

pytestmark = pytest.mark.process   # the controller's compiled host build


@pytest.fixture(scope='module')
def host_test(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_firmware_host_test(fil.firmware_dir(), tmp_path_factory.mktemp('fw_host'))


class _StillCrank:
    """A plant whose crank never turns: no sensor pulses on either side, so what is compared
    is the controller logic alone (the speed loop's duty needs a crank and is not compared)."""

    duty = 0.0
    theta_rad = 0.0

    def reset(self, t: float) -> None:
        self.duty = 0.0

    def crank_frequency_hz(self) -> float:
        return 0.0

    def step_to(self, t: float, setpoint_hz: float | None, open_duty: float, enabled: bool,
                max_duty: float = 1.0) -> object:
        from batwing_rig.plant import PlantOutput
        self.duty = open_duty if enabled and setpoint_hz is None else 0.0
        return PlantOutput(512, 512, 0.0, 0.0, self.duty, 0.0)


def _wire(raw: bytes) -> bytes:
    """A hand-made frame: CRC appended, COBS, delimiter (for frames encode() refuses)."""
    crc = p.crc16(raw)
    return p.cobs_encode(raw + bytes((crc & 0xFF, crc >> 8))) + b'\x00'


def _command_script() -> list[tuple[str, int, bytes]]:
    """(kind, t_us, bytes): every 2 ms a controller tick; commands between ticks."""
    ev: list[tuple[float, bytes]] = []
    seq = iter(range(1, 1000))

    def cmd(t_s: float, *frames: p.Frame) -> None:
        ev.append((t_s, b''.join(p.encode(f) for f in frames)))

    def n() -> int:
        return next(seq)

    cmd(0.010, p.SetFrequency(n(), 2.0, 0.0))             # NOT_ENABLED: nothing stops
    cmd(0.020, p.SetEnable(n(), True))
    cmd(0.030, p.SetFrequency(n(), 2.0, 1.0))             # ramp 0 -> 2 Hz over 1 s
    cmd(0.530, p.SetFrequency(n(), 3.5, 0.5))             # mid-ramp: from 1 Hz
    cmd(1.200, p.SetFrequency(n(), 1.0, 0.0))             # a step
    cmd(1.400, p.SetFrequency(n(), 6.0, 0.2))             # the firmware's limit: accepted
    cmd(1.700, p.SetEnable(n(), True))                    # already armed: the ramp carries on
    cmd(1.800, p.SetDuty(n(), 0.4))                       # duty mode
    cmd(2.000, p.SetFrequency(n(), 2.0, 0.5))             # back to frequency mode (from 0 Hz)
    cmd(2.300, p.SetFrequency(n(), 0.0, 0.4))             # a ramped stop
    cmd(2.900, p.SetEnable(n(), False))
    cmd(3.000, p.SetEnable(n(), False))                   # already off
    cmd(3.100, p.SetEnable(n(), True))
    cmd(3.150, p.SetFrequency(n(), 2.5, 0.3))             # then silence: the watchdog trips
    cmd(3.700, p.SetFrequency(n(), 2.0, 0.0))             # tripped: NOT_ENABLED
    cmd(3.800, p.SetEnable(n(), True))                    # clears the trip
    cmd(3.850, p.SetFrequency(n(), 6.001, 0.0))           # OUT_OF_RANGE: stops, flags
    cmd(3.900, p.SetEnable(n(), True))
    cmd(3.950, p.SetDuty(n(), -0.5))
    cmd(4.000, p.SetDuty(n(), 1.0))
    cmd(4.050, p.SetSampleRate(n(), 9))                   # OUT_OF_RANGE
    cmd(4.100, p.SetEnable(n(), True), p.SetSampleRate(n(), 2000))   # one read, two frames
    cmd(4.150, p.SetSampleRate(n(), 2001))
    cmd(4.200, p.Identify(n()), p.SetEnable(n(), True), p.SetFrequency(n(), 2.0, 0.0))
    good = p.encode(p.SetFrequency(n(), 3.0, 0.0))
    ev.append((4.300, good[:5] + bytes(((good[5] ^ 0x5A) or 1,)) + good[6:]))  # CRC: counted
    ev.append((4.350, _wire(bytes((2, 0x03, 7, 0)))))                    # BAD_VERSION
    cmd(4.400, p.SetEnable(n(), True))
    ev.append((4.450, _wire(bytes((1, 0x02)) + struct.pack('<HB', 300, 2))))  # enable byte 2
    cmd(4.500, p.SetEnable(n(), True))
    ev.append((4.550, _wire(bytes((1, 0x03)) + struct.pack('<HB', 301, 0))))  # BAD_LENGTH
    cmd(4.600, p.SetEnable(n(), True))
    cmd(4.650, p.Ack(302, 0x01))                          # a device frame: UNKNOWN_TYPE
    cmd(4.700, p.SetEnable(n(), True))
    cmd(4.750, p.Status(0x1234ABCD, True, 1.0, 1.0, 0.5, False, 3, 4, 5, 1.0))
    ev.append((4.800, _wire(bytes((1, 0x7E, 0x33, 0x01)))))             # unknown type byte
    ev.append((4.850, b'\x55\x55\x55\x00' + _wire(bytes((1, 0x03)))))    # COBS, truncated
    cmd(4.900, p.SetEnable(n(), True), p.SetDuty(n(), 0.3))   # then silence: a trip in duty
    heartbeats = [k / 10 + 0.05 for k in range(50)]
    silent = [(3.15, 3.7), (4.9, 5.5)]
    for t in heartbeats:
        if not any(a <= t < b for a, b in silent):
            ev.append((t, b''))   # filled with a Heartbeat below (seq in time order)
    ev.sort(key=lambda e: e[0])
    out: list[tuple[str, int, bytes]] = []
    hb_seq = 500
    for t, data in ev:
        if not data:
            hb_seq += 1
            data = p.encode(p.Heartbeat(hb_seq))
        # 777 us past a tick: no command coincides with a tick or a watchdog boundary
        out.append(('rx', int(round(t * 1000)) * 1000 + 777, data))
    out += [('tick', k * 2000, b'') for k in range(1, 2751)]
    out.sort(key=lambda e: (e[1], e[0]))
    return out


def _python_firmware(script: list[tuple[str, int, bytes]]) -> list[list[str]]:
    """The same script through FakeFirmware, as batwing-fake-rig's server feeds it."""
    from batwing_rig.firmware import FakeFirmware

    fw = FakeFirmware(_StillCrank())  # type: ignore[arg-type]
    dec = p.Decoder()
    lines: list[list[str]] = []

    def state(what: str, t: float) -> list[str]:
        s = fw.state(t)
        duty = round(fw.open_duty * 1000) if not fw.enabled or fw.duty_mode else 0
        return [what, str(round(t * 1e6)), str(int(fw.enabled)), str(int(fw.duty_mode)),
                str(round(s['frequency_cmd_hz'] * 1000)), repr(s['frequency_setpoint_hz']),
                str(int(s['ramping'])), str(int(fw.watchdog_tripped)), str(fw.watchdog_trips),
                str(int(fw.invalid_command)), str(fw.rx_errors), str(fw.sample_rate_hz),
                str(duty)]

    for kind, t_us, data in script:
        t = t_us / 1e6
        if kind == 'tick':
            trips = fw.watchdog_trips
            fw.poll(t)
            lines.append(state('tick!' if fw.watchdog_trips > trips else 'tick', t))
            continue
        for item in dec.feed(data, with_errors=True):
            replies = (fw.bad_frame(item, t) if isinstance(item, p.DecodeError)
                       else fw.receive(item, t))
            for r in replies:
                if isinstance(r, p.Ack):
                    lines.append(['ack', str(r.cmd_seq), str(r.cmd_type)])
                elif isinstance(r, p.Nack):
                    lines.append(['nack', str(r.cmd_seq), str(r.cmd_type), str(int(r.error))])
                elif isinstance(r, p.Hello):
                    lines.append(['hello', str(r.sample_rate_hz)])
                elif isinstance(r, p.Status):
                    lines.append(state('status', t))
                else:  # pragma: no cover - a reply of another type is a failure itself
                    lines.append(['unexpected', repr(r)])
    return lines


@pytest.mark.slow
def test_python_firmware_matches_the_cpp_controller_sample_by_sample(host_test: Path) -> None:
    """One command script (enable, frequency steps and ramps, a ramped stop, duty mode,
    sample-rate changes, two watchdog lapses, every NACK case, noise) through the host-built
    C++ controller as batwing_fw.ino drives it and through the Python firmware emulation:
    the same replies in the same order (Ack, Nack with seq/type/error, Hello, Status) and after
    every 2 ms tick the same state (enabled, duty mode, target, ramping, watchdog trip and
    count, invalid-command flag, rx_errors, sample rate, duty in duty mode) exactly, and the
    ramped set-point within 1e-4 Hz (float32 on the device). Not compared: the duty the speed
    loop sets in frequency mode (the emulation leaves it to the plant) and the crank flags."""
    script = _command_script()
    stdin = ''.join(f'{k} {t}' + (f' {d.hex()}' if k == 'rx' else '') + '\n'
                    for k, t, d in script)
    r = subprocess.run([str(host_test), '--script'], input=stdin, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    cpp = [ln.split() for ln in r.stdout.splitlines()]
    py = _python_firmware(script)
    kinds = [ln[0] for ln in cpp]
    assert kinds.count('tick') + kinds.count('tick!') == 2750
    assert kinds.count('tick!') == 2, 'the script has two watchdog lapses'
    assert kinds.count('nack') >= 12 and kinds.count('hello') == 2
    for i, (c, q) in enumerate(zip(cpp, py)):
        where = f'line {i}: C++ {" ".join(c)} | Python {" ".join(q)}'
        assert len(c) == len(q) and c[0] == q[0], where
        if c[0] in ('tick', 'tick!', 'status'):
            assert c[1] == q[1], where
            assert float(c[5]) == pytest.approx(float(q[5]), abs=1e-4), where
            c, q = c[:5] + c[6:], q[:5] + q[6:]
        assert c == q, where
    assert len(cpp) == len(py)
