"""Offline analysis throughput: low-pass + peaks + return map over a long series.

Measures samples per second per signal for the library path batwing-analyze uses
(SignalAnalysis: NaN check, streaming SOS low-pass in one chunk, streaming peak detector,
flush, return-map figures; without a flap phase, and with one: phase track, peaks per stroke,
section), and as baseline, in the same run, bare scipy on the same series
(sosfilt with steady-state zi, then find_peaks with the equivalent settings; the dominance
rule's reference is applied untimed to check the peaks are the same). Target: >= 5 M
samples/s per signal. Prints one JSON object as its last line.

    python bench/analysis_offline.py [--samples 10000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy import signal as sps

from batwing_analysis.peaks import select_dominant
from batwing_analysis.pipeline import AnalysisConfig, SignalAnalysis
from batwing_analysis.strokes import PhaseTrack
from batwing_analysis.synthetic import settling_currents


def best_of(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--samples', type=int, default=10_000_000)
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args()
    cfg = AnalysisConfig()
    s = settling_currents(args.samples / cfg.sample_rate_hz, cfg.sample_rate_hz, seed=0)
    t, x = s['t'], s['upstroke']
    n = x.size

    def ours():
        sig = SignalAnalysis('rig/upstroke', 'A', cfg)
        sig.process(t, x)
        sig.flush()
        return sig, sig.figures()

    stages = {}

    def filter_only():
        sig = SignalAnalysis('rig/upstroke', 'A', cfg)
        return sig.lowpass.process(x)

    stages['lowpass_s'], y = best_of(filter_only, args.repeats)

    def peaks_only():   # the first stage and the dominance rule (no flap phase)
        sig = SignalAnalysis('rig/upstroke', 'A', cfg)
        a = sig.dominance.process(sig.detector.process(t, y), n)
        b = sig.dominance.process(sig.detector.flush(), n, final=True)
        return a.index.size + b.index.size

    stages['peaks_s'], _ = best_of(peaks_only, args.repeats)
    total_s, (sig, fig) = best_of(ours, args.repeats)
    phase = np.mod(2 * np.pi * 2.0 * (t - t[0]), 2 * np.pi)   # settling_currents' 2 Hz

    def ours_phased():   # with the flap phase: peaks per stroke and the section
        track = PhaseTrack(cfg.section_phase_rad)
        track.add(t, phase)
        sp = SignalAnalysis('rig/upstroke', 'A', cfg, track=track)
        sp.process(t, x)
        sp.flush()
        return sp.figures()

    phased_s, _ = best_of(ours_phased, args.repeats)
    t0 = time.perf_counter()
    sig.figures()
    stages['return_map_s'] = time.perf_counter() - t0

    design = sig.design
    settings = sig.settings

    def baseline():
        yb = sps.sosfilt(design.sos, x, zi=sps.sosfilt_zi(design.sos) * x[0])[0]
        return sps.find_peaks(yb, **settings.find_peaks_kwargs())

    base_s, (ref, props) = best_of(baseline, args.repeats)
    if settings.relative_prominence > 0:  # the dominance stage's whole-series rule, untimed
        ref = ref[select_dominant(ref, props['prominences'], settings.wlen // 2,
                                  settings.relative_prominence)]
    same = bool(np.array_equal(sig.history.values, y[ref]))
    rate = n / total_s
    print(f'{n} samples: ours {total_s:.3f} s ({rate / 1e6:.1f} M/s), scipy baseline '
          f'{base_s:.3f} s ({n / base_s / 1e6:.1f} M/s), {fig.peak_count} peaks, same={same}')
    print(json.dumps({
        'benchmark': 'analysis_offline', 'samples': n, 'peaks': fig.peak_count,
        'samples_per_s': rate, 'target_samples_per_s': 5e6, 'meets_target': rate >= 5e6,
        'phased_samples_per_s': n / phased_s,
        'stage_seconds': stages, 'total_s': total_s,
        'baseline_scipy_samples_per_s': n / base_s, 'ratio_vs_scipy': rate / (n / base_s),
        'peaks_equal_scipy': same}))


if __name__ == '__main__':
    main()
