"""Firmware in the loop: how fast the real Uno image samples, and what its CPU does.

Builds the firmware (a 1 Mbaud image, whose bytes simavr times at 22 us, like a real 500 kbaud
link plus 10 %; see firmware/README.md) and the simavr harness, then at each sample rate runs it
for a few simulated seconds with the motors on: counts samples, sequence gaps and
SAMPLE_OVERRUN statuses, the bytes the USART sent, and profiles the program counter to get the
CPU share of the sample path (encode, CRC, COBS, UART queue and interrupts, ADC/timer ISRs).
Baseline: the default rate (500 Hz) in the same run.

    python bench/protocol_firmware_rate.py [--seconds S] [--rates 500,1000,2000]
(inside `source scripts/env.sh`: the firmware tree and the FIL glue are the installed ones)
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import tempfile
import termios
import time
import tty
from pathlib import Path

from batwing_driver import protocol as p
from batwing_rig import fil
from batwing_rig import fil_profile as profile

FW = fil.firmware_dir()   # the installed firmware tree (share/batwing_driver/firmware)

SAMPLE_PATH = ('bw::encode', 'bw::crc16', 'bw::cobs', 'bw::(anonymous namespace)::put_',
               'bw_uart::', '__vector_19', '__vector_21', '__vector_12', '__vector_18',
               'bw::CrankTracker::phase_wire', '(anonymous namespace)::send_')
IDLE = ('loop', 'main', 'micros')


def run_rate(elf: Path, harness: Path, rate: int, seconds: float, workdir: Path) -> dict:
    prof_file = workdir / f'profile_{rate}.txt'
    os.environ['BW_FIL_PROFILE'] = str(prof_file)
    try:
        sim = fil.FirmwareInTheLoop(elf, harness)
        sim.start()
    finally:
        del os.environ['BW_FIL_PROFILE']
    fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd, termios.TCSANOW)
    dec = p.Decoder()
    frames: list[p.Frame] = []
    seq = 0

    def cmd(f: p.Frame) -> None:
        os.write(fd, p.encode(f))

    def pump(timeout_s: float) -> None:
        r, _, _ = select.select([fd], [], [], timeout_s)
        if r:
            try:
                frames.extend(dec.feed(os.read(fd, 65536)))
            except BlockingIOError:
                pass

    try:
        for f in (p.SetSampleRate(1, rate), p.SetEnable(2, True), p.SetFrequency(3, 2.0, 0.5)):
            cmd(f)
        sim.set_crank(2.0)
        seq = 4
        wall0 = time.monotonic()
        t_first = None
        next_hb = 0.0
        while True:
            if time.monotonic() >= next_hb:  # heartbeats at 20 Hz
                cmd(p.Heartbeat(seq))
                seq += 1
                next_hb = time.monotonic() + 0.05
            pump(0.05)
            s = [f for f in frames if isinstance(f, p.Sample)]
            if s and t_first is None and s[-1].duty > 0:
                t_first = len(s)
            if t_first is not None and s and (
                    s[-1].device_time_us - s[t_first - 1].device_time_us) >= seconds * 1e6:
                break
            if time.monotonic() - wall0 > 20 * seconds + 30:
                raise RuntimeError(f'rate {rate}: too slow')
        wall = time.monotonic() - wall0
    finally:
        os.close(fd)
        sim.stop()
    samples = [f for f in frames if isinstance(f, p.Sample)][t_first:]
    statuses = [f for f in frames if isinstance(f, p.Status)]
    span_s = (samples[-1].device_time_us - samples[0].device_time_us) / 1e6
    gaps = sum(b.seq - a.seq - 1 for a, b in zip(samples, samples[1:]))
    shares = profile.function_shares(elf, prof_file)
    path_share = sum(v for k, v in shares if k.startswith(SAMPLE_PATH))
    idle_share = sum(v for k, v in shares if k in IDLE)
    return {
        'rate_hz': rate,
        'samples': len(samples),
        'sim_seconds': round(span_s, 3),
        'received_rate_hz': round((len(samples) - 1) / span_s, 1),
        'sequence_gaps': gaps,
        'overrun_statuses': sum(1 for f in statuses if f.flags & p.StatusFlags.SAMPLE_OVERRUN),
        'host_crc_errors': dec.crc_errors,
        'host_framing_errors': dec.framing_errors,
        'sample_path_cpu_share': round(path_share, 3),
        'sample_path_us_per_sample': round(path_share * 1e6 / rate, 1),
        'idle_loop_share': round(idle_share, 3),
        'stack_depth_bytes': profile.stack_depth_bytes(prof_file),
        'top_functions': [(k, round(v, 3)) for k, v in shares[:6]],
        'wall_seconds': round(wall, 2),
    }


def _static_ram_of(elf: Path) -> int:
    """.data + .bss of the image [bytes] (avr-size -A)."""
    out = subprocess.run(['avr-size', '-A', str(elf)], capture_output=True, text=True,
                         check=True).stdout
    sizes = {ln.split()[0]: int(ln.split()[1]) for ln in out.splitlines()
             if ln.startswith('.') and len(ln.split()) >= 2}
    return sizes.get('.data', 0) + sizes.get('.bss', 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--seconds', type=float, default=2.0, help='simulated seconds per rate')
    ap.add_argument('--rates', default='500,1000,2000')
    args = ap.parse_args()
    rates = [int(r) for r in args.rates.split(',')]
    with tempfile.TemporaryDirectory(prefix='bw_fw_rate_') as tmp:
        work = Path(tmp)
        env = dict(os.environ, BW_EXTRA_CPPFLAGS='-DBW_BAUD=1000000UL')
        subprocess.run([str(FW / 'build.sh'), str(work / 'fw')], check=True, env=env,
                       capture_output=True, text=True)
        elf = work / 'fw' / 'batwing_fw.elf'
        harness = fil.build_harness(work / 'fil')
        results = [run_rate(elf, harness, r, args.seconds, work) for r in rates]
        elf_copy = _static_ram_of(elf)
    base = results[0]
    for r in results:
        print(f"{r['rate_hz']:5d} Hz: {r['samples']} samples in {r['sim_seconds']} s, "
              f"gaps {r['sequence_gaps']}, overrun {r['overrun_statuses']}, sample path "
              f"{100 * r['sample_path_cpu_share']:.1f} % CPU "
              f"({r['sample_path_us_per_sample']} us/sample)")
        r['cpu_share_vs_baseline'] = round(
            r['sample_path_cpu_share'] / max(base['sample_path_cpu_share'], 1e-9), 2)
    static_ram = elf_copy
    deepest = max(r['stack_depth_bytes'] or 0 for r in results)
    out = {
        'baseline_rate_hz': base['rate_hz'],
        'static_ram_bytes': static_ram,
        'max_stack_depth_bytes': deepest,
        'ram_free_bytes': 2048 - static_ram - deepest,
        'link': 'simavr USART, 22 us/byte (1 Mbaud image; real 500 kbaud is 20 us/byte)',
        'results': results,
        'max_rate_without_loss_hz': max(
            (r['rate_hz'] for r in results
             if r['sequence_gaps'] == 0 and r['overrun_statuses'] == 0), default=0),
    }
    print(json.dumps(out))


if __name__ == '__main__':
    main()
