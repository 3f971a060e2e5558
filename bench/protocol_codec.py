"""Benchmark of the Python protocol codec (batwing_driver.protocol): encode and stream-decode
cost per SAMPLE frame, for reads of one frame, of serial-sized chunks and of one byte at a time.

Baseline, measured in the same run: a straightforward decoder (byte-by-byte COBS state machine
and bit-by-bit CRC in Python, the way such decoders are often first written). Target: decode
well under 50 us per frame (the driver must hold >= 2 kHz, i.e. 500 us per frame in total).

    python bench/protocol_codec.py [--frames N]
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'batwing_driver'))
from batwing_driver import protocol as p  # noqa: E402


def naive_crc(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


class NaiveDecoder:
    """Byte-at-a-time COBS state machine, bitwise CRC, struct unpack: the baseline."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.code = 0
        self.left = 0

    def feed(self, data: bytes) -> list:
        out = []
        for b in data:
            if b == 0:
                raw = bytes(self.buf)
                self.buf.clear()
                self.left = 0
                self.code = 0
                if len(raw) >= 4 and naive_crc(raw[:-2]) == raw[-2] | raw[-1] << 8:
                    out.append(p.decode_raw(raw))
                continue
            if self.left == 0:
                if self.code and self.code != 0xFF:
                    self.buf.append(0)
                self.code = b
                self.left = b - 1
            else:
                self.buf.append(b)
                self.left -= 1
        return out


def _time_per_frame(fn, n: int, repeat: int = 5) -> float:
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--frames', type=int, default=20000)
    n = ap.parse_args().frames
    rng = random.Random(0)
    frames = [p.Sample(i, i * 500, rng.randrange(1024), rng.randrange(1024),
                       rng.uniform(-1, 1), rng.uniform(0, 6.28)) for i in range(n)]
    wires = [p.encode(f) for f in frames]
    frames = [p.decode_frame(w) for w in wires]  # quantised to the wire's resolution
    stream = b''.join(wires)
    chunks64 = [stream[i:i + 64] for i in range(0, len(stream), 64)]
    nb = min(n, 2000)
    stream_small = b''.join(wires[:nb])
    single_bytes = [stream_small[i:i + 1] for i in range(len(stream_small))]

    def enc() -> None:
        for f in frames:
            p.encode(f)

    def dec_frame() -> None:
        d = p.Decoder()
        for w in wires:
            d.feed(w)

    def dec_64() -> None:
        d = p.Decoder()
        for c in chunks64:
            d.feed(c)

    def dec_batch() -> None:
        p.Decoder().feed(stream)

    def dec_bytes() -> None:
        d = p.Decoder()
        for b in single_bytes:
            d.feed(b)

    def naive_frame() -> None:
        d = NaiveDecoder()
        for w in wires[:nb]:
            d.feed(w)

    # correctness first: every benchmarked path yields the frames
    assert p.Decoder().feed(stream) == frames
    assert NaiveDecoder().feed(stream_small) == frames[:nb]
    d = p.Decoder()
    assert [f for c in chunks64 for f in d.feed(c)] == frames

    res = {
        'frames': n,
        'frame_bytes': len(wires[0]),
        'encode_us': _time_per_frame(enc, n),
        'decode_per_frame_read_us': _time_per_frame(dec_frame, n),
        'decode_64B_chunks_us': _time_per_frame(dec_64, n),
        'decode_one_batch_us': _time_per_frame(dec_batch, n),
        'decode_byte_at_a_time_us': _time_per_frame(dec_bytes, nb),
        'baseline_naive_decode_us': _time_per_frame(naive_frame, nb),
    }
    res['speedup_vs_naive'] = res['baseline_naive_decode_us'] / res['decode_per_frame_read_us']
    res['max_frames_per_s_decode'] = 1e6 / res['decode_per_frame_read_us']
    res['target_decode_us'] = 50.0
    res['meets_target'] = res['decode_per_frame_read_us'] < 50.0
    for k, v in res.items():
        if isinstance(v, float):
            res[k] = round(v, 3)
    print(f"decode {res['decode_per_frame_read_us']:.2f} us/frame (one read per frame), "
          f"{res['decode_64B_chunks_us']:.2f} us in 64-byte reads, "
          f"{res['decode_byte_at_a_time_us']:.2f} us byte at a time; encode "
          f"{res['encode_us']:.2f} us; naive baseline {res['baseline_naive_decode_us']:.2f} us")
    print(json.dumps(res))


if __name__ == '__main__':
    main()
