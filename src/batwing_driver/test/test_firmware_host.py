"""Builds the firmware's codec and logic for the host with g++ and runs its test program
(firmware/host_test/test_main.cpp) against the shared vectors; then cross-checks the C++ and
the Python codecs on random frames, both directions."""

from __future__ import annotations

import random
import subprocess
from pathlib import Path

import pytest

from batwing_driver import protocol as p
from batwing_testing import build_firmware_host_test

pytestmark = [pytest.mark.process, pytest.mark.slow]   # the codec's compiled host build

PKG = Path(__file__).resolve().parents[1]
FW = PKG / 'firmware'
VECTORS = Path(__file__).parent / 'vectors' / 'frames.json'


@pytest.fixture(scope='module')
def host_test(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_firmware_host_test(FW, tmp_path_factory.mktemp('fw_host'))


def test_cpp_codec_and_logic_pass_the_shared_vectors(host_test: Path) -> None:
    r = subprocess.run([str(host_test), str(VECTORS)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert ' 0 failures' in r.stdout and r.stderr == '', r.stdout + r.stderr
    checks = int(r.stdout.split()[0])
    assert checks > 500  # the vectors really were read


def _random_frames(rng: random.Random, n: int) -> list[p.Frame]:
    out: list[p.Frame] = []
    for _ in range(n):
        k = rng.randrange(11)
        u16 = rng.randrange(65536)
        if k == 0:
            fw = ''.join(rng.choice('abc.-0123456789') for _ in range(rng.randrange(17)))
            out.append(p.Hello(fw, rng.randrange(256), rng.randrange(1, 65536),
                               rng.randrange(2**32)))
        elif k == 1:
            out.append(p.Sample(rng.randrange(2**32), rng.randrange(2**32), rng.randrange(1024),
                                rng.randrange(1024), rng.uniform(-1, 1),
                                None if rng.random() < 0.3 else rng.uniform(0, 6.28)))
        elif k == 2:
            out.append(p.Status(rng.randrange(2**32), rng.random() < 0.5, rng.uniform(0, 65),
                                rng.uniform(0, 65), rng.uniform(-1, 1), rng.random() < 0.5,
                                u16, rng.randrange(2**32), rng.randrange(65536),
                                rng.uniform(0, 65)))
        elif k == 3:
            out.append(p.Ack(u16, rng.randrange(256)))
        elif k == 4:
            out.append(p.Nack(u16, rng.randrange(256), rng.choice(list(p.ErrorCode))))
        elif k == 5:
            out.append(p.SetFrequency(u16, rng.uniform(0, 65.5), rng.uniform(0, 65.5)))
        elif k == 6:
            out.append(p.SetEnable(u16, rng.random() < 0.5))
        elif k == 7:
            out.append(p.Heartbeat(u16))
        elif k == 8:
            out.append(p.Identify(u16))
        elif k == 9:
            out.append(p.SetDuty(u16, rng.uniform(-1, 1)))
        else:
            out.append(p.SetSampleRate(u16, rng.randrange(1, 65536)))
    return out


def test_cpp_and_python_agree_on_random_frames(host_test: Path) -> None:
    rng = random.Random(7)
    frames = _random_frames(rng, 3000)
    wires = [p.encode(f) for f in frames]
    # and some corrupted ones: both must reject them for the same reason
    for _ in range(1000):
        w = bytearray(rng.choice(wires))
        j = rng.randrange(len(w) - 1)
        w[j] = (w[j] + rng.randrange(1, 255)) % 256 or 1
        wires.append(bytes(w))
    r = subprocess.run([str(host_test), '--decode'], input=''.join(w.hex() + '\n' for w in wires),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == len(wires)
    for wire, line in zip(wires, lines):
        try:
            frame = p.decode_frame(wire)
        except p.DecodeError as e:
            assert line == f'err {e.reason}', (wire.hex(), line)
            continue
        parts = line.split()
        assert parts[0] == 'ok' and int(parts[1]) == frame.TYPE, (wire.hex(), line)
        raw = p.encode_raw(frame)
        ints = [x for x in frame.STRUCT.unpack_from(raw, 2) if not isinstance(x, bytes)]
        assert [int(x) for x in parts[2:2 + len(ints)]] == ints, (wire.hex(), line)
        assert parts[-1] == wire.hex(), 'C++ re-encoding differs from the Python wire bytes'


def test_firmware_ramp_follows_the_twin_schedule(host_test: Path) -> None:
    """The firmware's frequency ramp and batwing_sim's FlapSchedule (MODEL.md, "Flap schedule")
    give the same f(t) for the same commands: ramps started mid-ramp from the current value,
    steps, and a stop (FlapCommand enable=false ramp_s=r is SetFrequency(0, r) on the wire)."""
    from batwing_sim.schedule import FlapSchedule

    rng = random.Random(11)
    sched = FlapSchedule(max_frequency_hz=6.0)
    script: list[str] = []
    probes: list[float] = []
    t_ms = 0
    for _ in range(40):
        t_ms += rng.randrange(1, 3000)
        stop = rng.random() < 0.15
        f_mhz = 0 if stop else rng.randrange(100, 6000)
        ramp_ms = rng.choice([0, rng.randrange(1, 4000)])
        sched.command(not stop, f_mhz / 1000, ramp_ms / 1000, t_ms / 1000)
        script.append(f'cmd {t_ms * 1000} {f_mhz} {ramp_ms}')
        for _ in range(5):  # probe inside and after the ramp, before the next command
            tp = t_ms + rng.randrange(0, 3000)
            probes.append(tp / 1000)
            script.append(f'at {tp * 1000}')
        # later commands must not come before the probes of this one
        t_ms = max(t_ms, int(max(probes[-5:]) * 1000))
        expected = [sched.frequency(tp) for tp in probes[-5:]]
        script.append('#' + ' '.join(map(repr, expected)))
    lines = [ln for ln in script if not ln.startswith('#')]
    r = subprocess.run([str(host_test), '--ramp'], input='\n'.join(lines) + '\n',
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    got = [float(x) for x in r.stdout.split()]
    want = [float(x) for ln in script if ln.startswith('#') for x in ln[1:].split()]
    assert len(got) == len(want) == 200
    assert got == pytest.approx(want, abs=2e-4)  # float32 on the device


# --------------------------------------------------------------------------------------------
# The Python firmware emulation (batwing-fake-rig's FakeFirmware) against the C++ controller.
